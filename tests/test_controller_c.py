"""The embeddable controller (generated/ahv_controller.c) is the controller of the closed loop."""

from __future__ import annotations

import casadi as ca
import numpy as np

from ahv_codegen import scenario as scenarios
from ahv_codegen.build import LibrarySpec, ensure_library
from ahv_codegen.derive.loop_layout import controller_param_layout
from ahv_codegen.loop_library import load_loop
from ahv_codegen.params import run_inputs
from ahv_codegen.paths import GENERATED_DIR
from ahv_codegen.simulate import simulate


def test_controller_step_equals_the_loops_controller_mid_run() -> None:
    s = scenarios.load("paper", {"t_final": 3.0, "uncertainty": {"t_switch": 1.0}})
    result = simulate(s)
    inputs = run_inputs(s, result.trim.state)
    xi = result.final_state
    library = ensure_library(LibrarySpec("ahv_controller", (GENERATED_DIR / "ahv_controller.c",)))
    step = ca.external("ahv_ctrl_step", str(library))
    n_p = controller_param_layout(inputs.structure).size
    u, cstate_next, _, guard = (np.asarray(o).ravel() for o in
                                step(xi[:7], xi[7:11], xi[11:], inputs.P[:n_p]))
    xi_next, metrics = (np.asarray(o).ravel() for o in
                        load_loop(inputs.structure).step(xi, inputs.P, s["t_final"], 1.0))
    np.testing.assert_allclose(u, metrics[2:4], rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(cstate_next, xi_next[11:], rtol=1e-13, atol=1e-15)
    assert guard[0] == metrics[4] == 0
    assert np.abs(xi[11:]).max() > 0  # mid-run: the weights have moved


def test_controller_init_equals_the_loops_init() -> None:
    s = scenarios.load("paper")
    point = simulate(scenarios.load("paper", {"t_final": 0.01})).trim
    inputs = run_inputs(s, point.state)
    library = ensure_library(LibrarySpec("ahv_controller", (GENERATED_DIR / "ahv_controller.c",)))
    init = ca.external("ahv_ctrl_init", str(library))
    n_p = controller_param_layout(inputs.structure).size
    ref0 = np.array([point.V, 0.0, point.h, 0.0])
    cstate = np.asarray(init(point.state, ref0, inputs.P[:n_p])).ravel()
    xi0 = np.asarray(load_loop(inputs.structure).init(point.state, inputs.P)).ravel()
    np.testing.assert_allclose(cstate, xi0[11:], rtol=1e-13, atol=1e-15)
