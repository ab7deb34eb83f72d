"""The staged rollout (templates/rbf_kernel.c.j2 between the printed stages) against the
monolithic ahv_cl_step it replaces."""

from __future__ import annotations

import numpy as np
import pytest

from ahv_codegen.core import scenario as scenarios
from conftest import SUMMARY_FIELDS
from ahv_codegen.compiled.loop_library import load_loop
from ahv_codegen.compiled.params import run_inputs


@pytest.mark.parametrize("controller", ["rbf-dsc", "dsc"])
def test_staged_rollout_equals_stepping_ahv_cl_step(controller: str, cruise) -> None:
    """3000 steps through the switch with the unmodeled terms on: the rollout (staged, kernel
    exp) and a loop over the monolithic CasADi step (libm exp) agree to rounding."""
    s = scenarios.load("paper", {"controller": controller, "t_final": 3.0,
                                 "uncertainty": {"t_switch": 1.0},
                                 "unmodeled": {"amplitude": [0.01, 2e-5, 1e-4],
                                               "frequency": [0.5, 0.3, 0.7]}})
    point = cruise
    inputs = run_inputs(s, point.state, point.input)
    loop = load_loop(inputs.structure)
    xi0 = np.asarray(loop.init(inputs.x0, inputs.u0, inputs.P)).ravel()
    steps, k_switch, run = inputs.n_steps, inputs.k_switch, inputs.run
    assert (steps, k_switch) == (3000, 1000)
    _, xi_rollout, summary = loop.rollout(xi0, inputs.P, run, np.zeros(len(SUMMARY_FIELDS)))
    xi_rollout, summary = np.asarray(xi_rollout).ravel(), np.asarray(summary).ravel()
    assert summary[SUMMARY_FIELDS.index("status")] == 0
    assert summary[SUMMARY_FIELDS.index("steps_done")] == steps

    dt, xi, sum_e_h2 = inputs.P[0], xi0, 0.0
    for k in range(steps):
        xi_next, metrics = loop.step(xi, inputs.P, k * dt, 1.0 if k >= k_switch else 0.0,
                                     np.zeros(5))
        sum_e_h2 += float(metrics[1]) ** 2
        xi = np.asarray(xi_next).ravel()
    scale = np.maximum(np.abs(xi), 1e-6)
    assert np.max(np.abs(xi_rollout - xi) / scale) <= 1e-10
    if controller == "rbf-dsc":
        assert np.max(np.abs(xi[-inputs.structure.centres[-1]:])) > 1e-6  # the weights did move: the kernel was exercised
    np.testing.assert_allclose(summary[SUMMARY_FIELDS.index("sum_e_h2")], sum_e_h2, rtol=1e-10)
