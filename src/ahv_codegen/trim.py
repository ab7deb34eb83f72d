"""Level-flight trim: Newton's method on the emitted residual and its exact Jacobian.

The same iteration (start, stopping rule) as the emitted C example, so Python and C agree to
the last bits. A trim that does not converge, or converges outside the model's validity, is a
TrimError naming the flight condition: the model has no trim there.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .derive.trim_settings import TRIM_SETTINGS, TrimSettings
from .model import N_PARAM, CompiledModel, load_model


class TrimError(ValueError):
    """No level-flight trim of the model exists (or was found) at the requested condition."""


@dataclass(frozen=True)
class TrimPoint:
    """A level-flight equilibrium: gamma = q = eta_dot = 0, eta_c = eta."""

    V: float
    h: float
    alpha: float
    eta: float
    delta_e: float

    @property
    def state(self) -> np.ndarray:
        return np.array([self.V, self.h, 0.0, self.alpha, 0.0, self.eta, 0.0])

    @property
    def input(self) -> np.ndarray:
        return np.array([self.eta, self.delta_e])


def trim(V: float, h: float, p: np.ndarray | None = None, *, model: CompiledModel | None = None,
         settings: TrimSettings = TRIM_SETTINGS) -> TrimPoint:
    """Solve V' = gamma' = q' = 0 at (V, h) for alpha, eta, delta_e."""
    model = model or load_model()
    p = np.zeros(N_PARAM) if p is None else np.asarray(p, dtype=float)
    where = f"V = {V:g} m/s, h = {h:g} m"
    if not (np.isfinite(V) and np.isfinite(h) and V > 0):
        raise TrimError(f"no trim at {where}: V must be finite and positive, h finite")
    residual, jacobian = model.function("ahv_trim_residual"), model.function("ahv_trim_jacobian")
    vh = np.array([V, h])
    z = np.array(settings.guess, dtype=float)
    for _ in range(settings.max_iter):
        r = np.asarray(residual(z, vh, p)).ravel()
        J = np.asarray(jacobian(z, vh, p))
        try:
            dz = np.linalg.solve(J, r)
        except np.linalg.LinAlgError:
            raise TrimError(f"no trim at {where}: the trim Jacobian is singular") from None
        z = z - dz
        if not np.all(np.isfinite(z)):
            break
        if np.max(np.abs(dz)) < settings.step_tol:
            return _checked(TrimPoint(V, h, *map(float, z)), where, settings)
    raise TrimError(f"no trim at {where}: Newton did not converge in {settings.max_iter} "
                    f"iterations (last alpha = {z[0]:.3g} rad, eta = {z[1]:.3g})")


def _checked(point: TrimPoint, where: str, s: TrimSettings) -> TrimPoint:
    problems = []
    if abs(point.alpha) > s.alpha_max:
        problems.append(f"alpha = {point.alpha:.3g} rad (limit {s.alpha_max})")
    if not 0 < point.eta <= s.eta_max:
        problems.append(f"eta = {point.eta:.3g} (limit 0..{s.eta_max})")
    if abs(point.delta_e) > s.delta_e_max:
        problems.append(f"delta_e = {point.delta_e:.3g} rad (limit {s.delta_e_max})")
    if problems:
        raise TrimError(f"no trim at {where} within the model's validity: " + ", ".join(problems))
    return point
