"""Hostile inputs, signals, buffer lengths, cache directories: the guarantees of the README."""

from __future__ import annotations

import json
import math
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import tomli_w
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ahv_codegen.core import scenario as scenarios
from ahv_codegen.compiled.build import BuildError, LibrarySpec, ensure_library
from ahv_codegen.core.paths import GENERATED_DIR, PROJECT_ROOT
from ahv_codegen.cli.sim import main
from ahv_codegen.sim.simulate import simulate

LEAVES = [(section, key, rule) for section, table in scenarios.SCHEMA.items()
          if isinstance(table, dict) for key, rule in table.items()]
TOP = [(None, key, rule) for key, rule in scenarios.SCHEMA.items() if not isinstance(rule, dict)]


def bad_values(rule: scenarios.Rule) -> st.SearchStrategy:
    """Values the rule must refuse."""
    wrong_type = st.one_of(st.text(max_size=5), st.booleans(), st.dictionaries(
        st.text(min_size=1, max_size=3), st.integers(), max_size=2))
    if rule.kind == "str":
        if rule.choices:
            return st.one_of(wrong_type.filter(lambda v: not isinstance(v, str)),
                             st.text(max_size=8).filter(lambda v: v not in rule.choices),
                             st.floats(allow_nan=True))
        return st.one_of(st.integers(), st.floats(), st.booleans(), st.just(""))
    if rule.kind == "bool":
        return st.one_of(st.integers(), st.floats(), st.text(max_size=5))
    non_finite = st.sampled_from([math.nan, math.inf, -math.inf])
    above = st.floats(min_value=rule.hi, allow_infinity=False, allow_nan=False,
                      exclude_min=True) if math.isfinite(rule.hi) else st.nothing()
    below = st.floats(max_value=rule.lo, allow_infinity=False, allow_nan=False,
                      exclude_max=not rule.positive) if math.isfinite(rule.lo) else st.nothing()
    scalar_bad = st.one_of(non_finite, above, below, wrong_type)
    if rule.length:
        good = st.floats(min_value=max(rule.lo, -1e6), max_value=min(rule.hi, 1e6))
        return st.one_of(
            scalar_bad,  # not a list at all
            st.lists(good, max_size=8).filter(lambda v: len(v) != rule.length),
            st.integers(0, rule.length - 1).flatmap(lambda i: st.tuples(
                st.just(i), st.one_of(non_finite, above, below, st.text(max_size=3))).map(
                lambda pair: [pair[1] if j == pair[0] else rule.lo if rule.lo > -1e9 else 0.0
                              for j in range(rule.length)])))
    if rule.kind == "int":
        return st.one_of(scalar_bad, st.floats(0.5, 0.9))
    return scalar_bad


