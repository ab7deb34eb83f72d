"""Trim: Newton's method on the emitted residual and its exact Jacobian.

The same iteration (start, stopping rule) as the emitted C example, so Python and C agree to
the last bits. A trim that does not converge, or converges outside the model's validity, is a
TrimError naming the condition: the model has no trim there. The problem (conditions,
unknowns, guess, bounds) is the model definition's TrimSpec.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..derive.model_def import ModelDefinition
from ..core.errors import InputError
from ..compiled.model import CompiledModel, load_model


class TrimError(InputError):
    """No trim of the model exists (or was found) at the requested condition."""


@dataclass(frozen=True)
class TrimPoint:
    """An equilibrium: the given conditions, the solved unknowns, every other state zero (the
    AHV: level flight, gamma = q = eta_dot = 0, eta_c = eta). Values by name: point.alpha."""

    definition: ModelDefinition
    conditions: tuple[float, ...]
    unknowns: tuple[float, ...]

    def values(self) -> dict[str, float]:
        t = self.definition.trim
        out = dict(zip(t.conditions, self.conditions))
        out.update(zip(t.unknowns, self.unknowns))
        out.update({inp: out[state] for inp, state in t.tied})
        return out

    def __getattr__(self, name: str) -> float:
        if name.startswith("_") or name in ("definition", "conditions", "unknowns"):
            raise AttributeError(name)
        try:
            return self.values()[name]
        except KeyError:
            raise AttributeError(f"trim point has no value {name!r}") from None

    @property
    def state(self) -> np.ndarray:
        v = self.values()
        return np.array([v.get(n, 0.0) for n in self.definition.state_names])

    @property
    def input(self) -> np.ndarray:
        v = self.values()
        return np.array([v.get(n, 0.0) for n in self.definition.input_names])


def unit_suffix(definition: ModelDefinition, name: str) -> str:
    """' <unit>' to print after a value of name; '' for a dimensionless one ('-')."""
    unit = definition.unit_of(name)
    return "" if unit == "-" else f" {unit}"


def condition_text(definition: ModelDefinition, values) -> str:
    """The trim conditions at values, as the errors and the cruise table name them: 'V = 4590
    m/s, h = 33528 m'."""
    return ", ".join(f"{n} = {v:g}{unit_suffix(definition, n)}"
                     for n, v in zip(definition.trim.conditions, values))


def trim(*conditions: float, p: np.ndarray | None = None,
         model: CompiledModel | None = None) -> TrimPoint:
    """Solve the model's trim residual = 0 at the given conditions (the AHV: V, h) for the
    unknowns (alpha, eta, delta_e)."""
    model = model or load_model()
    d = model.definition
    t = d.trim
    if len(conditions) != len(t.conditions):
        raise TypeError(f"trim of model {d.name!r} takes {len(t.conditions)} conditions "
                        f"({', '.join(t.conditions)}), got {len(conditions)}")
    p = np.zeros(d.n_params) if p is None else np.asarray(p, dtype=float)
    where = condition_text(d, conditions)
    must_be_positive = [n for n in t.conditions if n in t.positive]
    if not np.all(np.isfinite(conditions)) or any(
            v <= 0 for n, v in zip(t.conditions, conditions) if n in t.positive):
        raise TrimError(f"no trim at {where}: " + " and ".join(
            [f"{n} must be finite and positive" for n in must_be_positive]
            + [f"{', '.join(n for n in t.conditions if n not in t.positive)} finite"]))
    from .simulate import held_signals  # (simulate imports this module)

    with held_signals():  # CasADi runs Python's handler inside a call and drops what it raises
        return _newton(model, vh=np.array(conditions, dtype=float), p=p, where=where)


def _newton(model: CompiledModel, vh: np.ndarray, p: np.ndarray, where: str) -> TrimPoint:
    d, t = model.definition, model.definition.trim
    conditions = tuple(map(float, vh))
    residual, jacobian = model.function("trim_residual"), model.function("trim_jacobian")
    z = np.array(t.guess, dtype=float)
    for _ in range(t.max_iter):
        r = np.asarray(residual(z, vh, p)).ravel()
        J = np.asarray(jacobian(z, vh, p))
        try:
            dz = np.linalg.solve(J, r)
        except np.linalg.LinAlgError:
            raise TrimError(f"no trim at {where}: the trim Jacobian is singular") from None
        z = z - dz
        if not np.all(np.isfinite(z)):
            break
        if np.max(np.abs(dz)) < t.step_tol:
            return _checked(TrimPoint(d, tuple(map(float, conditions)), tuple(map(float, z))),
                            where)
    last = ", ".join(f"{n} = {v:.3g}" for n, v in zip(t.unknowns, z))
    raise TrimError(f"no trim at {where}: Newton did not converge in {t.max_iter} "
                    f"iterations (last {last})")


def _checked(point: TrimPoint, where: str) -> TrimPoint:
    d = point.definition
    problems = []
    for name, value, bound in zip(d.trim.unknowns, point.unknowns, d.trim.bounds):
        unit = unit_suffix(d, name)
        if name in d.trim.positive and not 0 < value <= bound:
            problems.append(f"{name} = {value:.3g}{unit} (limit 0..{bound})")
        elif name not in d.trim.positive and abs(value) > bound:
            problems.append(f"{name} = {value:.3g}{unit} (limit {bound})")
    if problems:
        raise TrimError(f"no trim at {where} within the model's validity: " + ", ".join(problems))
    return point
