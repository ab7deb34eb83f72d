"""The numpy reference loop: properties of docs/closed-loop.md checked without the compiled one."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest

from ahv_codegen.derive.loop_layout import DEFAULT_STRUCTURE, Structure, loop_param_layout, loop_state_layout
from conftest import NET_INPUTS, NET_NAMES, STEP_METRICS
from ahv_codegen.sim.reference_layout import rbf_features
from ahv_codegen.sim.reference_loop import allocate, initial_loop_state, reference_step, run_reference
from ahv_codegen.compiled.params import run_inputs
from ahv_codegen.sim.trim import trim

NEVER = 10**9  # k_switch that never comes


@pytest.fixture(scope="module")
def x0() -> np.ndarray:
    return trim(4590.288, 33528.0).state


@pytest.fixture(scope="module")
def u0() -> np.ndarray:
    return trim(4590.288, 33528.0).input


def grid_axes(count: int, n_inputs: int) -> np.ndarray:
    """The axes of count centres on a grid in [-2, 2]^n_inputs (count a square for 2-D)."""
    side = count if n_inputs == 1 else math.isqrt(count)
    assert side**n_inputs == count, f"a 2-D net needs a square number of centres, got {count}"
    return np.tile(np.linspace(-2.0, 2.0, side), n_inputs)


def loop_params(x0: np.ndarray, structure: Structure = DEFAULT_STRUCTURE, **override) -> np.ndarray:
    """A valid parameter vector: the RBF-DSC of the brief, any field replaced by override."""
    V0, h0 = x0[0], x0[1]
    values = dict(
        dt=1e-3, c_v=(3, 3, 3), c_h=(3, 3, 3, 3), tau_v=(0.02,) * 2, tau_h=(0.02,) * 3,
        damping=(0,) * 7, use_rbf=1, gamma=(1,) * 7, leak=(0.01,) * 7,
        z_op=(V0, 0, 0, h0, 0, 0, 0), z_scale=(50, 1, 1, 50, 5, 1, 1), width=(0.5,) * 7,
        u_min=(0.05, -0.349), u_max=(1.5, 0.349), det_floor=1e-6, p_true=(0,) * 6,
        ref_cmd=(V0 + 50, h0 + 50), ref_filter=(0.3, 0.02), dist_amp=(0, 0, 0),
        dist_freq=(0.5, 0.3, 0.7), noise_sigma=(0,) * 5, lag_gain=1, rate_step=(0, 0),
        grid_edge=1e9, theta_max=(0,) * 7, proj_eps=1, dead_zone=(0,) * 7, sat_hold=0, priority=0,
        kappa_rate=(0, 0), kappa_range=(1, 1))
    values |= {f"axes_{n}": grid_axes(c, len(ins))
               for n, ins, c in zip(NET_NAMES, NET_INPUTS, structure.centres)}
    values |= override
    layout = loop_param_layout(structure)
    P = np.full(layout.size, np.nan)
    for name, value in values.items():
        P[layout.slice(name)] = value
    assert np.all(np.isfinite(P)), "every field of P must be set"
    return P


def plain_dsc(x0: np.ndarray) -> np.ndarray:
    return loop_params(x0, c_v=(2, 2, 2), c_h=(2, 2, 2, 2), tau_v=(0.05,) * 2,
                       tau_h=(0.05,) * 3, use_rbf=0)


def test_the_module_does_not_import_casadi() -> None:
    code = "import sys, ahv_codegen.sim.reference_loop; sys.exit('casadi' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0


def test_trim_with_zero_command_is_an_equilibrium_of_the_loop(x0: np.ndarray, u0: np.ndarray) -> None:
    P = loop_params(x0, ref_cmd=(x0[0], x0[1]))
    run = run_reference(initial_loop_state(x0, u0, P, DEFAULT_STRUCTURE), P, DEFAULT_STRUCTURE,
                        300, NEVER, record_every=50)
    assert run.failed is None and run.steps_done == 300 and run.states.shape[0] == 7
    x = loop_state_layout(DEFAULT_STRUCTURE).slice("x")
    np.testing.assert_allclose(run.states[:, x], np.tile(x0, (7, 1)), rtol=0, atol=1e-9)
    assert np.max(np.abs(run.metrics[:, :2])) < 1e-9
    assert not run.metrics[:, 4].any()


def test_the_first_step_leaves_the_initial_dsc_filters_unchanged(x0: np.ndarray, u0: np.ndarray) -> None:
    """Filters start at their inputs (seed eq. 21), so every filter derivative at step 0 is 0."""
    P = loop_params(x0)
    xi0 = initial_loop_state(x0, u0, P, DEFAULT_STRUCTURE)
    xi1, _ = reference_step(xi0, P, DEFAULT_STRUCTURE, 0.0, False)
    layout = loop_state_layout(DEFAULT_STRUCTURE)
    for name in ("filters_v", "filters_h"):
        np.testing.assert_array_equal(xi1[layout.slice(name)], xi0[layout.slice(name)])
    assert np.all(xi0[layout.offsets["theta_v1"]:] == 0)
    assert tuple(xi0[layout.slice("ref")]) == (x0[0], 0.0, x0[1], 0.0)


def test_plain_dsc_tracks_the_filtered_50_step(x0: np.ndarray, u0: np.ndarray) -> None:
    P = plain_dsc(x0)
    run = run_reference(initial_loop_state(x0, u0, P, DEFAULT_STRUCTURE), P, DEFAULT_STRUCTURE,
                        5000, NEVER, record_every=1000)
    assert run.failed is None
    e_v, e_h = np.abs(run.metrics[:, 0]), np.abs(run.metrics[:, 1])
    assert e_v.max() < 0.1 and e_h.max() < 0.1  # measured 0.034, 0.033
    assert e_v[-1000:].max() < 0.02 and e_h[-1000:].max() < 0.02  # and decaying
    V_d = run.states[-1, loop_state_layout(DEFAULT_STRUCTURE).offsets["ref"]]
    assert 5 < V_d - x0[0] < 10  # the reference filter really moved the set point


@pytest.mark.parametrize("seed", range(5))
def test_allocation_inverts_B_inside_the_limits(seed: int) -> None:
    rng = np.random.default_rng(seed)
    B = np.array([[3325.9, -70.53], [157.94, 670.65]]) * (1 + 0.3 * rng.standard_normal((2, 2)))
    u = rng.uniform(-1, 1, 2)
    uv, uh = B @ u
    eta_c, delta_e, guard, _ = allocate(uv, uh, B.ravel(order="F"), 1e-6, (-10, -10), (10, 10))
    assert guard == 0.0
    np.testing.assert_allclose(B @ (eta_c, delta_e), (uv, uh), rtol=1e-12, atol=1e-9)


def test_allocation_saturates_each_input() -> None:
    eta_c, delta_e, _, _ = allocate(100.0, -100.0, (1.0, 0.0, 0.0, 1.0), 1e-6, (0.05, -0.349),
                                 (1.5, 0.349))
    assert (eta_c, delta_e) == (1.5, -0.349)


@pytest.mark.parametrize("b22, sign", [(2.0 + 1e-9, 1.0), (2.0, 1.0), (2.0 - 1e-9, -1.0)])
def test_the_guard_floors_a_near_singular_det_with_its_sign(b22: float, sign: float) -> None:
    b11, b12, b21 = 1.0, 2.0, 1.0
    floor = 1e-6 * (b11**2 + b12**2 + b21**2 + b22**2)
    uv, uh = 1e-7, 3e-7
    eta_c, delta_e, guard, _ = allocate(uv, uh, (b11, b21, b12, b22), 1e-6, (-1e9, -1e9), (1e9, 1e9))
    assert guard == 1.0
    assert eta_c == pytest.approx((b22 * uv - b12 * uh) / (sign * floor), rel=1e-12)
    assert delta_e == pytest.approx((-b21 * uv + b11 * uh) / (sign * floor), rel=1e-12)


def test_rbf_features_are_the_gaussians_of_the_normalised_states(x0: np.ndarray) -> None:
    structure = Structure(centres=(2, 4, 1, 3, 1, 1, 4), log_rows=2)
    # two-input nets: 2 x 2 grids with axes (axis 1, then axis 2)
    P = loop_params(x0, structure, width=(0.5, 0.7, 1, 1, 1, 1, 0.3),
                    axes_v2=(0.0, 2.0, -1.0, 0.5), axes_h4=(0.1, -0.5, 0.2, 0.6))
    zt = np.array([0.3, -1.2, 0.8, -0.4, 1.1, 0.25, -0.6])
    z = np.array([x0[0], 0, 0, x0[1], 0, 0, 0]) + zt * np.array([50, 1, 1, 50, 5, 1, 1])
    phi = rbf_features(z, P, structure)
    assert phi.shape == (sum(structure.centres),)
    v1 = [math.exp(-(0.3 - c) ** 2 / (2 * 0.5**2)) for c in (-2.0, 2.0)]
    v2 = [math.exp(-((0.3 - a) ** 2 + (-1.2 - b) ** 2) / (2 * 0.7**2))
          for a, b in ((0.0, -1.0), (0.0, 0.5), (2.0, -1.0), (2.0, 0.5))]
    h4 = [math.exp(-((0.25 - a) ** 2 + (-0.6 - b) ** 2) / (2 * 0.3**2))
          for a, b in ((0.1, 0.2), (0.1, 0.6), (-0.5, 0.2), (-0.5, 0.6))]
    np.testing.assert_allclose(phi[:2], v1, rtol=1e-13)
    np.testing.assert_allclose(phi[2:6], v2, rtol=1e-13)
    np.testing.assert_allclose(phi[-4:], h4, rtol=1e-13)


def test_run_matches_repeated_steps_and_switches_p_at_k_switch(x0: np.ndarray, u0: np.ndarray) -> None:
    P = loop_params(x0, p_true=(0.2, -0.2, 0.2, 0.2, -0.2, 0.2), dist_amp=(0.01, 1e-4, 1e-3))
    xi0 = initial_loop_state(x0, u0, P, DEFAULT_STRUCTURE)
    run = run_reference(xi0, P, DEFAULT_STRUCTURE, 7, k_switch=3, record_every=3)
    states, rows = [xi0], []
    for k in range(7):
        xi, row = reference_step(states[-1], P, DEFAULT_STRUCTURE, k * 1e-3, k >= 3)
        states.append(xi)
        rows.append(row)
    np.testing.assert_array_equal(run.states, [states[0], states[3], states[6]])
    np.testing.assert_array_equal(run.metrics, rows)
    switched = run_reference(xi0, P, DEFAULT_STRUCTURE, 4, k_switch=3)
    nominal = run_reference(xi0, P, DEFAULT_STRUCTURE, 4, NEVER)
    np.testing.assert_array_equal(switched.states[:4], nominal.states[:4])
    assert not np.array_equal(switched.states[4], nominal.states[4])


def test_a_diverging_run_stops_at_the_first_non_finite_state(x0: np.ndarray, u0: np.ndarray) -> None:
    P = loop_params(x0, dt=0.2)  # far too coarse a step: the loop blows up
    run = run_reference(initial_loop_state(x0, u0, P, DEFAULT_STRUCTURE), P, DEFAULT_STRUCTURE,
                        100, NEVER, record_every=3)
    assert run.failed == (f"non-finite state at step {run.steps_done} "
                          "(OverflowError: math range error)")
    assert 0 < run.steps_done < 100
    assert run.metrics.shape == (run.steps_done, len(STEP_METRICS))
    assert run.states.shape[0] == run.steps_done // 3 + 1 and np.all(np.isfinite(run.states))


def test_a_model_fault_at_the_first_step_is_reported(x0: np.ndarray, u0: np.ndarray) -> None:
    P = loop_params(x0)
    xi0 = initial_loop_state(x0, u0, P, DEFAULT_STRUCTURE)
    xi0[0] = 0.0  # V = 0: the model divides by V
    run = run_reference(xi0, P, DEFAULT_STRUCTURE, 10, NEVER)
    assert run.steps_done == 0 and run.failed.startswith("non-finite state at step 0")
    assert run.metrics.shape == (0, len(STEP_METRICS)) and run.states.shape == (1, xi0.size)


def test_the_unmodeled_terms_enter_V_gamma_and_q_and_leave_the_pitch_rate(x0: np.ndarray, u0: np.ndarray) -> None:
    """Around t = pi/2 with w = 1, d(t) ~ amp over one step: V, gamma, q move by ~amp dt, while
    gamma + alpha (pitch attitude) integrates q alone: it moves by only ~amp_q dt^2 / 2."""
    amp = np.array([0.01, 1e-3, 1e-2])
    P = loop_params(x0, dist_freq=(1, 1, 1))
    P_d = loop_params(x0, dist_freq=(1, 1, 1), dist_amp=amp)
    xi0 = initial_loop_state(x0, u0, P, DEFAULT_STRUCTURE)
    plain, _ = reference_step(xi0, P, DEFAULT_STRUCTURE, math.pi / 2, False)
    disturbed, _ = reference_step(xi0, P_d, DEFAULT_STRUCTURE, math.pi / 2, False)
    delta = disturbed[:7] - plain[:7]
    np.testing.assert_allclose(delta[[0, 2, 4]], amp * 1e-3, rtol=1e-2)
    assert abs(delta[2] + delta[3]) < 0.02 * abs(delta[2])  # a wrong sign on alpha' gives 2


def test_the_curved_reference_matches_the_compiled_curved_loop() -> None:
    """The reference built from generated/curved/ (its emitted Python model) against the compiled
    curved loop: the same plant states over 3 s with a switch, far apart from the flat model's."""
    from ahv_codegen.core import scenario as scenarios
    from ahv_codegen.derive.models import load
    from ahv_codegen.sim.simulate import simulate

    def both(model: str) -> tuple[np.ndarray, np.ndarray]:
        s = scenarios.load("paper", {"model": model, "t_final": 3.0,
                                     "uncertainty": {"t_switch": 1.0}})
        compiled = simulate(s)
        inputs = run_inputs(s, compiled.trim.state, compiled.trim.input)
        xi0 = initial_loop_state(inputs.x0, inputs.u0, inputs.P, inputs.structure, model)
        reference = run_reference(xi0, inputs.P, inputs.structure, inputs.n_steps,
                                  inputs.k_switch, record_every=inputs.log_every,
                                  model_name=model)
        logged = np.stack([compiled[n] for n in load(model).state_names], axis=1)
        return logged, reference.states[:, loop_state_layout(inputs.structure).slice("x")]

    compiled, reference = both("curved")
    assert compiled.shape == reference.shape
    scale = np.max(np.abs(reference), axis=0)
    assert np.max(np.abs(compiled - reference) / np.where(scale > 0, scale, 1.0)) < 1e-9
    _, flat = both("ahv")
    alpha = load("curved").state_index("alpha")
    assert np.max(np.abs(flat[:, alpha] - reference[:, alpha])) > 1e-3  # another trim, run
