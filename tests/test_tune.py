"""`ahv tune`: CMA-ES over runtime keys on a small seeded objective (short runs, two corners):
it improves over its start, deterministically; a resumed tune ends where the uninterrupted one
does; a bad space or objective is one line, exit 2, nothing written."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from ahv_codegen.core.paths import PROJECT_ROOT
from ahv_codegen.cli import main

#: dsc's altitude gains, half of them off the paper's: a start CMA-ES must improve on.
SPACE = """
sigma = 0.3
["gains.c_h"]
bounds = [0.3, 3.0]
log = true
start = 0.5
["gains.rho_h[0]"]
bounds = [0.5, 3.0]
"""
#: Two corners, 14 s runs switched at 4 s: the re-trim's altitude error is the score.
OBJECTIVE = """
aggregate = "worst"
[metrics]
rms_h_after = 1.0
max_abs_h = 0.2
[[campaign]]
name = "two corners"
delta = [0.2]
corners = [0, 27]
scenario = { t_final = 14.0, uncertainty = { t_switch = 4.0 }, track = { osc_settle = 4.0, final_window = 4.0 } }
[[holdout]]
name = "another corner"
delta = [0.15]
corners = [59]
scenario = { t_final = 14.0, uncertainty = { t_switch = 4.0 }, track = { osc_settle = 4.0, final_window = 4.0 } }
"""


def files(tmp: Path, space: str = SPACE, objective: str = OBJECTIVE) -> tuple[Path, Path]:
    (tmp / "space.toml").write_text(space)
    (tmp / "obj.toml").write_text(objective)
    return tmp / "space.toml", tmp / "obj.toml"


def tune(tmp: Path, out: Path, budget: int = 9, extra: tuple[str, ...] = ()) -> int:
    space, objective = files(tmp)
    return main(["tune", "--controller", "dsc", "--space", str(space), "--objective",
                 str(objective), "--budget", str(budget), "--popsize", "4", "--seed", "3",
                 "--workers", "2", "--out", str(out), "--quiet", *extra])


def history(out: Path) -> list[list[str]]:
    return [line.split(",") for line in (out / "history.csv").read_text().splitlines()]


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    tmp = tmp_path_factory.mktemp("tune")
    assert tune(tmp, tmp / "a") == 0
    return tmp / "a"


def test_tune_improves_over_its_start_and_writes_its_files(reference: Path) -> None:
    rows = history(reference)
    header, body = rows[0], rows[1:]
    score = header.index("score")
    assert len(body) == 9 and body[0][0] == "0"  # generation 0: the start point alone
    start, best = float(body[0][score]), min(float(r[score]) for r in body)
    assert best < 0.9 * start, (start, best)
    text = (reference / "best.toml").read_text()
    assert text.startswith("# dsc tuned by `ahv tune`") and "Objective: worst run" in text
    import tomllib

    overlay = tomllib.loads(text)
    assert overlay["controller"] == "dsc" and set(overlay["gains"]) == {"c_h", "rho_h"}
    assert (reference / "convergence.png").stat().st_size > 1000
    verify = (reference / "verify.json").read_text()
    assert "another corner" in verify and "held-out runs diverged or lost" in verify
    # best.toml is a scenario: the tuned keys fly
    from ahv_codegen.core import scenario as scenarios

    s = scenarios.load(reference / "best.toml")
    assert s["gains"]["c_h"] == overlay["gains"]["c_h"]


def test_the_same_tune_is_the_same_result(reference: Path, tmp_path: Path) -> None:
    assert tune(tmp_path, tmp_path / "b") == 0
    assert history(tmp_path / "b") == history(reference)
    assert (tmp_path / "b" / "best.toml").read_text() == (reference / "best.toml").read_text()


def test_a_killed_tune_resumes_to_the_uninterrupted_result(reference: Path,
                                                           tmp_path: Path) -> None:
    """Killed after generation 1 was saved: what is on disk then is the tune.json and the
    states up to gen_0001 (each written atomically); the rerun continues from there."""
    out = tmp_path / "c"
    shutil.copytree(reference, out)
    for name in ("history.csv", "best.toml", "verify.json", "convergence.png"):
        (out / name).unlink()
    (out / "state" / "gen_0002.json").unlink()
    assert tune(tmp_path, out) == 0
    assert history(out) == history(reference)
    assert (out / "best.toml").read_text() == (reference / "best.toml").read_text()


def test_a_tune_killed_by_sigkill_resumes(reference: Path, tmp_path: Path) -> None:
    """A real kill: the process is SIGKILLed once its first generation is saved."""
    import signal
    import time

    space, objective = files(tmp_path)
    out = tmp_path / "d"
    argv = [sys.executable, "-m", "ahv_codegen.tune", "--controller", "dsc", "--space",
            str(space), "--objective", str(objective), "--budget", "9", "--popsize", "4",
            "--seed", "3", "--workers", "2", "--out", str(out), "--quiet"]
    proc = subprocess.Popen(argv, cwd=PROJECT_ROOT, start_new_session=True)
    deadline = time.monotonic() + 50
    while not (out / "state" / "gen_0001.json").exists() and proc.poll() is None:
        assert time.monotonic() < deadline
        time.sleep(0.05)
    import os

    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    assert not (out / "best.toml").exists() or proc.returncode == 0
    assert subprocess.run(argv, cwd=PROJECT_ROOT, timeout=120).returncode == 0
    assert history(out) == history(reference)


BAD_SPACE = {
    "unknown key": ('["gains.c_x"]\nbounds = [1.0, 2.0]\n', "gains.c_x: unknown key"),
    "structural key": ('["rbf.centres"]\nbounds = [4, 9]\n', "rbf.centres: structural"),
    "a condition": ('["delay.measurement"]\nbounds = [0.0, 0.01]\n', "delay.measurement: struct"),
    "bounds inverted": ('["gains.epsilon"]\nbounds = [2.0, 1.0]\n', "low 2.0 must be below"),
    "log below 0": ('["gains.epsilon"]\nbounds = [0.0, 1.0]\nlog = true\n', "log scale needs"),
    "empty": ("sigma = 0.2\n", "no key to tune"),
}
BAD_OBJECTIVE = {
    "empty campaign": ("[metrics]\nrms_h = 1.0\n", "campaign: empty"),
    "unknown metric": ("[metrics]\nrms_x = 1.0\n[[campaign]]\ncorners = [0]\n",
                       "metrics.rms_x: unknown metric"),
    "unknown condition": ('[metrics]\nrms_h = 1.0\n[[campaign]]\ncondition = "fog"\n',
                          "'fog' is not a row"),
    "bad corner": ("[metrics]\nrms_h = 1.0\n[[campaign]]\ncorners = [64]\n", "corners: got 64"),
    "empty corners": ("[metrics]\nrms_h = 1.0\n[[campaign]]\ncorners = []\n",
                      "corners: an empty list"),
    "unknown case metric": ("[metrics]\nrms_h = 1.0\n[[campaign]]\nmetrics = { rms_q = 1.0 }\n",
                            "metrics.rms_q: unknown metric"),
    "bad scenario key": ("[metrics]\nrms_h = 1.0\n[[campaign]]\nscenario = { dt = -1.0 }\n",
                         "dt: got -1"),
}


@pytest.mark.parametrize("case", [*BAD_SPACE, *BAD_OBJECTIVE])
def test_a_bad_space_or_objective_is_one_line_exit_2_nothing_written(case: str, tmp_path: Path
                                                                      ) -> None:
    space, objective = SPACE, OBJECTIVE
    if case in BAD_SPACE:
        space, expected = BAD_SPACE[case]
    else:
        objective, expected = BAD_OBJECTIVE[case]
    s, o = files(tmp_path, space, objective)
    out = tmp_path / "out"
    done = subprocess.run([sys.executable, "-m", "ahv_codegen.tune", "--controller", "dsc",
                           "--space", str(s), "--objective", str(o), "--out", str(out)],
                          capture_output=True, text=True, timeout=60, cwd=PROJECT_ROOT)
    assert done.returncode == 2, done.stderr
    assert done.stderr.count("\n") == 1 and "Traceback" not in done.stderr
    assert expected in done.stderr, done.stderr
    assert not out.exists()


def test_a_case_scores_by_its_own_metrics(tmp_path: Path) -> None:
    from ahv_codegen.tune.objective import load_objective

    _, path = files(tmp_path, objective=OBJECTIVE.replace(
        'name = "two corners"', 'name = "two corners"\nmetrics = { rms_V = 2.0 }'))
    objective = load_objective(path)
    assert objective.weights(objective.campaign) == [{"rms_V": 2.0}] * 2
    assert objective.weights(objective.holdout) == [{"rms_h_after": 1.0, "max_abs_h": 0.2}]


def test_a_folder_of_another_tune_is_refused_and_left_alone(tmp_path: Path, capsys) -> None:
    out = tmp_path / "other"
    out.mkdir()
    (out / "tune.json").write_text('{"controller": "rbf-dsc"}\n')
    assert tune(tmp_path, out) == 2
    assert "holds a tune of another definition" in capsys.readouterr().err
    assert sorted(p.name for p in out.iterdir()) == ["tune.json"]  # nothing added, no lock left


# --- a space that keeps the paper's design rules (design_rules = true) -----------------------
#
# rbf-dsc's paper gains with r = 0.001: c_v = 3 (floors 1.501, 2.001, 1.001), c_h = 2, 2.5,
# 2.5, 1.5 (floors 1.501, 2.001, 2.001, 1.001), the filters 0.02 s (1/tau >= 0.501), the leaks
# at 2 r / gamma (net h2: gamma 0.5, leak 0.004).

#: Each box lets a candidate break one rule; the words the refusal must say.
BREAKING_SPACES = {
    "a surface gain below its floor": (
        '["gains.c_h[1]"]\nbounds = [1.9, 3.0]\n',
        "gains.c_h[1]'s low bound 1.9 lets a candidate break a design rule: "
        "gains.c_h[1] (ch2) = 1.9 breaks c >= 2 + r = 2.001"),
    "a factor's low end takes one entry below its floor": (
        '["gains.c_v"]\nbounds = [0.6, 1.2]\n',
        "gains.c_v's low bound 0.6 lets a candidate break a design rule: gains.c_v[1] (c2)"),
    "a filter too slow": (
        '["gains.tau_h"]\nbounds = [0.5, 150.0]\nlog = true\n',
        "gains.tau_h's high bound 150 lets a candidate break a design rule: gains.tau_h[0]"),
    # each end of each key holds with the other key at its start; both low do not
    "a leak and its net's gain both low": (
        '["rbf.leak[4]"]\nbounds = [0.004, 0.02]\nstart = 0.01\n'
        '["rbf.gamma[4]"]\nbounds = [0.4, 2.0]\n',
        "rbf.leak[4]'s low bound 0.004 with rbf.gamma[4]'s low bound 0.4 lets a candidate break "
        "a design rule: rbf.leak[4] (net h2) = 0.004 breaks eta >= 2 r / gamma = 0.005"),
    # both low ends and both high ends hold; the gain low with the margin high does not
    "a gain low with the margin high": (
        '["gains.c_h[3]"]\nbounds = [1.0007, 3.0]\n["gains.design_r"]\nbounds = [0.0005, 0.001]\n',
        "gains.c_h[3]'s low bound 1.0007 with gains.design_r's high bound 0.001 lets a candidate"),
    "a gain from 0": (
        '["rbf.gamma[5]"]\nbounds = [0.0, 1.0]\n',
        "rbf.gamma[5]'s low bound 0 (just above it) lets a candidate break a design rule: "
        "rbf.leak[5] (net h3) = 0.02 breaks eta >= 2 r / gamma = 2e+06"),
}

#: Every bound at or inside its rule: the surface gains down to their floors, the h2 net's
#: gain down to where its leak (searched too, from its floor there) still meets it.
KEEPING_SPACE = """
design_rules = true
sigma = 0.6
["gains.c_h[1]"]
bounds = [2.001, 3.0]
start = 2.001
["gains.c_v"]
bounds = [0.667, 1.5]
start = 0.667
["rbf.gamma[4]"]
bounds = [0.2, 2.0]
log = true
["rbf.leak[4]"]
bounds = [0.01, 0.05]
log = true
start = 0.01
["gains.tau_h"]
bounds = [0.5, 2.0]
"""


def run_tune(space: Path, objective: Path, out: Path, *extra: str
             ) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "ahv_codegen.tune", "--controller", "rbf-dsc",
                           "--space", str(space), "--objective", str(objective), "--out",
                           str(out), *extra], capture_output=True, text=True, timeout=120,
                          cwd=PROJECT_ROOT)


@pytest.mark.parametrize("case", BREAKING_SPACES)
def test_a_space_whose_box_breaks_a_design_rule_is_refused(case: str, tmp_path: Path) -> None:
    """One line, exit 2, nothing written; with design_rules off the same box is a tune."""
    box, expected = BREAKING_SPACES[case]
    space, objective = files(tmp_path, "design_rules = true\n" + box)
    done = run_tune(space, objective, tmp_path / "out")
    assert done.returncode == 2, done.stderr
    assert done.stderr.count("\n") == 1 and "Traceback" not in done.stderr
    assert expected in done.stderr, done.stderr
    assert not (tmp_path / "out").exists()
    from ahv_codegen.tune.space import load_space
    from ahv_codegen.core import scenario as scenarios

    space.write_text(box)  # the rules not declared: the box is only checked as scenarios
    assert load_space(space, scenarios.load("paper", {"controller": "rbf-dsc"})).dimensions


def test_a_base_that_breaks_a_rule_no_key_moves_is_refused(tmp_path: Path) -> None:
    (tmp_path / "base.toml").write_text("[gains]\nc_v = [1.2, 3.0, 3.0]\n")
    space, objective = files(tmp_path, 'design_rules = true\n["gains.rho_h"]\nbounds = [0.5, 2.0]\n',
                             'scenario = "base.toml"\n' + OBJECTIVE)
    done = run_tune(space, objective, tmp_path / "out")
    assert done.returncode == 2 and done.stderr.count("\n") == 1, done.stderr
    assert ("the base scenario breaks a design rule no key of the space moves: gains.c_v[0] (c1) "
            "= 1.2 breaks" in done.stderr), done.stderr


def test_every_candidate_of_a_tune_within_the_rules_keeps_them(tmp_path: Path) -> None:
    """A small tune from the floors: every candidate's scenario keeps broken_rules() == [];
    the start sits on three floors, and CMA-ES's candidates come within 1 % of one."""
    import csv

    from ahv_codegen.core import scenario as scenarios
    from ahv_codegen.core.design_rules import broken_rules
    from ahv_codegen.tune.objective import load_objective
    from ahv_codegen.tune.space import load_space, merged

    space_file, objective_file = files(tmp_path, KEEPING_SPACE)
    done = run_tune(space_file, objective_file, tmp_path / "out", "--budget", "9", "--popsize",
                    "4", "--seed", "2", "--workers", "2", "--quiet")
    assert done.returncode == 0, done.stderr
    objective = load_objective(objective_file)
    base = scenarios.load("paper", merged(objective.base, {"controller": "rbf-dsc"}))
    space = load_space(space_file, base)
    rows = list(csv.DictReader((tmp_path / "out" / "history.csv").open()))
    assert len(rows) == 9
    near = []
    for row in rows:
        values = [float(row[d.key]) for d in space.dimensions]
        s = scenarios.load("paper", merged(base, space.overlay(values)))
        assert broken_rules(s) == [], row
        near.append(sum(v <= d.lo * 1.01 for d, v in zip(space.dimensions, values)))
    assert near[0] == 3 and max(near[1:]) >= 1, near


