"""rbf-dsc-robust: each robust tool does what it is there for, and fails its test when off."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from ahv_codegen.core import scenario as scenarios
from conftest import NET_NAMES
from ahv_codegen.sim.simulate import simulate

ROBUST = "rbf-dsc-robust"
EVERY_STEP = {"log_interval": 0.001}
PAPER = scenarios.load("paper")
#: the estimator and the authority schedule off (p_hat stays 0, sigma_h 1, also at a limit,
#: and no boost of the gains at sigma_h 1)
NO_ESTIMATE = {"estimator_rate": 0.0, "authority": [0.0, 0.3], "limit_authority": [0.0] * 3,
               "rate_authority": 0.0, "authority_boost": [1.0, 4.0]}
OFF = {"theta_max": [0.0] * 7, "dead_zone": [0.0] * 7, "sat_hold": False, "priority": False,
       "follow_reference": False, "kappa_rate": [0.0, 0.0],
       "c_h": PAPER["gains"]["c_h"], "rho_h": PAPER["gains"]["rho_h"],  # the paper's
       "gamma": PAPER["rbf"]["gamma"],
       "tau_v": PAPER["gains"]["tau_v"], "tau_h": PAPER["gains"]["tau_h"], **NO_ESTIMATE}
#: the tuning before the estimator: the paper's surface gains, filters and adaptation rates
BEFORE = {**NO_ESTIMATE, "c_h": PAPER["gains"]["c_h"], "gamma": PAPER["rbf"]["gamma"],
          "tau_v": PAPER["gains"]["tau_v"], "tau_h": PAPER["gains"]["tau_h"]}
#: the corner whose elevator is weakest (m +, S -, rho -, Iyy +, cbar -, ce -)
WEAK_ELEVATOR = [1.0, -1.0, -1.0, 1.0, -1.0, -1.0]
#: a state near the cruise trim, where the packed parameters are read
NEAR_TRIM = np.array([4590.29, 33528.0, 0.0, 0.03, 0.0, 0.2, 0.0])


def run(robust: dict | None = None, **overrides):
    s = scenarios.load("paper", {"controller": ROBUST, **overrides})
    if robust:
        s["robust"] = {**s["robust"], **robust}
    return simulate(s)


#: forced adaptation: gains a thousand times the tuned ones, large unmodeled terms, so the
#: weights grow fast
FORCED = dict(t_final=4.0, **EVERY_STEP, uncertainty={"t_switch": 1.0},
              unmodeled={"amplitude": [0.05, 1e-4, 5e-4], "frequency": [2.0, 3.0, 5.0]},
              rbf={"leak": [0.0] * 7})
FORCED_RATES = {"gamma": [1e4] * 7}


def test_the_projection_keeps_every_weight_norm_inside_its_bound() -> None:
    bound = 0.3
    held = run({**FORCED_RATES, "theta_max": [bound] * 7}, **FORCED)
    free = run({**FORCED_RATES, "theta_max": [0.0] * 7}, **FORCED)
    assert not held.diverged
    norms = np.column_stack([held[f"wnorm_{n}"] for n in NET_NAMES])
    assert norms.max() <= bound * (1 + 1e-12)
    reached = [n for n in NET_NAMES if held[f"wnorm_{n}"].max() >= bound * (1 - 1e-6)]
    assert len(reached) >= 3, reached  # the bound is what stopped them
    unbounded = np.column_stack([free[f"wnorm_{n}"] for n in NET_NAMES])
    assert np.nanmax(unbounded) > 3 * bound  # without the projection they would go beyond


def test_adaptation_pauses_while_the_channels_input_is_at_a_limit() -> None:
    """A -50 m/s step pins the throttle at its floor: with sat_hold the velocity nets keep
    their weights exactly over every saturated step; without, they keep adapting."""
    args = dict(t_final=12.0, **EVERY_STEP, reference={"dV": -50.0, "dh": 0.0})
    floor = scenarios.load("paper")["limits"]["eta_c"][0]

    def moved_while_saturated(r) -> float:
        at_floor = r["eta_c_cmd"][:-1] == floor
        assert at_floor.sum() > 1000  # saturated for over a second
        return max(np.abs(np.diff(r[f"wnorm_{n}"]))[at_floor].max() for n in ("v1", "v2", "v3"))

    held = run({"sat_hold": True}, **args)
    free = run({"sat_hold": False}, **args)
    assert moved_while_saturated(held) == 0.0
    assert moved_while_saturated(free) > 1e-6


def test_saturation_awareness_lets_the_vehicle_follow_a_50_m_s_deceleration() -> None:
    """The throttle's floor allows about 1.3 m/s^2 of deceleration, the reference asks more:
    without the tools against wind-up (adaptation held, projection) the loop diverges; either one
    keeps it bounded; all of them with the priority allocation keep altitude within 0.2 m."""
    step = {"reference": {"dV": -50.0, "dh": 0.0}}
    robust = scenarios.load("paper")["robust"]
    off = {**OFF, "rho_h": robust["rho_h"]}  # the tools off, the same damping
    full = run(**step)
    assert full.metrics["status"] == "ok" and full.metrics["sat_eta_c"] > 0.1
    assert full.metrics["max_abs_h"] < 0.2
    assert run(off, **step).diverged
    assert run({**off, "priority": True}, **step).diverged
    for one in ({"sat_hold": True}, {"theta_max": robust["theta_max"]}):
        alone = run({**off, **one}, **step)
        assert alone.metrics["status"] == "ok", one
        assert alone.metrics["max_abs_h"] > full.metrics["max_abs_h"]


def test_priority_allocation_meets_the_altitude_row_with_the_throttle_held() -> None:
    from ahv_codegen.sim.reference_loop import prioritised

    class P:
        priority, u_min, u_max = True, (0.05, -0.35), (1.5, 0.35)

    B = (3325.9, 157.94, -70.53, 670.65)  # column-major b11, b21, b12, b22
    uv, uh = -500.0, 20.0
    eta, de = prioritised(0.05, 0.01, (1.0, 0.0), uv, uh, B, P, P.u_min, P.u_max)
    assert eta == 0.05 and B[1] * eta + B[3] * de == pytest.approx(uh)
    P.priority = False
    assert prioritised(0.05, 0.01, (1.0, 0.0), uv, uh, B, P, P.u_min, P.u_max) == (0.05, 0.01)


def test_scales_that_follow_the_reference_keep_a_200_m_step_on_the_grid() -> None:
    """With the altitude nets learning (the paper's rates), as without the estimator."""
    args = dict(reference={"dV": 0.0, "dh": 200.0})
    following = run(BEFORE, **args)
    fixed = run({**BEFORE, "follow_reference": False}, **args)
    assert following.metrics["rbf_off_grid"] < 0.5 * fixed.metrics["rbf_off_grid"]
    assert following.metrics["rms_h_after"] < 0.5 * fixed.metrics["rms_h_after"]


def test_the_dead_zone_stops_adaptation_within_it() -> None:
    r = run({"dead_zone": [1e6] * 7}, t_final=3.0, uncertainty={"t_switch": 1.0})
    assert all(r[f"wnorm_{n}"].max() == 0.0 for n in NET_NAMES)
    assert run(t_final=3.0, uncertainty={"t_switch": 1.0})["wnorm_v1"].max() > 0


def test_with_every_tool_off_it_is_the_papers_controller() -> None:
    """The same to rounding: with the estimator's structure the model terms are evaluated with
    p an input (at p_hat = 0) instead of with p = 0 folded in."""
    s = {"t_final": 20.0, "uncertainty": {"t_switch": 8.0}}
    robust = run(OFF, **s)
    paper = simulate(scenarios.load("paper", s))
    scale = np.abs(paper.log).max(axis=0)
    worst = np.abs(robust.log - paper.log).max(axis=0) / np.where(scale > 0, scale, 1.0)
    assert worst.max() < 1e-11, worst


def test_the_input_gain_estimate_damps_the_weak_elevator_corner() -> None:
    """Without the estimator, with the altitude nets learning (the previous tuning): corner
    (+--+--) at Delta = 20 %, where the elevator meets about a fifth of the nominal input gain
    (eig of B_true B_nominal^-1: 0.53, 0.18), rings for a minute after the switch; the adaptive
    allocation raises its gain estimate and the ringing is gone."""
    from ahv_codegen.derive.loop_layout import loop_state_layout
    from ahv_codegen.compiled.params import structure_of

    corner = {"uncertainty": {"delta": 0.2, "signs": WEAK_ELEVATOR}}
    fixed = run({**BEFORE, "kappa_rate": [0.0, 0.0]}, **corner)
    adapted = run({**BEFORE, "kappa_rate": [0.0, 0.003]}, **corner)
    assert fixed.metrics["status"] == "oscillating"
    assert adapted.metrics["status"] == "ok"
    assert adapted.metrics["osc_delta_e"] < 0.01 * fixed.metrics["osc_delta_e"]
    kappa = adapted.final_state[loop_state_layout(structure_of(adapted.scenario)).slice("gain_est")]
    low, high = adapted.scenario["robust"]["kappa_range"]
    assert kappa[0] == 1.0 and 2.0 < kappa[1] <= high  # velocity rate 0: its estimate stays 1


def _estimator_state(r, name: str) -> np.ndarray:
    from ahv_codegen.derive.loop_layout import loop_state_layout
    from ahv_codegen.compiled.params import structure_of

    return r.final_state[loop_state_layout(structure_of(r.scenario)).slice(name)]


def test_the_estimate_finds_what_the_model_terms_depend_on() -> None:
    """Corner (+--+--) at Delta = 35 %: p itself is not identifiable (the forces depend on
    rho S / m, the moment on rho S cbar / Iyy and its product with ce), those combinations are:
    at the end of the run they are within 2 % of the true ones at rate 50 (the predictor's
    correction at 10 rad/s). The moment's are excited only in the re-trim (at trim the moment is
    0 whatever its scale): at the default rate and bandwidth (15, 15) they stop 12 % short, the
    force's is found all the same. With the rate 0, p_hat stays 0."""
    corner = {"uncertainty": {"delta": 0.35, "signs": WEAK_ELEVATOR}}

    def combinations(p: np.ndarray) -> np.ndarray:
        m, S, rho, Iyy, cbar, ce = 1 + np.asarray(p)
        return np.array([rho * S / m, rho * S * cbar / Iyy, rho * S * cbar * ce / Iyy])

    true = combinations(0.35 * np.array(WEAK_ELEVATOR))
    for rate, rtol in ((50.0, [0.02] * 3), (None, [0.02, 0.15, 0.15])):
        r = run({} if rate is None else {"estimator_rate": rate, "estimator_bandwidth": 10.0},
                **corner)
        assert r.metrics["status"] == "ok"
        found = combinations(_estimator_state(r, "p_hat"))
        assert np.all(np.abs(found / true - 1) <= rtol), (rate, found / true - 1)
        assert np.all(np.abs(_estimator_state(r, "p_hat")) <= r.scenario["robust"]["estimator_box"])
    still = run({"estimator_rate": 0.0}, t_final=90.0, **corner)
    assert np.all(_estimator_state(still, "p_hat") == 0.0)


def test_without_the_estimate_or_the_authority_schedule_the_weak_corner_diverges() -> None:
    """At Delta = 35 % the corner is flown with both; with the nominal model (estimator off) or
    with the altitude gains kept whatever the elevator's authority, it diverges after the switch
    (the elevator saturates and the pitch overshoots)."""
    corner = {"uncertainty": {"delta": 0.35, "signs": WEAK_ELEVATOR}}
    both = run(**corner)
    assert both.metrics["status"] == "ok"
    sigma = _estimator_state(both, "authority")[0]
    assert sigma < 0.7  # the gains were scaled down, and stay so while the elevator is weak
    assert run({"estimator_rate": 0.0}, **corner).diverged
    assert run({"authority": [0.0, 0.3]}, **corner).diverged


def test_it_keeps_the_papers_peak_claims() -> None:
    """The tuned default (scenarios/tune/robust.toml): within the paper's peak claims at 10 and
    20 % (|e_V| < 0.05 / 0.08 m/s, |e_h| < 0.02 / 0.05 m), which the tuning before the estimator
    (the paper's gains, filters 0.05 s, estimator rate 50) missed at 20 %. At 10 % it is the
    authority boost that keeps the claim: without it (ratio 1) the altitude loop the weak
    corners need misses 0.02 m."""
    previous = {"c_h": PAPER["gains"]["c_h"], "tau_h": [0.05] * 3, "authority": [0.5, 0.3],
                "authority_knee": 1.0, "limit_authority": [0.0] * 3, "estimator_rate": 50.0,
                "authority_boost": [1.0, 4.0]}
    for delta, bound_V, bound_h in ((0.1, 0.05, 0.02), (0.2, 0.08, 0.05)):
        r = run(uncertainty={"delta": delta})
        assert r.metrics["status"] == "ok"
        assert r.metrics["max_abs_V"] < bound_V and r.metrics["max_abs_h"] < bound_h, delta
    assert run(previous, uncertainty={"delta": 0.2}).metrics["max_abs_h"] > 0.05
    unboosted = run({"authority_boost": [1.0, 4.0]}, uncertainty={"delta": 0.1})
    assert unboosted.metrics["max_abs_h"] > 0.02


def test_the_boost_is_bounded_by_a_declared_elevator_rate() -> None:
    """authority_boost [ratio, exponent]: the ratio packed is min(ratio, max(1, r /
    rate_authority)) for a declared elevator rate r (the whole ratio without one), so an
    elevator slower than rate_authority gets no boost and its loop is the one rate_authority
    sets; a ratio below 1 is kept."""
    from ahv_codegen.compiled.params import estimator_values

    ratio, exponent = PAPER["robust"]["authority_boost"]
    full = PAPER["robust"]["rate_authority"]
    assert ratio > 1 and full > 0

    def packed(rate: float) -> list[float]:
        s = scenarios.load("paper", {"controller": ROBUST, "actuators": {"delta_e_rate": rate}})
        return list(estimator_values(s, NEAR_TRIM)["authority_boost"])

    assert packed(0.0) == [ratio, exponent]  # no declared limit
    assert packed(0.5 * full) == [1.0, exponent]
    middle = 0.5 * (1 + ratio) * full
    assert packed(middle) == pytest.approx([middle / full, exponent], rel=1e-15)
    assert packed(2 * ratio * full) == [ratio, exponent]
    s = scenarios.load("paper", {"controller": ROBUST, "actuators": {"delta_e_rate": 0.5 * full},
                                 "robust": {"authority_boost": [0.8, exponent]}})
    assert list(estimator_values(s, NEAR_TRIM)["authority_boost"]) == [0.8, exponent]


def test_the_boost_is_bounded_by_a_declared_elevator_lag_and_altimeter_noise() -> None:
    """The ratio packed is also at most b / lag_boost for a declared elevator lag of bandwidth b
    and noise_boost / sigma_h for a declared altimeter sigma (the data sheet, the smallest of
    the shares with the rate's): a lag or an altimeter noise the loop at full authority cannot
    take gets no boost, a slight one the whole of it; the other sensors' sigmas do not count."""
    from ahv_codegen.compiled.params import estimator_values

    ratio, exponent = PAPER["robust"]["authority_boost"]
    lag, noise = PAPER["robust"]["lag_boost"], PAPER["robust"]["noise_boost"]
    assert ratio > 1.2 and lag > 0 and noise > 0

    def packed(bandwidth: float = 0.0, sigma_h: float = 0.0, sigma_v: float = 0.0,
               robust: dict | None = None) -> float:
        s = scenarios.load("paper", {"controller": ROBUST,
                                     "actuators": {"delta_e_bandwidth": bandwidth},
                                     "noise": {"h": sigma_h, "V": sigma_v},
                                     "robust": robust or {}})
        return estimator_values(s, NEAR_TRIM)["authority_boost"][0]

    assert packed() == ratio
    assert packed(bandwidth=0.5 * lag) == 1.0 and packed(sigma_h=2 * noise) == 1.0
    assert packed(bandwidth=1.2 * lag) == pytest.approx(1.2, rel=1e-15)
    assert packed(sigma_h=noise / 1.2) == pytest.approx(1.2, rel=1e-15)
    assert packed(bandwidth=10 * ratio * lag) == ratio and packed(sigma_h=noise / 10) == ratio
    assert packed(bandwidth=1.3 * lag, sigma_h=noise / 1.2) == pytest.approx(1.2, rel=1e-15)
    assert packed(sigma_v=10.0) == ratio  # the velocity sensor is not the scheduled chain's
    assert packed(bandwidth=0.5 * lag, robust={"lag_boost": 0.0}) == ratio
    assert packed(sigma_h=2 * noise, robust={"noise_boost": 0.0}) == ratio


def test_the_boost_bounded_by_a_declared_lag_keeps_the_lag_row_free_of_a_limit_cycle() -> None:
    """lag_boost: with the 20 ms elevator lag of the conditions table, corner 5 (+++-+-) at
    Delta 0.2 flies `ok` with the boost the lag's bandwidth allows; with the whole boost (the
    lag not bounding it) the faster loop loses the lag's phase and the elevator cycles."""
    from ahv_codegen.studies.conditions import CONDITIONS

    lagged = {**CONDITIONS["elevator lag 20 ms"],
              "uncertainty": {"delta": 0.2, "signs": [1.0, 1.0, 1.0, -1.0, 1.0, -1.0]}}
    assert run(**lagged).metrics["status"] == "ok"
    assert run({"lag_boost": 0.0}, **lagged).metrics["status"] == "oscillating"


def test_the_boost_bounded_by_a_declared_altimeter_noise_keeps_the_noise_rms_target() -> None:
    """noise_boost: under the conditions table's sensor noise (sigma_h 1 m; seed 2) the
    altitude RMS is within the issue's 0.040 m with the boost the declared sigma allows; with the
    whole boost the faster loop passes more of the altimeter's noise and misses it."""
    from ahv_codegen.studies.conditions import CONDITIONS

    noisy = {"noise": {**CONDITIONS["sensor noise"]["noise"], "seed": 2}}
    assert run(**noisy).metrics["rms_h"] < 0.040
    assert run({"noise_boost": 0.0}, **noisy).metrics["rms_h"] > 0.040


def test_the_boost_acts_at_full_authority_and_not_at_the_floor() -> None:
    """The scheduled chain's factor sigma (1 + (ratio - 1) w^exponent), w = (sigma - floor) /
    (1 - floor) clipped to [0, 1], in the numpy reference: ratio at sigma = 1, sigma itself at
    and below the floor, monotone between; ratio 1 is sigma exactly."""
    from ahv_codegen.compiled.params import run_inputs
    from ahv_codegen.sim.reference_loop import boosted, params_of

    s = scenarios.load("paper", {"controller": ROBUST, "t_final": 0.1})
    trim = simulate(s).trim
    inputs = run_inputs(s, trim.state, trim.input)
    prm = params_of(inputs.P, inputs.structure)
    ratio, floor = prm.authority_boost[0], prm.authority_law[1]
    assert ratio == PAPER["robust"]["authority_boost"][0] and 0 < floor < 1
    assert boosted(1.0, prm) == pytest.approx(ratio, rel=1e-15)
    assert boosted(floor, prm) == floor and boosted(0.5 * floor, prm) == 0.5 * floor
    grid = np.linspace(floor, 1.0, 101)
    factors = np.array([boosted(g, prm) for g in grid])
    assert np.all(np.diff(factors) > 0)
    assert np.all(factors >= grid) and np.all(factors <= ratio * grid)
    off = dataclasses.replace(prm, authority_boost=[1.0, prm.authority_boost[1]])
    assert all(boosted(g, off) == g for g in grid)


def test_the_default_flies_the_noisy_rows_with_no_extra_key() -> None:
    """The conditions table's noisy rows with rbf-dsc-robust's default keys: `ok` (the combined
    row: noise, a 20 ms elevator lag, 1 rad/s and 0.5 /s rate limits, a 10 ms delay; the
    sensor-noise row: tests/test_cycle.py). With the observer off (no process_noise: the law
    reads the noisy measurement, the design before it followed the sensors) the noise row
    diverges."""
    from ahv_codegen.studies.conditions import CONDITIONS

    combined = simulate(scenarios.load("paper", {"controller": ROBUST,
                                                 **CONDITIONS["noise, lag, rate limits, delay"]}))
    assert combined.metrics["status"] == "ok", combined.divergence
    assert combined.metrics["rms_V"] < 0.074
    blind = simulate(scenarios.load("paper", {"controller": ROBUST, **CONDITIONS["sensor noise"],
                                              "robust": {"process_noise": [0.0] * 7}}))
    assert blind.diverged


def test_a_declared_elevator_rate_limit_scales_the_altitude_loop_and_nothing_else() -> None:
    """rate_authority R: with a declared elevator rate limit r the altitude gains and damping
    are the tuned ones times max(rate_floor, min(1, r / R)); the velocity loop, the filters and every
    other field but the boost's ratio (test_the_boost_is_bounded_by_a_declared_elevator_rate)
    and, at the floor, the estimator's gate (test_the_estimator_gate_is_packed_only_for_an_
    elevator_at_the_rate_floor) is untouched, and without a declared limit (or R = 0) nothing
    changes."""
    from ahv_codegen.compiled.params import controller_values

    def values(rate: float, full: float) -> dict:
        s = scenarios.load("paper", {"controller": ROBUST, "robust": {"rate_authority": full},
                                     "actuators": {"delta_e_rate": rate}})
        return controller_values(s, NEAR_TRIM)

    free = values(0.0, 0.0)
    for rate, full in ((0.0, 3.0), (1.0, 0.0), (4.0, 2.0)):  # no limit, off, a fast elevator
        same = values(rate, full)
        for key, value in free.items():
            np.testing.assert_array_equal(np.asarray(same[key]), np.asarray(value), err_msg=key)
    floor = PAPER["robust"]["rate_floor"]
    assert 0 < floor < 0.8  # the proportional case below is above the floor
    for rate, full, factor in ((1.0, 1.25, 0.8), (1.0, 100.0, floor)):
        slow = values(rate, full)
        np.testing.assert_allclose(slow["c_h"], factor * np.asarray(free["c_h"]), rtol=1e-15)
        np.testing.assert_allclose(slow["damping"][3:], factor * free["damping"][3:], rtol=1e-15)
        for key in set(free) - {"c_h", "damping", "authority_boost", "est_gate"}:
            np.testing.assert_array_equal(np.asarray(slow[key]), np.asarray(free[key]), err_msg=key)
        np.testing.assert_array_equal(slow["damping"][:3], free["damping"][:3])
        at_floor = factor == floor
        assert slow["est_gate"] == (PAPER["robust"]["estimator_gate"] if at_floor else 0.0)


def test_the_altitude_loop_slowed_for_a_declared_rate_limit_flies_the_weak_corner() -> None:
    """The rate-limit row (1 rad/s, 0.5 /s) at corner 35 (-+++--), Delta 0.2: with the gains
    scaled from the declared elevator rate (rate_authority) it is flown; with full gains
    (rate_authority 0) the rate-limited elevator cannot follow the re-trim after the switch.
    (The weak-elevator corner 27 once needed it too; the throttle's rate window flies it now.)"""
    corner = {"uncertainty": {"delta": 0.2, "signs": [-1.0, 1.0, 1.0, 1.0, -1.0, -1.0]},
              "actuators": {"delta_e_rate": 1.0, "eta_c_rate": 0.5}}
    assert run(**corner).metrics["status"] == "ok"
    assert run({"rate_authority": 0.0}, **corner).metrics["status"] in ("lost", "diverged")


def issue_combination(delta_e_rate: float | None = None, from_30_km: bool = False) -> dict:
    """The issue's combination: the conditions table's combined row (sensor noise, 20 ms lag,
    1 rad/s and 0.5 /s rate limits) with 10 ms measurement and 5 ms command delays; optionally
    another elevator rate, and the start at 3000 m/s / 30 km in the weak-elevator corner at
    Delta 0.2."""
    from ahv_codegen.studies.conditions import CONDITIONS

    combination = {**CONDITIONS["noise, lag, rate limits, delay"]}
    if delta_e_rate is not None:
        combination["actuators"] = {**combination["actuators"], "delta_e_rate": delta_e_rate}
    combination["delay"] = {"measurement": 0.01, "command": 0.005}
    if from_30_km:
        combination |= {"initial": {"V": 3000.0, "h": 30000.0},
                        "envelope": {"V": [2500.0, 6000.0]},
                        "uncertainty": {"delta": 0.2, "signs": WEAK_ELEVATOR}}
    return combination


def test_the_rate_floor_keeps_a_slow_elevators_altitude_loop_fast_enough_to_hold_it() -> None:
    """rate_floor: with a 0.5 rad/s elevator (the issue's combination: sensor noise, 10 ms
    measurement and 5 ms command delay, 20 ms lag, 0.5 /s throttle rate) the rate alone would
    scale the altitude gains by 0.5 / rate_authority; the floor keeps them at rate_floor, and
    the default corner at cruise is flown. Without the floor the slowed loop loses it (both
    with the estimate free: a floor of 0 also turns the estimator's gate off)."""
    combination = issue_combination(delta_e_rate=0.5)
    rate, floor = PAPER["robust"]["rate_authority"], PAPER["robust"]["rate_floor"]
    assert 0.5 / rate < floor  # the floor is what acts here
    free = {"estimator_gate": 0.0}
    assert run(**combination).metrics["status"] == "ok"
    assert run(free, **combination).metrics["status"] == "ok"
    assert run({**free, "rate_floor": 0.0}, **combination).metrics["status"] in ("lost",
                                                                                 "diverged")


def test_the_rate_window_flies_the_combination_from_30_km_in_the_lift_deficit_corner() -> None:
    """rate_window: the issue's combination (sensor noise, 10 + 5 ms delays, 20 ms lag, a 1 rad/s
    elevator, a 0.5 /s throttle) from 3000 m/s / 30 km in corner 27 at Delta 0.2, where the
    switch asks the throttle for a step its rate limit stretches over a second and more. With
    the throttle's window the elevator is solved for the throttle it will get and the corner is
    flown; without it the elevator bangs between its limits and the run diverges."""
    combination = issue_combination(from_30_km=True)
    assert combination["actuators"]["eta_c_rate"] == 0.5
    assert PAPER["robust"]["rate_window"]
    assert run(**combination).metrics["status"] == "ok"
    assert run({"rate_window": False}, **combination).metrics["status"] in ("lost", "diverged")


def test_the_estimator_gate_is_packed_only_for_an_elevator_at_the_rate_floor() -> None:
    """estimator_gate d: packed as the threshold of the estimate's hold only for a declared
    elevator rate limit r with r / rate_authority below rate_floor (the gains' factor at its
    floor); without a declared limit, for a faster elevator, with rate_authority 0 or with
    d = 0 nothing is held (0), and no other estimator field but the boost's ratio
    (test_the_boost_is_bounded_by_a_declared_elevator_rate) moves with r."""
    from ahv_codegen.compiled.params import estimator_values

    robust = PAPER["robust"]
    floor_rate = robust["rate_floor"] * robust["rate_authority"]  # 0.72 rad/s

    def values(rate: float, **keys) -> dict:
        s = scenarios.load("paper", {"controller": ROBUST, "robust": keys,
                                     "actuators": {"delta_e_rate": rate}})
        return estimator_values(s, NEAR_TRIM)

    gate = robust["estimator_gate"]
    assert gate > 0
    free = values(0.0)
    assert free["est_gate"] == 0.0
    for slow in (0.5, 0.7, 0.99 * floor_rate):
        assert values(slow)["est_gate"] == gate
    for rate, keys in ((1.01 * floor_rate, {}), (1.0, {}), (3.0, {}),
                       (0.5, {"rate_authority": 0.0}), (0.5, {"estimator_gate": 0.0})):
        assert values(rate, **keys)["est_gate"] == 0.0, (rate, keys)
    slow = values(0.5)
    for key in set(free) - {"est_gate", "authority_boost"}:
        np.testing.assert_array_equal(np.asarray(slow[key]), np.asarray(free[key]), err_msg=key)


#: corner 25 (+--++-), a lift-deficit corner where the combination from 30 km with a 0.5 rad/s
#: elevator diverged with the free estimate
CORNER_25 = [1.0, -1.0, -1.0, 1.0, 1.0, -1.0]


def test_the_estimate_held_behind_a_slow_elevator_flies_the_combination_from_30_km() -> None:
    """estimator_gate: the issue's combination with a 0.5 rad/s elevator (sensor noise, 10 + 5
    ms delays, 20 ms lag, a 0.5 /s throttle) from 3000 m/s / 30 km in corner 25 at Delta 0.2.
    At the switch the moving estimate of p moves the law's model terms, and with them the
    elevator command, while the elevator is still on its way at 0.5 rad/s; holding the estimate
    while the elevator lags the command by more than the gate, the corner is flown, with the
    estimate free (gate 0) the altitude loop oscillates through the rate limit and diverges."""
    combination = issue_combination(delta_e_rate=0.5, from_30_km=True)
    combination["uncertainty"] = {**combination["uncertainty"], "signs": CORNER_25}
    assert PAPER["robust"]["estimator_gate"] > 0
    assert run(**combination).metrics["status"] == "ok"
    assert run({"estimator_gate": 0.0}, **combination).metrics["status"] == "diverged"


def test_the_authority_knee_keeps_the_altitude_gains_while_the_elevator_keeps_its_share() -> None:
    """authority_knee k: the law acts on b22(p_hat) / (k b22_0), so a weak elevator that keeps
    more than k of its nominal authority keeps the fast altitude gains. At the weak corner at
    Delta 0.2 the default's knee lowers the altitude error after the switch by more than a third
    against k = 1 (the gains scaled from any loss of authority); a knee of 1 packs the nominal
    b22 as the reference."""
    from ahv_codegen.compiled.params import estimator_values

    corner = {"uncertainty": {"delta": 0.2, "signs": WEAK_ELEVATOR}}
    knee = PAPER["robust"]["authority_knee"]
    assert knee < 1
    kept = run(**corner).metrics
    scaled = run({"authority_knee": 1.0}, **corner).metrics
    assert kept["status"] == scaled["status"] == "ok"
    assert kept["rms_h_after"] < (2 / 3) * scaled["rms_h_after"]
    s = scenarios.load("paper", {"controller": ROBUST})
    one = scenarios.load("paper", {"controller": ROBUST, "robust": {"authority_knee": 1.0}})
    assert (estimator_values(s, NEAR_TRIM)["authority_ref"]
            == knee * estimator_values(one, NEAR_TRIM)["authority_ref"])
