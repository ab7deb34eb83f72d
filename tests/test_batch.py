"""The lane-batched rollout is the scalar rollout, run by run: a batch of runs with mixed
parameters (controllers, corners, switch times, noise seeds), one of them diverging mid-way,
equals the same runs done one by one through simulate(), bit for bit: the lanes compute the
scalar loop's operations in its order, and the default flags let the compiler neither contract
multiply-adds nor rewrite divisions (it would do either differently in vector and scalar code).
A test with contraction on shows that the equality checks can fail."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from ahv_codegen.compiled import batch_library as batch
from ahv_codegen.compiled import build, loop_library, model
from ahv_codegen.core import scenario as scenarios
from ahv_codegen.sim.batch import simulate_batch
from ahv_codegen.derive.loop_layout import log_columns, loop_state_layout
from ahv_codegen.compiled.params import structure_of
from ahv_codegen.core.scenario import model_of
from ahv_codegen.sim.simulate import simulate

CONTRACTING_FLAGS = ("-ffp-contract=fast", "-freciprocal-math")


def _scenarios() -> list[dict]:
    quiet = {"seed": 0, "V": 1e-6, "h": 1e-7, "gamma": 1e-9, "alpha": 1e-9, "q": 1e-9}
    runs = [
        {"uncertainty": {"delta": 0.2, "t_switch": 3.0}},
        {"controller": "dsc", "uncertainty": {"delta": 0.1, "t_switch": 5.0,
                                              "signs": [1, -1, -1, 1, -1, -1]}},
        # the -50 m/s step rbf-dsc cannot fly: diverges (|alpha|) at about 7.5 s
        {"reference": {"dV": -50.0}, "uncertainty": {"delta": 0.2, "t_switch": 2.0}},
        {"controller": "rbf-dsc-robust", "uncertainty": {"delta": 0.2, "t_switch": 4.0,
                                                         "signs": [-1, -1, -1, 1, -1, -1]}},
        {"controller": "rbf-dsc-nodamp", "uncertainty": {"delta": 0.15, "t_switch": 1.0,
                                                         "signs": [-1, 1, 1, -1, 1, 1]}},
        # two noisy runs (another structure: a group of their own), different seeds
        {"noise": {**quiet, "seed": 11}, "uncertainty": {"delta": 0.2, "t_switch": 2.0}},
        {"noise": {**quiet, "seed": 12}, "controller": "dsc"},
    ]
    return [scenarios.load("paper", {"t_final": 12.0, **r}) for r in runs]


def _forget_libraries() -> None:
    """Every library loaded so far, the model's too (the trim uses it), is loaded again: none
    built under other flags may serve a later test."""
    loop_library.load_loop.cache_clear()
    batch.load_batch.cache_clear()
    model.load_model.cache_clear()


@pytest.fixture
def contracting(monkeypatch: pytest.MonkeyPatch):
    """Both libraries built with multiply-adds fused and divisions rewritten."""
    base = tuple(f for f in build.default_flags() if f != "-ffp-contract=off")
    monkeypatch.setattr(build, "default_flags", lambda: (*base, *CONTRACTING_FLAGS))
    _forget_libraries()
    yield
    _forget_libraries()


def _close(actual: np.ndarray, desired: np.ndarray, rtol: float, groups) -> None:
    """Equal to rtol relative to the largest magnitude of each group of elements (a log column,
    a field of the loop state): a term that cancels to 1e-17 is compared at its column's scale."""
    assert actual.shape == desired.shape
    for group in groups:
        scale = np.max(np.abs(desired[group]), initial=0.0)
        np.testing.assert_allclose(actual[group], desired[group], rtol=0, atol=rtol * scale)


def _compare(batched, scalar, rtol: float) -> None:
    for b, s in zip(batched, scalar, strict=True):
        assert b.columns == s.columns == log_columns(model_of(s.scenario))
        assert (b.divergence is None) == (s.divergence is None)
        if s.divergence is not None:
            assert (b.divergence.reason, b.divergence.step) == (s.divergence.reason,
                                                                s.divergence.step)
            _close(b.divergence.state, s.divergence.state, rtol, [slice(i, i + 1) for i in range(7)])
        layout = loop_state_layout(structure_of(s.scenario))
        _close(b.log, s.log, rtol, [(slice(None), j) for j in range(s.log.shape[1])])
        _close(b.final_state, s.final_state, rtol, [layout.slice(f.name) for f in layout.fields])
        for key, value in s.metrics.items():
            if key == "wall_seconds":
                continue
            if isinstance(value, float):
                assert b.metrics[key] == pytest.approx(value, rel=rtol, abs=0), key
            else:
                assert b.metrics[key] == value, key


def test_a_mixed_batch_with_a_divergence_is_the_runs_one_by_one_bit_for_bit() -> None:
    runs = _scenarios()
    # slices of 5000 steps: the diverging lane stops in the second, idles in the third
    batched = simulate_batch(runs, lanes=4, chunk_steps=5000)
    scalar = [simulate(s, chunk_steps=5000) for s in runs]
    assert scalar[2].divergence is not None and 4000 < scalar[2].divergence.step < 10000
    assert sum(r.divergence is None for r in scalar) == len(runs) - 1
    _compare(batched, scalar, rtol=0.0)
    steps = [r.metrics["steps"] for r in batched]
    assert steps[2] == batched[2].divergence.step and set(steps[:2] + steps[3:]) == {12000}


