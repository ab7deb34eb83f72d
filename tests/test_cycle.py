"""osc_delta_e tells a limit cycle from noise: rbf-dsc's elevator cycle at corner 59 (Delta 0.2)
is `oscillating`; rbf-dsc-robust settled under the conditions table's white sensor noise, as
busy by osc_delta_e, is not (its spectrum has no line: sim/cycle.py). Both ways: the scalar
run and the lane-batched one (which drops its log once the metrics are made)."""

from __future__ import annotations

import numpy as np
import pytest

from ahv_codegen.core import scenario as scenarios
from ahv_codegen.sim.batch import simulate_batch
from ahv_codegen.sim.cycle import line_ratio
from ahv_codegen.sim.simulate import simulate
from ahv_codegen.studies.conditions import CONDITIONS
from ahv_codegen.studies.points import corner_signs

CYCLE = {"controller": "rbf-dsc", "uncertainty": {"delta": 0.2, "signs": list(corner_signs(59, 6))}}
NOISY = {"controller": "rbf-dsc-robust", **CONDITIONS["sensor noise"]}


@pytest.fixture(scope="module")
def both() -> list:
    runs = [scenarios.load("paper", CYCLE), scenarios.load("paper", NOISY)]
    return [[simulate(s) for s in runs], simulate_batch(runs, lanes=2, log=False)]


def test_the_limit_cycle_is_oscillating_and_the_noise_is_not(both: list) -> None:
    for cycle, noisy in both:
        bound = cycle.scenario["track"]
        assert cycle.metrics["status"] == "oscillating"
        assert cycle.metrics["osc_line"] > 100 * bound["osc_line"]
        # the noise keeps delta_e as busy as the bound on its own would call oscillating ...
        assert noisy.metrics["osc_delta_e"] > 5 * bound["osc_delta_e"]
        # ... without a line in its spectrum
        assert noisy.metrics["osc_line"] < bound["osc_line"] / 3
        assert noisy.metrics["status"] == "ok" and not noisy.metrics["oscillating"]
    assert both[0][0].metrics == {**both[1][0].metrics,
                                  "wall_seconds": both[0][0].metrics["wall_seconds"]}


def test_the_line_test_finds_a_sine_in_white_noise_and_not_the_noise_alone() -> None:
    """A 0.57 Hz sine of half the noise's power is a line above the default bound (30)."""
    rng = np.random.default_rng(5)
    t = np.arange(0.0, 120.0, 0.05)
    noise = 0.01 * rng.standard_normal(len(t))
    assert line_ratio(t, noise, 20.0) < 10
    assert line_ratio(t, noise + 0.01 * np.sin(2 * np.pi * 0.57 * t), 20.0) > 30
    assert line_ratio(t, noise, 118.0) is None  # too little after t0: no data, not a number
