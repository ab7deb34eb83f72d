"""The compiled closed loop against the independent numpy reference of docs/closed-loop.md."""

from __future__ import annotations

import numpy as np
import pytest

from ahv_codegen import scenario as scenarios
from ahv_codegen.loop_library import load_loop
from ahv_codegen.params import run_inputs
from ahv_codegen.reference_loop import initial_loop_state, run_reference
from ahv_codegen.simulate import simulate

# exercise every path within 20 s: the reference step, the parameter switch, the unmodeled terms
OVERRIDES = {"t_final": 20.0, "uncertainty": {"t_switch": 8.0},
             "unmodeled": {"amplitude": [0.01, 2e-5, 1e-4], "frequency": [0.5, 0.3, 0.7]}}


@pytest.fixture(scope="module", params=["rbf-dsc", "dsc"])
def runs(request):
    s = scenarios.load("paper", {**OVERRIDES, "controller": request.param})
    compiled = simulate(s)
    inputs = run_inputs(s, compiled.trim.state, compiled.trim.input)
    xi0 = initial_loop_state(inputs.x0, inputs.u0, inputs.P, inputs.structure)
    reference = run_reference(xi0, inputs.P, inputs.structure, inputs.n_steps, inputs.k_switch,
                              record_every=inputs.log_every)
    return compiled, reference, inputs


def relative_error(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Per component: max |a - b| over time over max |b| over time (scale of the component)."""
    scale = np.max(np.abs(b), axis=0)
    return np.max(np.abs(a - b), axis=0) / np.where(scale > 0, scale, 1.0)


def test_initial_loop_states_agree(runs) -> None:
    compiled, _, inputs = runs
    xi0_c = np.asarray(load_loop(inputs.structure).init(inputs.x0, inputs.u0, inputs.P)).ravel()
    xi0_n = initial_loop_state(inputs.x0, inputs.u0, inputs.P, inputs.structure)
    np.testing.assert_allclose(xi0_c, xi0_n, rtol=1e-12, atol=1e-12)


def test_plant_states_agree_within_1e_9_over_20_s(runs) -> None:
    compiled, reference, _ = runs
    assert reference.failed is None and not compiled.diverged
    x_compiled = np.column_stack([compiled[c] for c in
                                  ("V", "h", "gamma", "alpha", "q", "eta", "eta_dot")])
    x_reference = reference.states[:, :7]
    assert x_compiled.shape == x_reference.shape
    worst = relative_error(x_compiled, x_reference)
    assert np.all(worst <= 1e-9), worst


def test_final_loop_state_agrees(runs) -> None:
    """Every entry of xi at 20 s: plant, reference filters, DSC filters and all RBF weights."""
    compiled, reference, _ = runs
    err = np.abs(compiled.final_state - reference.states[-1])
    scale = np.maximum(np.abs(reference.states).max(axis=0), 1e-12)
    assert np.max(err / scale) <= 1e-9


def test_metrics_agree(runs) -> None:
    compiled, reference, inputs = runs
    e = reference.metrics
    rms = np.sqrt(np.mean(e[:, :2] ** 2, axis=0))
    np.testing.assert_allclose([compiled.metrics["rms_V"], compiled.metrics["rms_h"]], rms,
                               rtol=1e-7)
    tv = np.abs(np.diff(e[:, 2:4], axis=0)).sum(axis=0) / (inputs.n_steps * compiled.scenario["dt"])
    np.testing.assert_allclose([compiled.metrics["tv_eta_c"], compiled.metrics["tv_delta_e"]], tv,
                               rtol=1e-7)