def _short_runs() -> list[dict]:
    runs = [scenarios.load("paper", {**s, "t_final": 3.0,
                                     "uncertainty": {**s["uncertainty"], "t_switch": 1.0}})
            for s in _scenarios()]
    runs[2] = scenarios.load("paper", {"reference": {"dV": -50.0}, "t_final": 9.0,
                                       "uncertainty": {"delta": 0.2, "t_switch": 2.0}})
    return runs


def test_with_contraction_the_batch_agrees_only_to_rounding(contracting) -> None:
    """What the default flags' -ffp-contract=off buys: with fused multiply-adds the compiler
    fuses differently in vector and scalar code, and the bit-for-bit check fails."""
    runs = _short_runs()
    batched = simulate_batch(runs)
    scalar = [simulate(s) for s in runs]
    assert scalar[2].divergence is not None
    _compare(batched, scalar, rtol=1e-9)
    with pytest.raises(AssertionError):
        _compare(batched, scalar, rtol=0.0)


def test_lanes_one_is_the_scalar_path_and_bad_lanes_are_refused() -> None:
    run = scenarios.load("paper", {"t_final": 0.5})
    (one,) = simulate_batch([run], lanes=1)
    np.testing.assert_array_equal(one.log, simulate(run).log)
    for bad in (0, -1, 65, 2.5, True):
        with pytest.raises(ValueError, match="lanes"):
            simulate_batch([run], lanes=bad)


def test_a_batched_library_of_other_layouts_is_a_build_error(monkeypatch) -> None:
    """A cached library whose sizes are not this code's is refused as a BuildError (one line
    through the commands), not a bare RuntimeError."""
    real = batch.loop_param_layout
    monkeypatch.setattr(batch, "loop_param_layout",
                        lambda s, *, model: type("L", (), {"size": real(s, model=model).size + 1}))
    batch.load_batch.cache_clear()
    try:
        with pytest.raises(build.BuildError, match="clear the cache"):
            batch.load_batch(structure_of(scenarios.load("paper")))
    finally:
        batch.load_batch.cache_clear()


def test_campaign_lanes_flag_bad_value_is_one_line_exit_2(tmp_path) -> None:
    done = subprocess.run([sys.executable, "-m", "ahv_codegen.campaign", "--corners", "--lanes",
                           "0", "--out", str(tmp_path / "c")], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 2 and len(done.stderr.strip().splitlines()) == 1, done.stderr
    assert "--lanes" in done.stderr and not (tmp_path / "c").exists()


def test_the_batched_source_is_deterministic_and_strict_c99(tmp_path) -> None:
    from ahv_codegen.derive.batch_emit import batch_source
    from ahv_codegen.derive.loop_layout import DEFAULT_STRUCTURE

    text = batch_source(DEFAULT_STRUCTURE, 2)
    assert text == batch_source(DEFAULT_STRUCTURE, 2)
    source = tmp_path / "batch.c"
    source.write_text(text)
    done = subprocess.run([*build.compiler_command(), "-std=c99", "-pedantic", "-Wall", "-Wextra",
                           "-Werror", "-Wno-unused-parameter", "-fsyntax-only", str(source)],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr


def test_a_run_gives_the_same_numbers_in_any_lane_and_alone() -> None:
    runs = [scenarios.load("paper", {"t_final": 4.0, "uncertainty": {
        "delta": 0.2, "t_switch": 1.0, "signs": [(-1.0) ** (i >> j & 1) for j in range(6)]}})
        for i in (0, 27, 59)]
    forward = simulate_batch(runs, lanes=4)
    backward = simulate_batch(runs[::-1], lanes=4)[::-1]
    alone = simulate_batch(runs[1:2], lanes=4)
    for a, b in zip(forward, backward):
        np.testing.assert_array_equal(a.log, b.log)
        np.testing.assert_array_equal(a.final_state, b.final_state)
    np.testing.assert_array_equal(alone[0].log, forward[1].log)
    assert {k: v for k, v in alone[0].metrics.items() if k != "wall_seconds"} == \
        {k: v for k, v in forward[1].metrics.items() if k != "wall_seconds"}


def test_a_batched_campaign_is_the_scalar_campaign(tmp_path) -> None:
    from concurrent.futures import ThreadPoolExecutor

    from ahv_codegen.studies.campaign import CampaignSpec, run_campaign

    spec = CampaignSpec.create(samples=6, delta=0.2, t_final=4.0, t_switch=1.0, seed=3)
    with ThreadPoolExecutor(1) as pool:
        batched = run_campaign(spec, tmp_path / "batched", pool, plots=False, lanes=4)
        scalar = run_campaign(spec, tmp_path / "scalar", pool, plots=False, lanes=1)
    assert batched.summary["timing"]["lanes"] == 4 and scalar.summary["timing"]["lanes"] == 1
    assert [r["run"] for r in batched.records] == list(range(6))
    for b, s in zip(batched.records, scalar.records, strict=True):
        assert b["definition"] == s["definition"] and b["divergence"] == s["divergence"]
        assert {k: v for k, v in b["metrics"].items() if k != "wall_seconds"} == \
            {k: v for k, v in s["metrics"].items() if k != "wall_seconds"}
