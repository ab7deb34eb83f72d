"""The closed loop linearised at its start: which mode makes a run diverge within a second.

One step of the numpy reference loop (reference_loop.reference_step) is differentiated by
central differences at the loop's first state, with the reference steps set to zero (the loop
started at the trim, nothing commanded); each eigenvalue z of that step's Jacobian is a mode of
rate log(z) / dt [1/s]. Components the step leaves as they are (its accumulators, a net that
does not adapt) give z = 1, those it overwrites (its last inputs and outputs) z = 0: both are
left out. The point is where the run starts, an equilibrium
of the loop when the controller's model is the plant; when it is not (Parker et al.'s design
model flying its plant), the rates are those of the loop frozen at its start, which is what
decides the first second.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..compiled.params import run_inputs
from ..core.scenario import model_of
from .reference_loop import initial_loop_state, reference_step
from .simulate import start_trim

#: Relative step of the central differences (the loop's states span 1e-6 .. 1e4).
STEP = 1e-7


def loop_rates(scenario: dict[str, Any]) -> np.ndarray:
    """The modes' rates [1/s] of the resolved scenario's loop at its start, largest real part
    first (a positive real part: a mode that grows)."""
    steps = {f"d{o.state}": 0.0 for o in model_of(scenario).outputs}
    s = {**scenario, "reference": {**scenario["reference"], **steps}}
    point = start_trim(s)
    inputs = run_inputs(s, point.state, point.input)
    xi0 = initial_loop_state(inputs.x0, inputs.u0, inputs.P, inputs.structure, s["model"])

    def step(xi: np.ndarray) -> np.ndarray:
        return reference_step(xi, inputs.P, inputs.structure, 0.0, False, model_name=s["model"])[0]

    jacobian = np.empty((xi0.size, xi0.size))
    for j in range(xi0.size):
        h = STEP * max(1.0, abs(xi0[j]))
        up, down = xi0.copy(), xi0.copy()
        up[j] += h
        down[j] -= h
        jacobian[:, j] = (step(up) - step(down)) / (2 * h)
    z = np.linalg.eigvals(jacobian).astype(complex)
    z = z[(np.abs(z - 1.0) > 1e-9) & (np.abs(z) > 1e-9)]
    rates = np.log(z) / s["dt"]
    return rates[np.argsort(-rates.real)]
