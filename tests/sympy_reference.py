"""Independent sympy derivation of any ModelDefinition, and a spec-typed twin of the AHV's x'.

The generic part builds sympy expressions from the model's OWN equations (through
derive/math_namespace's SympyNamespace) and differentiates them with sympy: Lie derivatives to
each output's relative degree, the input rows B, d x'/d p. Nothing of derive/'s CasADi side is
used, so the derivatives stay independent of CasADi's AD. Each if_else gives two smooth
branches (sympy_branches); each branch is derived once and, per sample point, the branch its
recorded conditions select is evaluated (four derivatives of a sympy Piecewise are slow).

The equations themselves are shared with the emitted model; `spec_state_derivative` re-types
the AHV's x' from its definition in docs/model.md, so that the model file's transcription is
checked too.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import sympy as sp

from ahv_codegen.derive.math_namespace import sympy_branches
from ahv_codegen.derive.model_def import ModelDefinition, state_derivative


def lie_derivative(y: sp.Expr, states: tuple[sp.Symbol, ...], field: sp.Matrix) -> sp.Expr:
    """L_field y = grad(y) . field, differentiating only in the states y depends on."""
    return sp.Add(*(sp.diff(y, x) * fx for x, fx in zip(states, field) if y.has(x)))


def _lambdify(args: list[sp.Symbol], exprs: list) -> Callable[..., list]:
    return sp.lambdify(args, exprs, modules="numpy", cse=True, dummify=True)


def _columns(values: list, n: int) -> np.ndarray:
    """Lambdified outputs (scalars or arrays) as an (n, k) float array."""
    return np.stack([np.broadcast_to(np.asarray(v, dtype=float), (n,)) for v in values], axis=1)


@dataclass(frozen=True)
class Branch:
    """One smooth branch: the if_else choices, the conditions met and x' on it."""

    choices: tuple[bool, ...]
    conditions: tuple
    xdot: sp.Matrix


class SympyModel:
    """sympy symbols named as the definition's quantities, x' per branch, and its derivatives."""

    def __init__(self, definition: ModelDefinition) -> None:
        self.definition = definition
        self.x = tuple(sp.Symbol(n, real=True) for n in definition.state_names)
        self.u = tuple(sp.Symbol(n, real=True) for n in definition.input_names)
        self.p = tuple(sp.Symbol(n, real=True) for n in definition.param_names)
        self.branches = tuple(
            Branch(choices, tuple(conditions), sp.Matrix(xdot)) for choices, conditions, xdot
            in sympy_branches(lambda ns: state_derivative(definition, ns, self.x, self.u, self.p)))

    def lie_exprs(self, branch: Branch) -> dict[str, list[sp.Expr]]:
        """Channel states (y, .., y^(r-1)) of every output in order, drift terms L_f^r y, B rows
        L_G L_f^(r-1) y (row-major), the rows L_G L_f^k y, k < r-1, that must vanish, and each
        y^(r) along the whole field (f + B u, unless the model is not control-affine)."""
        drift = branch.xdot.subs({u: 0 for u in self.u})
        G = branch.xdot.jacobian(self.u)
        out: dict[str, list[sp.Expr]] = {"channels": [], "f": [], "B": [], "lower": [],
                                         "top": []}
        for o, i in zip(self.definition.outputs, self.definition.output_indices):
            chain = [self.x[i]]
            for _ in range(o.degree):
                chain.append(lie_derivative(chain[-1], self.x, drift))
            rows = [[lie_derivative(chain[k], self.x, G[:, j]) for j in range(len(self.u))]
                    for k in range(o.degree)]
            out["channels"] += chain[:-1]
            out["f"].append(chain[-1])
            out["B"] += rows[-1]
            out["lower"] += [e for row in rows[:-1] for e in row]
            out["top"].append(lie_derivative(chain[-2], self.x, branch.xdot))
        return out

    @functools.lru_cache(maxsize=None)
    def _compiled(self, kind: str, k: int) -> Callable[..., list]:
        """Numpy function of (x, u, p) for kind 'dynamics', 'jac_p', 'conditions' or a key
        of lie_exprs, on branch k; derived once."""
        branch = self.branches[k]
        if kind == "dynamics":
            exprs = list(branch.xdot)
        elif kind == "jac_p":  # row-major: d xdot_i / d p_j at i * n_p + j
            exprs = list(branch.xdot.jacobian(sp.Matrix(self.p)))
        elif kind == "conditions":
            exprs = list(branch.conditions)
        else:
            exprs = self._lie(k)[kind]
        return _lambdify([*self.x, *self.u, *self.p], exprs or [0.0])

    @functools.lru_cache(maxsize=None)
    def _lie(self, k: int) -> dict[str, list[sp.Expr]]:
        return self.lie_exprs(self.branches[k])

    def branch_index(self, X: np.ndarray, U: np.ndarray, P: np.ndarray) -> np.ndarray:
        """Per row, the first branch whose recorded conditions it meets."""
        n = X.shape[0]
        columns = np.hstack([X, U, P]).T
        chosen = np.full(n, -1)
        for k, branch in enumerate(self.branches):
            if branch.conditions:
                met = _columns(self._compiled("conditions", k)(*columns), n).astype(bool)
                ok = np.all(met == np.array(branch.choices[:len(branch.conditions)]), axis=1)
            else:
                ok = np.ones(n, dtype=bool)
            chosen = np.where((chosen < 0) & ok, k, chosen)
        assert np.all(chosen >= 0), "a sample point meets no branch's conditions"
        return chosen

    def evaluate(self, kind: str, X: np.ndarray, U: np.ndarray, P: np.ndarray) -> np.ndarray:
        """kind at the rows of (X, U, P), each row on the branch it selects: (N, k)."""
        n = X.shape[0]
        index = self.branch_index(X, U, P)
        columns = np.hstack([X, U, P]).T
        out = None
        for k in np.unique(index):
            values = _columns(self._compiled(kind, int(k))(*columns), n)
            out = values if out is None else np.where((index == k)[:, None], values, out)
        return out

    def lie(self, X: np.ndarray, P: np.ndarray) -> dict[str, np.ndarray]:
        """channels (N, sum r), f (N, n_y), B (N, n_y, n_u), lower (N, *) at states X: the
        branch is chosen with u = 0, as in the drift the emitted Lie terms differentiate."""
        U = np.zeros((X.shape[0], len(self.u)))
        out = {kind: self.evaluate(kind, X, U, P) for kind in ("channels", "f", "B", "lower")}
        out["B"] = out["B"].reshape(X.shape[0], len(self.definition.outputs), len(self.u))
        return out


