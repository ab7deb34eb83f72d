"""The paper's experiment: Table 5 targets, the 20 % improvement over DSC, smooth controls."""

from __future__ import annotations

import numpy as np
import pytest

from ahv_codegen.core import scenario as scenarios
from ahv_codegen.sim.simulate import SimResult, simulate

PAPER_RMS_V, PAPER_RMS_H = 0.074, 0.038  # Table 5, the paper's RBF-DSC at Delta = 20 %


@pytest.fixture(scope="module")
def runs() -> dict[tuple[str, float], SimResult]:
    out = {}
    for delta in (0.1, 0.2):
        for controller in ("rbf-dsc", "dsc"):
            s = scenarios.load("paper", {"controller": controller, "uncertainty": {"delta": delta}})
            out[controller, delta] = simulate(s)
    return out


def test_rbf_dsc_beats_the_papers_table_5(runs) -> None:
    m = runs["rbf-dsc", 0.2].metrics
    assert not m["diverged"]
    assert m["rms_V"] <= PAPER_RMS_V and m["rms_h"] <= PAPER_RMS_H, m
    # the aim: half the paper's numbers
    assert m["rms_V"] <= PAPER_RMS_V / 2 and m["rms_h"] <= PAPER_RMS_H / 2, m


@pytest.mark.parametrize("delta", [0.1, 0.2])
def test_after_the_switch_rbf_dsc_is_at_least_20_percent_better_than_dsc(runs, delta) -> None:
    rbf, dsc = runs["rbf-dsc", delta].metrics, runs["dsc", delta].metrics
    assert rbf["rms_V_after"] <= 0.8 * dsc["rms_V_after"], (rbf["rms_V_after"], dsc["rms_V_after"])
    assert rbf["rms_h_after"] <= 0.8 * dsc["rms_h_after"], (rbf["rms_h_after"], dsc["rms_h_after"])


#: The commands carry ~1e-9 of rounding noise (the channel states are differences of numbers of
#: order 1e4); a step-to-step change below this is not motion of the actuator.
RESOLUTION = 1e-8


def reversals_per_second(t: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Direction reversals of a full-rate command, counted in 1 s bins."""
    du = np.diff(u)
    moving = np.abs(du) > RESOLUTION
    direction = np.sign(du[moving])
    flips = t[1:][moving][1:][direction[1:] != direction[:-1]]
    return np.histogram(flips, bins=np.arange(0.0, t[-1] + 1.0, 1.0))[0]


@pytest.mark.slow
def test_controls_are_smooth_without_chattering() -> None:
    """Chattering is the command reversing direction from step to step; count the reversals.

    Logged at every step (1 ms), each command may reverse a few times in a second during the
    transients (start, parameter switch) and not otherwise; its total variation stays small.
    """
    r = simulate(scenarios.load("paper", {"log_interval": 0.001}))
    assert len(r["t"]) == r.metrics["steps"] + 1
    for name, tv_bound in (("eta_c", 0.01), ("delta_e", 0.02)):
        per_second = reversals_per_second(r["t"], r[name])
        assert per_second.max() <= 10, (name, per_second.max(), int(per_second.argmax()))
        assert per_second.sum() <= 100, (name, per_second.sum())
        assert r.metrics[f"tv_{name}"] <= tv_bound, (name, r.metrics[f"tv_{name}"])


def test_reversal_count_detects_chattering() -> None:
    """The measure itself: a command switching every step is flagged, a smooth one is not."""
    t = np.arange(0.0, 2.0, 0.001)
    smooth = 0.01 * np.sin(2 * np.pi * 0.5 * t)
    chatter = smooth + 1e-4 * (-1.0) ** np.arange(len(t))
    assert reversals_per_second(t, smooth).max() <= 2
    assert reversals_per_second(t, chatter).max() >= 900


def test_lyapunov_function_settles_after_the_switch(runs) -> None:
    """L(t) of seed eq. 30 (surfaces and filter errors) ends near where it was before the switch."""
    r = runs["rbf-dsc", 0.2]
    t, L_h = r["t"], r["L_h"]
    assert np.all(np.isfinite(L_h)) and np.all(L_h >= 0)
    peak_after = L_h[(t >= 80) & (t < 100)].max()
    assert L_h[t >= 190].max() < 0.01 * peak_after
