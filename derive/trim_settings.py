"""Settings of the level-flight trim solve, shared by the emitted C example and the runtime.

Not physics (that lives in the model table): where Newton starts, when it stops, and which
solutions count as a trim of this model rather than a numerical artefact.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class TrimSettings:
    guess: tuple[float, float, float] = (0.05, 0.2, 0.0)  # alpha [rad], eta [-], delta_e [rad]
    max_iter: int = 50
    step_tol: float = 1e-13  # largest Newton step at convergence
    alpha_max: float = 0.35  # rad: |alpha| beyond this leaves the aerodynamic fits (~20 deg)
    eta_max: float = 2.0  # throttle beyond this is not an engine setting
    delta_e_max: float = 0.35  # rad


TRIM_SETTINGS = TrimSettings()
