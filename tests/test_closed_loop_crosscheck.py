"""The compiled closed loop against the independent numpy reference of docs/closed-loop.md."""

from __future__ import annotations

import numpy as np
import pytest

from ahv_codegen.core import scenario as scenarios
from ahv_codegen.derive.loop_layout import loop_state_layout
from conftest import STEP_METRICS
from ahv_codegen.compiled.loop_library import load_loop
from ahv_codegen.compiled.params import run_inputs
from ahv_codegen.sim.reference_loop import initial_loop_state, run_reference
from ahv_codegen.sim.simulate import simulate

# exercise every path within 20 s: the reference step, the parameter switch, the unmodeled terms
OVERRIDES = {"t_final": 20.0, "uncertainty": {"t_switch": 8.0}, "track": {"osc_settle": 2.0},
             "unmodeled": {"amplitude": [0.01, 2e-5, 1e-4], "frequency": [0.5, 0.3, 0.7]}}
#: every condition of a flight-control test on at once: another trim point, sensor noise,
#: elevator lag, both rate limits, both delays. Mild enough that rbf-dsc stays bounded for the
#: 20 s (its DSC filters differentiate the measurement three times: realistic noise makes it
#: diverge, and so does a 1-2 rad/s elevator rate limit after the switch), so every step compares.
CONDITIONS = {"initial": {"V": 4200.0, "h": 31000.0},
              "noise": {"seed": 7, "V": 1e-6, "h": 1e-7, "gamma": 1e-9, "alpha": 1e-9, "q": 1e-9},
              "actuators": {"delta_e_bandwidth": 50.0, "delta_e_rate": 3.0, "eta_c_rate": 0.5},
              "delay": {"measurement": 0.01, "command": 0.003}}


#: rbf-dsc-robust with every tool acting: a -50 m/s step pins the throttle at its floor (priority
#: allocation, adaptation held), weight bounds small enough that the projection binds, a dead
#: zone, every net and both input-gain estimates adapting (slowly: faster ones diverge under these
#: conditions), the p estimate moving, the observer and the delay predictor read and, in a
#: corner with a weaker elevator (cbar and ce -), the altitude gains scaled down by the
#: authority schedule
ROBUST = {**CONDITIONS, "reference": {"dV": -50.0, "dh": 200.0},
          "uncertainty": {"t_switch": 8.0, "signs": [1.0, 1.0, 1.0, 1.0, -1.0, -1.0]},
          "robust": {"theta_max": [0.05] * 7, "dead_zone": [1e-4] * 7,
                     "kappa_rate": [1e-4, 1e-3], "gamma": [10.0, 10.0, 10.0, 0.1, 0.5, 0.1, 0.3],
                     "observer": [5.0, 0.5, 10.0, 10.0, 20.0, 0.0, 0.0],
                     "limit_authority": [0.7, 0.002, 0.5]}}


@pytest.fixture(scope="module", params=["rbf-dsc", "dsc", "rbf-dsc+conditions",
                                        "rbf-dsc-robust+robust"])
def runs(request):
    controller, _, extra = request.param.partition("+")
    return compiled_and_reference(scenarios.load("paper", {
        **OVERRIDES, "controller": controller,
        **{"": {}, "conditions": CONDITIONS, "robust": ROBUST}[extra]}))


def compiled_and_reference(s: dict):
    """(the compiled run, the numpy reference's from the same inputs, the inputs) of s."""
    compiled = simulate(s)
    inputs = run_inputs(s, compiled.trim.state, compiled.trim.input)
    xi0 = initial_loop_state(inputs.x0, inputs.u0, inputs.P, inputs.structure)
    reference = run_reference(xi0, inputs.P, inputs.structure, inputs.n_steps, inputs.k_switch,
                              record_every=inputs.log_every, noise_seed=s["noise"]["seed"])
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
    compiled, reference, inputs = runs
    assert reference.failed is None and not compiled.diverged
    if compiled.scenario["controller"] == "rbf-dsc-robust":  # every tool did act
        assert compiled.metrics["sat_eta_c"] > 0.5 and compiled.metrics["rbf_off_grid"] > 0
        assert max(compiled[f"wnorm_{n}"].max() for n in ("v1", "h4")) >= 0.05 * (1 - 1e-9)
        layout = loop_state_layout(inputs.structure)
        assert np.all(compiled.final_state[layout.slice("gain_est")] != 1.0)
        assert np.all(np.abs(compiled.final_state[layout.slice("p_hat")]) > 1e-3)
        assert compiled.final_state[layout.slice("authority")][0] < 0.95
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


