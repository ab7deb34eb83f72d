"""rbf-dsc-robust's observer follows the sensors the scenario declares: per channel the
steady-state Kalman gain against the declared sigma (robust.process_noise, compiled/params),
never the noise realised; sigma = 0 is the perfect-sensor design exactly. That the noisy
conditions row flies with these gains and no observer key: tests/test_cycle.py (status ok)."""

from __future__ import annotations

import numpy as np
import pytest

from ahv_codegen.compiled.params import observer_gains, run_inputs
from ahv_codegen.core import scenario as scenarios
from ahv_codegen.sim.simulate import start_trim
from ahv_codegen.studies.conditions import NOISE

ROBUST = {"controller": "rbf-dsc-robust"}
HAND_TUNED = [5.0, 0.2, 2.0, 3.0, 10.0, 0.0, 0.0]  # the gains once kept for NOISE by hand


def params(overrides: dict) -> np.ndarray:
    s = scenarios.load("paper", {**ROBUST, **overrides})
    point = start_trim(s)
    return run_inputs(s, point.state, point.input).P


def test_perfect_sensors_give_the_perfect_sensor_design_exactly() -> None:
    off = {"robust": {"process_noise": [0.0] * 7}}
    assert observer_gains(scenarios.load("paper", ROBUST)) == [0.0] * 7
    assert np.array_equal(params({}), params(off))


def test_the_declared_sigmas_give_the_kalman_gains_and_the_realised_noise_does_not() -> None:
    s = scenarios.load("paper", {**ROBUST, "noise": NOISE})
    np.testing.assert_allclose(observer_gains(s), HAND_TUNED, rtol=2e-4)
    sigma, w, dt = NOISE["h"], s["robust"]["process_noise"][1], s["dt"]
    assert observer_gains(s)[1] == pytest.approx(w / (sigma * np.sqrt(dt)), rel=1e-12)
    # a tenfold noisier altimeter: a tenfold slower altitude channel, nothing else moves
    loud = observer_gains(scenarios.load("paper", {**ROBUST, "noise": {**NOISE, "h": 10.0}}))
    assert loud[1] == pytest.approx(observer_gains(s)[1] / 10) and loud[0] == observer_gains(s)[0]
    # another noise sequence: the same controller
    assert np.array_equal(params({"noise": NOISE}), params({"noise": {**NOISE, "seed": 7}}))


def test_an_explicit_observer_gain_wins_and_a_huge_gain_is_capped() -> None:
    given = scenarios.load("paper", {**ROBUST, "noise": NOISE,
                                     "robust": {"observer": [1.0, 0, 0, 0, 0, 0, 0]}})
    assert observer_gains(given)[:2] == [1.0, pytest.approx(0.2, rel=2e-4)]
    tiny = scenarios.load("paper", {**ROBUST, "noise": {**NOISE, "q": 1e-12}})
    assert observer_gains(tiny)[4] == 0.5 / tiny["dt"]
