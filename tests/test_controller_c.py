"""The embeddable controller (generated/ahv_controller.c) is the controller of the closed loop."""

from __future__ import annotations

import casadi as ca
import numpy as np

from ahv_codegen.core import scenario as scenarios
from ahv_codegen.compiled.build import LibrarySpec, ensure_library
from ahv_codegen.derive.loop_layout import controller_param_layout, loop_state_layout
from conftest import STEP_METRICS
from ahv_codegen.compiled.loop_library import load_loop
from ahv_codegen.compiled.params import run_inputs
from ahv_codegen.core.paths import GENERATED_DIR
from ahv_codegen.sim.simulate import simulate


def test_controller_step_equals_the_loops_controller_mid_run() -> None:
    s = scenarios.load("paper", {"t_final": 3.0, "uncertainty": {"t_switch": 1.0}})
    result = simulate(s)
    inputs = run_inputs(s, result.trim.state, result.trim.input)
    xi = result.final_state
    first = loop_state_layout(inputs.structure).offsets["filters_v"]
    library = ensure_library(LibrarySpec("ahv_controller", (GENERATED_DIR / "ahv_controller.c",)))
    step = ca.external("ahv_ctrl_step", str(library))
    n_p = controller_param_layout(inputs.structure).size
    u, cstate_next, _, guard = (np.asarray(o).ravel() for o in
                                step(xi[:7], xi[7:11], xi[first:], inputs.P[:n_p]))
    xi_next, metrics = (np.asarray(o).ravel() for o in
                        load_loop(inputs.structure).step(xi, inputs.P, s["t_final"], 1.0,
                                                         np.zeros(5)))
    cmd = [STEP_METRICS.index("eta_c_cmd"), STEP_METRICS.index("delta_e_cmd")]
    np.testing.assert_allclose(u, metrics[cmd], rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(cstate_next, xi_next[first:], rtol=1e-13, atol=1e-15)
    assert guard[0] == metrics[STEP_METRICS.index("b_guard")] == 0
    assert np.abs(xi[first:]).max() > 0  # mid-run: the weights have moved


def test_controller_init_equals_the_loops_init() -> None:
    s = scenarios.load("paper")
    point = simulate(scenarios.load("paper", {"t_final": 0.01})).trim
    inputs = run_inputs(s, point.state, point.input)
    library = ensure_library(LibrarySpec("ahv_controller", (GENERATED_DIR / "ahv_controller.c",)))
    init = ca.external("ahv_ctrl_init", str(library))
    n_p = controller_param_layout(inputs.structure).size
    ref0 = np.array([point.V, 0.0, point.h, 0.0])
    cstate = np.asarray(init(point.state, ref0, inputs.P[:n_p])).ravel()
    xi0 = np.asarray(load_loop(inputs.structure).init(point.state, point.input, inputs.P)).ravel()
    first = loop_state_layout(inputs.structure).offsets["filters_v"]
    np.testing.assert_allclose(cstate, xi0[first:], rtol=1e-13, atol=1e-15)