@st.composite
def invalid_scenarios(draw) -> tuple[dict, str]:
    """A scenario table with one invalid entry, and the key the error must name."""
    choice = draw(st.sampled_from(["value"] * 4 + ["unknown"]))
    if choice == "unknown":
        section = draw(st.sampled_from([None] + [s for s, t in scenarios.SCHEMA.items()
                                                 if isinstance(t, dict)]))
        key = draw(st.text(alphabet="abcdefghijklmnopqrstuvwxyz_", min_size=1, max_size=10))
        known = scenarios.SCHEMA if section is None else scenarios.SCHEMA[section]
        if key in known:
            key = key + "_unknown"
        data = {key: 1.0} if section is None else {section: {key: 1.0}}
        return data, key if section is None else f"{section}.{key}"
    section, key, rule = draw(st.sampled_from(LEAVES + TOP))
    value = draw(bad_values(rule))
    data = {key: value} if section is None else {section: {key: value}}
    return data, key if section is None else f"{section}.{key}"


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(case=invalid_scenarios())
def test_fuzzed_invalid_scenarios_exit_2_with_a_message_naming_the_key(case, tmp_path_factory,
                                                                      capsys) -> None:
    data, key = case
    folder = tmp_path_factory.mktemp("fuzz")
    path = folder / "bad.toml"
    path.write_text(tomli_w.dumps(data))
    out = folder / "out"
    assert main(["--scenario", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and key in err[0] and "Traceback" not in err[0], (data, err)
    assert not out.exists()


FLAGS = ["--delta", "--t-final", "--dt", "--controller", "--scenario"]


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(flag=st.sampled_from(FLAGS),
       value=st.one_of(st.text(max_size=12), st.sampled_from(["nan", "inf", "-inf", "-1", "1e9",
                                                              "0", "1e-9", "--", "0x10"])))
def test_fuzzed_bad_flags_exit_2_without_a_traceback(flag, value, tmp_path_factory, capsys) -> None:
    folder = tmp_path_factory.mktemp("flags")
    argv = [flag, value, "--out", str(folder / "out")]
    try:
        valid = scenarios.load(value) if flag == "--scenario" else None
    except scenarios.ScenarioError:
        valid = None
    if flag == "--scenario" and valid is not None:
        return  # a real builtin name: not bad input
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse rejects a value that is not a number
        code = exc.code
    err = capsys.readouterr().err
    if code == 0:  # the value happened to be valid (e.g. --dt 0.001): nothing to check here
        return
    assert code == 2, (argv, err)
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, (argv, err)
    assert not (folder / "out").exists() or list((folder / "out").iterdir()) == []


def test_scenario_files_are_data_only(tmp_path: Path, capsys) -> None:
    """Nothing in a scenario is evaluated: code in a string is just a wrong value."""
    marker = tmp_path / "pwned"
    path = tmp_path / "evil.toml"
    path.write_text(f't_final = "__import__(\'os\').system(\'touch {marker}\')"\n'
                    f'name = "__import__(\'os\').system(\'touch {marker}\')"\n')
    assert main(["--scenario", str(path), "--out", str(tmp_path / "out")]) == 2
    assert not marker.exists()
    for source in (PROJECT_ROOT / "src").rglob("*.py"):
        text = source.read_text()
        assert not re.search(r"\b(eval|exec)\s*\(|pickle\.loads?|yaml\.load\(", text), source


@pytest.mark.parametrize("t_final, log_interval", [(1.234, 0.05), (0.999, 0.007), (2.0, 0.05),
                                                   (0.01, 0.05)])
def test_logged_rows_are_exactly_the_expected_ones(t_final, log_interval) -> None:
    """Rows at steps 0, K, 2K, ... <= n: never one more, never one past the buffer."""
    s = scenarios.load("paper", {"t_final": t_final, "log_interval": log_interval})
    n, K = round(t_final / s["dt"]), max(1, round(log_interval / s["dt"]))
    expected = n // K + 1
    whole = simulate(s)
    chunked = simulate(s, chunk_steps=K * 3 + 1)
    assert len(whole.log) == len(chunked.log) == expected
    np.testing.assert_array_equal(whole["t"], np.arange(expected) * K * s["dt"])
    np.testing.assert_array_equal(whole.log, chunked.log)


def test_a_run_that_fills_the_log_buffer_exactly() -> None:
    s = scenarios.load("paper", {"t_final": 20.0, "log_interval": 0.005})
    r = simulate(s)
    assert len(r.log) == 4001 and r["t"][-1] == pytest.approx(20.0)


@pytest.mark.slow
@pytest.mark.parametrize("signum, code", [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_a_signal_during_a_long_run_leaves_no_outputs(signum, code, tmp_path: Path) -> None:
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "ahv_codegen.sim", "--t-final", "2500",
                             "--out", str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    deadline = time.time() + 60
    while not out.exists() and time.time() < deadline:  # the folder is made before the run
        time.sleep(0.05)
    time.sleep(0.5)
    proc.send_signal(signum)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == code, err
    assert "no outputs written" in err and "Traceback" not in err
    assert list(out.iterdir()) == []


def test_an_unwritable_cache_directory_is_a_clear_error(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("AHV_CODEGEN_CACHE", "/proc/ahv-codegen-cache")
    with pytest.raises(BuildError, match="cache directory /proc/ahv-codegen-cache cannot be "
                                         "created .*: set AHV_CODEGEN_CACHE"):
        ensure_library(LibrarySpec("ahv_model", (GENERATED_DIR / "ahv_model.c",)))


def test_an_unwritable_cache_gives_exit_1_with_one_line(tmp_path: Path) -> None:
    env = {**os.environ, "AHV_CODEGEN_CACHE": "/proc/ahv-codegen-cache"}
    done = subprocess.run([sys.executable, "-m", "ahv_codegen.sim", "--t-final", "1", "--out",
                           str(tmp_path / "out")], capture_output=True, text=True, env=env)
    assert done.returncode == 1
    assert len(done.stderr.strip().splitlines()) == 1 and "AHV_CODEGEN_CACHE" in done.stderr


def test_a_non_finite_controller_state_stops_the_run() -> None:
    """A NaN weight that the saturated commands would hide is still caught, one step later."""
    from ahv_codegen.compiled.loop_library import load_loop
    from ahv_codegen.compiled.params import run_inputs
    from ahv_codegen.derive.loop_layout import loop_state_layout
    from conftest import SUMMARY_FIELDS

    s = scenarios.load("paper", {"t_final": 1.0})
    point = simulate(scenarios.load("paper", {"t_final": 0.01})).trim
    inputs = run_inputs(s, point.state, point.input)
    loop = load_loop(inputs.structure)
    xi0 = np.asarray(loop.init(inputs.x0, inputs.u0, inputs.P)).ravel()
    for value in (np.nan, np.inf):
        bad = xi0.copy()
        bad[loop_state_layout(inputs.structure).slice("theta_h2")][3] = value
        _, _, acc = loop.rollout(bad, inputs.P, inputs.run, np.zeros(len(SUMMARY_FIELDS)))
        summary = dict(zip(SUMMARY_FIELDS, np.asarray(acc).ravel()))
        assert summary["status"] == 1 and summary["fail_step"] <= 2, (value, summary)


#: Each ordered pair of the schema, the right way round in the paper scenario.
ORDERED = {"limits.eta_c": [0.05, 1.5], "limits.delta_e": [-0.349, 0.349],
           "envelope.V": [3500.0, 6000.0], "envelope.h": [25000.0, 45000.0]}


@pytest.mark.parametrize("key", ORDERED)
@pytest.mark.parametrize("how", ["crossed", "equal"])
def test_a_crossed_or_empty_range_exits_2_naming_its_key(key: str, how: str, tmp_path: Path,
                                                         capsys) -> None:
    section, name = key.split(".")
    lo, hi = ORDERED[key]
    path = tmp_path / "crossed.toml"
    path.write_text(tomli_w.dumps({"t_final": 1.0,
                                   section: {name: [hi, lo] if how == "crossed" else [lo, lo]}}))
    out = tmp_path / "out"
    assert main(["--scenario", str(path), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"error: {key}: lower limit"), err
    assert not out.exists()


#: Runs that leave the envelope on each side, or the alpha limit: the overrides, the reason
#: and what the state at the stop must show. Cruise is V = 4590.288 m/s, h = 33528 m with alpha
#: 0.0475 rad; the reference steps are +-50 (m/s, m), the alpha limit is passed climbing.
LEAVING = {
    "h above": ({"envelope": {"h": [25000.0, 33540.0]}}, "h outside envelope",
                lambda x: x[1] > 33540.0),
    "h below": ({"reference": {"dh": -50.0}, "envelope": {"h": [33516.0, 45000.0]}},
                "h outside envelope", lambda x: x[1] < 33516.0),
    "V above": ({"envelope": {"V": [3500.0, 4600.0]}}, "V outside envelope",
                lambda x: x[0] > 4600.0),
    "V below": ({"reference": {"dV": -50.0}, "envelope": {"V": [4588.0, 6000.0]}},
                "V outside envelope", lambda x: x[0] < 4588.0),
    "alpha above": ({"envelope": {"alpha_max": 0.05}}, "|alpha| above limit",
                    lambda x: abs(x[3]) > 0.05),
}


@pytest.mark.parametrize("case", LEAVING)
def test_leaving_the_envelope_exits_3_with_the_reason(case: str, tmp_path: Path, capsys) -> None:
    overrides, reason, outside = LEAVING[case]
    path = tmp_path / "edge.toml"
    path.write_text(tomli_w.dumps({"t_final": 30.0, **overrides}))
    out = tmp_path / "out"
    assert main(["--scenario", str(path), "--out", str(out), "--quiet"]) == 3
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"diverged: {reason} at t = "), err
    stop = json.loads((out / "metrics.json").read_text())["divergence"]
    assert stop["reason"] == reason and 0 < stop["time"] < 30.0
    assert outside(stop["state"]), stop