def test_the_conditions_act(runs) -> None:
    """The run with every condition on is not the ideal loop in disguise: the plant's elevator
    lags the command, the rate limit binds at least once, the sensors are noisy."""
    compiled, reference, inputs = runs
    if not compiled.scenario["noise"]["V"]:
        pytest.skip("the ideal loop")
    assert inputs.structure.noise and inputs.structure.delay_measurement == 10
    de, de_cmd = compiled["delta_e"], compiled["delta_e_cmd"]
    assert np.max(np.abs(de - de_cmd)) > 1e-4
    step = np.abs(np.diff(reference.metrics[:, STEP_METRICS.index("delta_e")]))
    assert np.isclose(step.max(), 3.0 * 1e-3, rtol=1e-9)  # 3 rad/s at 1 ms, reached


def test_metrics_agree(runs) -> None:
    compiled, reference, inputs = runs
    e = reference.metrics
    rms = np.sqrt(np.mean(e[:, :2] ** 2, axis=0))
    np.testing.assert_allclose([compiled.metrics["rms_V"], compiled.metrics["rms_h"]], rms,
                               rtol=1e-7)
    tv = np.abs(np.diff(e[:, 2:4], axis=0)).sum(axis=0) / (inputs.n_steps * compiled.scenario["dt"])
    np.testing.assert_allclose([compiled.metrics["tv_eta_c"], compiled.metrics["tv_delta_e"]], tv,
                               rtol=1e-7)


def test_after_switch_and_saturation_metrics_agree(runs) -> None:
    """From step k_switch on, inclusive: one step more or less moves these numbers."""
    compiled, reference, inputs = runs
    m, after = compiled.metrics, reference.metrics[inputs.k_switch:]
    assert len(after) == inputs.n_steps - inputs.k_switch > 0
    np.testing.assert_allclose([m["rms_V_after"], m["rms_h_after"]],
                               np.sqrt(np.mean(after[:, :2] ** 2, axis=0)), rtol=1e-9)
    np.testing.assert_allclose([m["max_abs_V_after"], m["max_abs_h_after"]],
                               np.abs(after[:, :2]).max(axis=0), rtol=1e-9)
    sat = [STEP_METRICS.index("sat_eta_c"), STEP_METRICS.index("sat_delta_e")]
    np.testing.assert_array_equal([m["sat_eta_c"], m["sat_delta_e"]],
                                  reference.metrics[:, sat].mean(axis=0))


def test_oscillation_measure_agrees(runs) -> None:
    """osc_delta_e: delta_e sampled every osc_sample s from one window after the switch on, the
    largest total variation over whole windows of osc_window s, per second."""
    compiled, reference, inputs = runs
    track, dt = compiled.scenario["track"], compiled.scenario["dt"]
    sample, per_window = round(track["osc_sample"] / dt), round(track["osc_window"] / track["osc_sample"])
    k_osc = inputs.k_switch + round(track["osc_settle"] / dt)
    de = reference.metrics[k_osc::sample, STEP_METRICS.index("delta_e")]
    d = np.abs(np.diff(de))
    windows = len(d) // per_window
    assert windows >= 1
    worst = d[:windows * per_window].reshape(windows, per_window).sum(axis=1).max()
    # differences of delta_e samples: rounding of the commands shows at 1e-9 of a quiet window
    np.testing.assert_allclose(compiled.metrics["osc_delta_e"], worst / track["osc_window"],
                               rtol=1e-6)


def test_the_robust_run_crosschecks_the_authority_boost(runs) -> None:
    """The robust run compares the boosted altitude gains, not sigma_h alone: the boost is packed
    (a declared 3 rad/s elevator is faster than rate_authority times the ratio; the 50 rad/s lag
    bounds it to 50 / lag_boost) and sigma_h ends strictly between its floor and 1, where both
    the ratio and the exponent enter the gains."""
    from ahv_codegen.compiled.params import structure_of
    from ahv_codegen.sim.reference_loop import params_of

    compiled, _reference, inputs = runs
    if not inputs.structure.estimator:
        pytest.skip("no authority schedule")
    prm = params_of(inputs.P, inputs.structure)
    robust = compiled.scenario["robust"]
    lag_share = CONDITIONS["actuators"]["delta_e_bandwidth"] / robust["lag_boost"]
    assert lag_share < robust["authority_boost"][0]
    assert prm.authority_boost[0] > 1 and prm.authority_boost[0] == pytest.approx(lag_share,
                                                                                 rel=1e-15)
    sigma = compiled.final_state[loop_state_layout(structure_of(compiled.scenario)).slice(
        "authority")][0]
    assert prm.authority_law[1] < sigma < 1


