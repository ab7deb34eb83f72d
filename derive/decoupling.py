"""The decoupling matrix B must be invertible for the feedback linearisation to exist.

An input the equations never read is a typo, whatever the model. For a model the closed loop
flies, y^(r) = f + B u is solved for u: an input whose column of B is identically zero (it
enters no output's chain), a B whose structure has rank below the number of outputs, or a B
singular at the operating point's trim leaves the allocation B^-1 undefined, so derive refuses
the model before anything is written.
"""

from __future__ import annotations

from types import SimpleNamespace

import casadi as ca
import numpy as np

from .model_def import ModelDefinitionError
from .terms import Derivation, trim_functions

#: Condition number above which B, rows and columns scaled to unit largest entry, is singular.
MAX_CONDITION = 1e12


def check_decoupling(d: Derivation) -> None:
    """Raise ModelDefinitionError for an input that enters no equation, and, for a model the
    loop flies (model.loop), for a B structurally singular or singular at the trim. A plant
    alone may have a singular B (Parker's: its V and h are steered by the elevator alone)."""
    model, B = d.definition, d.input_matrix
    for j, name in enumerate(model.input_names):
        if all(d.model.G[:, j].nz[k].is_zero() for k in range(d.model.G[:, j].nnz())):
            raise ModelDefinitionError(f"model {model.name!r}: input {name!r} enters none of "
                                       "the equations (x' does not depend on it)")
    if model.loop is None:
        return
    nonzero = np.array([[not B[i, j].is_zero() for j in range(B.size2())]
                        for i in range(B.size1())], dtype=bool)
    rows = ", ".join(f"L_G L_f^{o.degree - 1} {o.state}" for o in model.outputs)
    for j, name in enumerate(model.input_names):
        if not nonzero[:, j].any():
            raise ModelDefinitionError(
                f"model {model.name!r}: input {name!r} enters no output's chain (its column of "
                f"B = [{rows}] is identically zero): the loop cannot steer with it")
    needed = min(B.shape)
    rank = ca.sprank(ca.sparsify(ca.DM(nonzero.astype(float))))
    if rank < needed:
        raise ModelDefinitionError(
            f"model {model.name!r}: B = [{rows}] is structurally singular (rank {rank} of "
            f"{needed}): some inputs reach the outputs only together")
    _check_at_trim(d, needed, rows)


def _check_at_trim(d: Derivation, needed: int, rows: str) -> None:
    """B at the operating point's trim, nominal p, rows and columns equilibrated; no trim
    found there is the example's and the tests' to report, not this check's."""
    from .trim_solve import TrimError, condition_text, solve_trim  # the Newton the C mirrors

    model, m = d.definition, d.model
    residual, jacobian = trim_functions(d)
    functions = {"trim_residual": residual.function, "trim_jacobian": jacobian.function}
    solver = SimpleNamespace(definition=model, function=functions.__getitem__)
    try:
        point = solve_trim(*model.operating_point, model=solver)
    except TrimError:
        return
    B = np.asarray(ca.Function("B", [m.x, m.p], [d.input_matrix])(point.state,
                                                                    np.zeros(model.n_params)))
    finite = bool(np.all(np.isfinite(B)))
    singular = np.linalg.svd(_equilibrated(B), compute_uv=False) if finite else np.zeros(needed)
    rank = int(np.sum(singular * MAX_CONDITION > singular[0]))
    if rank < needed:
        raise ModelDefinitionError(
            f"model {model.name!r}: B = [{rows}] is "
            + ("singular" if finite else "not finite")
            + f" at the {model.trim.what} at {condition_text(model, model.operating_point)} "
            f"(numerical rank {rank} of {needed}): no input reaches the outputs independently "
            "there")


def _equilibrated(B: np.ndarray) -> np.ndarray:
    """B with each row, then each column, divided by its largest magnitude (units cancel)."""
    out = B.copy()
    for axis in (1, 0):
        scale = np.max(np.abs(out), axis=axis, keepdims=True)
        out = out / np.where(scale > 0, scale, 1.0)
    return out