@functools.lru_cache(maxsize=None)
def reference(definition: ModelDefinition) -> SympyModel:
    """The sympy model of a definition, built once per session."""
    return SympyModel(definition)


# docs/model.md, re-typed: the AHV's x' only -------------------------------------------------------
def spec_state_derivative(x: np.ndarray, u: np.ndarray, p: np.ndarray) -> np.ndarray:
    """x' (N, 7) of docs/model.md (the paper's eq. 1-3 with the eq. 6 uncertainties) at rows
    x (N, 7), u (N, 2), p (N, 6), with the constants of its table (SI)."""
    V, h, gamma, alpha, q, eta, eta_dot = np.atleast_2d(x).T
    eta_c, delta_e = np.atleast_2d(u).T
    d_m, d_S, d_rho, d_Iyy, d_cbar, d_ce = np.atleast_2d(p).T
    m = 136817.84003630967 * (1 + d_m)
    S = 334.72965312 * (1 + d_S)
    rho = 1.2266015877758067 * np.exp(-h / 7315.2) * (1 + d_rho)
    Iyy = 9490725.638319803 * (1 + d_Iyy)
    cbar = 24.384 * (1 + d_cbar)
    ce = 0.0292 * (1 + d_ce)
    qbar = rho * V**2 / 2
    g = 3.936041676288e14 / (6371386.8 + h) ** 2
    CL = 0.6203 * alpha
    CD = 0.6450 * alpha**2 + 0.0043378 * alpha + 0.003772
    CT = np.where(eta < 1, 0.02576 * eta, 0.0224 + 0.00336 * eta)
    CM = (-0.035 * alpha**2 + 0.036617 * alpha + 5.3261e-6
          + cbar / (2 * V) * q * (-6.796 * alpha**2 + 0.3015 * alpha - 0.2289)
          + ce * (delta_e - alpha))
    L, D, T = qbar * S * CL, qbar * S * CD, qbar * S * CT
    M = qbar * S * cbar * CM
    gamma_dot = (L + T * np.sin(alpha)) / (m * V) - g * np.cos(gamma) / V
    zeta, wn = 0.7, 20.0
    return np.column_stack([
        (T * np.cos(alpha) - D) / m - g * np.sin(gamma),
        V * np.sin(gamma),
        gamma_dot,
        q - gamma_dot,
        M / Iyy,
        eta_dot,
        -2 * zeta * wn * eta_dot - wn**2 * eta + wn**2 * eta_c,
    ])