def test_the_robust_run_crosschecks_the_rate_window(runs) -> None:
    """The robust run's declared 0.5 /s throttle is the allocation's moving limit (cmd_window
    packed for the throttle only: the elevator's limit acts behind its lag), and it binds: the
    throttle command moves by exactly the window in some steps, inside its position limits,
    and never by more."""
    from ahv_codegen.sim.reference_loop import params_of

    compiled, reference, inputs = runs
    if not inputs.structure.estimator:
        pytest.skip("no rate window")
    prm = params_of(inputs.P, inputs.structure)
    window = 0.5 * compiled.scenario["dt"]
    assert prm.cmd_window == pytest.approx([window, 0.0], rel=1e-15)
    cmd = reference.metrics[:, STEP_METRICS.index("eta_c_cmd")]
    step = np.abs(np.diff(cmd))
    inside = (cmd[1:] > prm.u_min[0]) & (cmd[1:] < prm.u_max[0])
    assert step.max() <= window * (1 + 1e-9)
    assert np.sum(inside & np.isclose(step, window, rtol=1e-9)) > 10


def test_the_estimate_held_behind_a_slow_elevator_agrees_with_the_reference() -> None:
    """rbf-dsc-robust behind a 0.5 rad/s elevator (the estimator's gate packed: the gains'
    factor at its floor) in a lift-deficit corner at Delta 0.2, the switch at 8 s: every 5th
    compiled step from 7.9 to 12 s equals the reference's step from the same loop state, and the
    gate acts in some of them (the estimate's step differs from the one with the gate off).
    Step by step, not over the run: behind the rate limit the gated loop amplifies rounding
    differences of 1e-14 to 1e-4 within 8 s (the single steps agree to 1e-12)."""
    from ahv_codegen.compiled.params import structure_of
    from ahv_codegen.derive.loop_layout import loop_param_layout
    from ahv_codegen.sim.reference_loop import reference_step

    quiet = {k: 0.0 for k in ("V", "h", "gamma", "alpha", "q")}
    s = scenarios.load("paper", {
        **OVERRIDES, **CONDITIONS, "controller": "rbf-dsc-robust", "noise": quiet,
        "actuators": {**CONDITIONS["actuators"], "delta_e_rate": 0.5},
        "uncertainty": {"t_switch": 8.0, "delta": 0.2,
                        "signs": [1.0, -1.0, -1.0, 1.0, 1.0, -1.0]}})
    trim = simulate({**s, "t_final": 0.1}).trim
    inputs = run_inputs(s, trim.state, trim.input)
    structure, loop = inputs.structure, load_loop(structure_of(s))
    gate = loop_param_layout(structure).slice("est_gate")
    assert inputs.P[gate][0] == s["robust"]["estimator_gate"] > 0
    free = inputs.P.copy()
    free[gate] = 0.0
    p_hat = loop_state_layout(structure).slice("p_hat")
    xi = np.asarray(loop.init(inputs.x0, inputs.u0, inputs.P)).ravel()
    dt, compared, held = s["dt"], 0, 0
    for k in range(round(12.0 / dt)):
        t, active = k * dt, k >= inputs.k_switch
        xi_next = np.asarray(loop.step(xi, inputs.P, t, float(active), np.zeros(5))[0]).ravel()
        if k >= round(7.9 / dt) and k % 5 == 0:
            expected, _ = reference_step(xi, inputs.P, structure, t, active)
            np.testing.assert_allclose(xi_next, expected, rtol=1e-10, atol=1e-12)
            unheld = np.asarray(loop.step(xi, free, t, float(active), np.zeros(5))[0]).ravel()
            held += not np.array_equal(unheld[p_hat], xi_next[p_hat])
            compared += 1
        xi = xi_next
    assert compared > 800 and 10 < held < compared
