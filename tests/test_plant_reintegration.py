"""The plant of the closed loop is the spec's model: re-integrating the logged controls through an
independent implementation of the equations (tests/sympy_reference.py) reproduces the logged
states."""

from __future__ import annotations

import numpy as np

from ahv_codegen.core import scenario as scenarios
from ahv_codegen.derive.models import DEFAULT_MODEL
from ahv_codegen.sim.simulate import simulate
from sympy_reference import spec_state_derivative

STATE = DEFAULT_MODEL.state_names


def test_logged_controls_through_the_spec_equations_reproduce_the_logged_states() -> None:
    s = scenarios.load("paper", {"t_final": 3.0, "log_interval": 0.001,
                                 "uncertainty": {"t_switch": 1.0}})
    r = simulate(s)
    assert not r.diverged
    dt, k_switch = s["dt"], round(s["uncertainty"]["t_switch"] / s["dt"])
    p_true = s["uncertainty"]["delta"] * np.array(s["uncertainty"]["signs"])
    logged = np.column_stack([r[c] for c in STATE])
    controls = np.column_stack([r[c] for c in DEFAULT_MODEL.input_names])
    assert len(logged) == round(s["t_final"] / dt) + 1  # one row per step, both ends

    def field(x: np.ndarray, u: np.ndarray, p: np.ndarray) -> np.ndarray:
        return spec_state_derivative(x[None, :], u[None, :], p[None, :])[0]

    x = logged[0].copy()
    replay = [x]
    for k in range(len(logged) - 1):
        u, p = controls[k], (p_true if k >= k_switch else np.zeros(DEFAULT_MODEL.n_params))
        k1 = field(x, u, p)
        k2 = field(x + dt / 2 * k1, u, p)
        k3 = field(x + dt / 2 * k2, u, p)
        k4 = field(x + dt * k3, u, p)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        replay.append(x)
    replay = np.array(replay)
    scale = np.abs(logged).max(axis=0)
    worst = (np.abs(replay - logged).max(axis=0) / scale)
    assert np.all(worst <= 1e-9), dict(zip(STATE, worst))