def test_the_paper_tuned_scenario_is_a_candidate_of_the_committed_space() -> None:
    """scenarios/paper-tuned.toml (the paper's law tuned for its margin) is rbf-dsc over the
    paper scenario with only the keys of scenarios/tune/paper-law-space.toml changed, each
    within its bounds, and it keeps the design rules; the paper scenario keeps its gains."""
    from ahv_codegen.core import scenario as scenarios
    from ahv_codegen.core.design_rules import broken_rules
    from ahv_codegen.tune.space import load_space

    assert "paper-tuned" in scenarios.builtin_names()
    tuned, paper = scenarios.load("paper-tuned"), scenarios.load("paper")
    assert tuned["controller"] == paper["controller"] == "rbf-dsc"
    folder = PROJECT_ROOT / "src" / "ahv_codegen" / "scenarios" / "tune"
    space = load_space(folder / "paper-law-space.toml", paper)
    assert space.design_rules and broken_rules(tuned) == []
    moved = {(d.section, d.name) for d in space.dimensions}
    for section, keys in paper.items():
        if section == "name":
            continue
        if not isinstance(keys, dict):
            assert tuned[section] == keys, section
            continue
        for key, value in keys.items():
            if (section, key) not in moved:
                assert tuned[section][key] == value, f"{section}.{key}"
    for d in space.dimensions:
        value, base = tuned[d.section][d.name], paper[d.section][d.name]
        if d.factor:
            factors = {round(v / b, 12) for v, b in zip(value, base)}
            assert len(factors) == 1 and d.lo <= factors.pop() <= d.hi, d.key
        else:
            assert d.lo <= (value[d.index] if d.index is not None else value) <= d.hi, d.key
    entries = {(d.section, d.name, d.index) for d in space.dimensions if d.index is not None}
    for section, name, _ in entries:  # a list's entries no dimension moves: the paper's
        for i, (v, b) in enumerate(zip(tuned[section][name], paper[section][name], strict=True)):
            assert (section, name, i) in entries or v == b, f"{section}.{name}[{i}]"
