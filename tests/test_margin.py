"""The robustness margin: bisection, first failure, trim ceiling, a toy bracket end to end."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ahv_codegen.cli import margin as margin_cli
from ahv_codegen.studies import margin as m
from ahv_codegen.core import scenario as scenarios
from ahv_codegen.studies.campaign import corner_signs
from ahv_codegen.studies.campaign_summary import status
from ahv_codegen.core.paths import PROJECT_ROOT
from ahv_codegen.derive.models import DEFAULT_MODEL

N = DEFAULT_MODEL.n_params  # the AHV's six

# A tight alpha limit: the lift-deficit corners leave it soon after the switch, more of them the
# larger Delta; 3 s runs with the switch at 1 s keep each campaign of 64 corners about a second.
TOY = ("name = \"toy\"\nt_final = 3.0\n[uncertainty]\nt_switch = 1.0\n"
       "[envelope]\nalpha_max = 0.055\n")


def run_main(argv: list[str]) -> int:
    try:
        return margin_cli.main(argv)
    except SystemExit as exc:  # argparse errors
        return int(exc.code)


# --------------------------------------------------------------------------- bisection

@pytest.mark.parametrize("threshold", [0.0123, 0.1834, 0.3999])
def test_bisection_brackets_the_threshold_to_tol(threshold: float) -> None:
    asked = []

    def holds(d: float) -> bool:
        asked.append(d)
        return d <= threshold

    seen = []
    result = m.bisect(holds, 0.0, 0.45, 0.005, lambda lo, hi: seen.append([lo, hi]))
    assert asked[:2] == [0.45, 0.0]  # both ends first
    assert result.lo <= threshold < result.hi and result.hi - result.lo <= 0.005
    assert result.brackets == seen and seen[0] == [0.0, 0.45] and seen[-1] == [result.lo,
                                                                                result.hi]
    assert all(b[1] - b[0] < a[1] - a[0] for a, b in zip(seen, seen[1:]))  # it shrinks
    assert result.statement() == f"{result.lo:g} <= margin < {result.hi:g}"


def test_bisection_says_so_when_an_end_of_the_bracket_decides() -> None:
    everything = m.bisect(lambda d: True, 0.1, 0.45, 0.005)
    assert (everything.lo, everything.hi) == (0.45, None)
    assert everything.statement() == "margin >= 0.45 (the upper end of the bracket holds)"
    nothing = m.bisect(lambda d: False, 0.1, 0.45, 0.005)
    assert (nothing.lo, nothing.hi) == (None, 0.1)
    assert nothing.statement().startswith("margin < 0.1")


def _record(corner: int, kind: str, time: float | None = None) -> dict:
    diverged = kind == "diverged"
    return {"run": corner, "definition": {"point": corner, "label": "x"},
            "metrics": {"diverged": diverged, "status": kind, "osc_delta_e": 0.3,
                        "max_abs_V": 1.0, "max_abs_h": 900.0},
            "divergence": {"reason": "|alpha| above limit", "time": time} if diverged else None}


def test_the_first_failure_is_the_worst_then_the_earliest() -> None:
    records = [_record(0, "ok"), _record(3, "oscillating"), _record(5, "lost"),
               _record(7, "diverged", 12.0), _record(9, "diverged", 4.0), _record(8, "ok")]
    worst = [r["definition"]["point"] for r in m._worst_first(records)]
    assert worst == [9, 7, 5, 3]
    fail = [m._failure(r, DEFAULT_MODEL) for r in m._worst_first(records)]
    assert fail[0] == {"corner": 9, "label": "x", "status": "diverged",
                       "reason": "|alpha| above limit", "time": 4.0}
    assert fail[2]["reason"].endswith("max_abs_V 1, max_abs_h 900")
    assert "= 0.3 rad/s" in fail[3]["reason"]
    first = m.first_failure(0.2, fail, DEFAULT_MODEL)
    assert first["delta"] == 0.2 and first["corner"] == 9 and first["status"] == "diverged"
    assert [c["corner"] for c in first["identical_corners"]] == [9, 17]  # S and rho swapped


def test_identical_corners_are_the_s_rho_swap_and_everything_at_delta_0() -> None:
    for corner in range(64):
        same = [c["corner"] for c in m.identical_to(corner, 0.2, DEFAULT_MODEL)]
        s, rho = corner_signs(corner, N)[1:3]
        assert same == ([corner] if s == rho else sorted([corner, corner ^ 0b011000]))
    assert len(m.identical_to(5, 0.0, DEFAULT_MODEL)) == 64


def test_records_without_a_status_fail_only_when_diverged() -> None:
    plain = _record(1, "ok")
    del plain["metrics"]["status"]
    gone = _record(2, "diverged", 3.0)
    del gone["metrics"]["status"]
    assert [r["run"] for r in m._worst_first([plain, gone])] == [2]


# --------------------------------------------------------------------------- trim ceiling

def test_the_trim_ceiling_brackets_where_a_corner_loses_its_trim() -> None:
    from ahv_codegen.sim.trim import TrimError, trim

    base = scenarios.load("paper")
    ceiling = m.trim_ceiling(base, 0.01, quiet=True)
    lo, hi = ceiling["delta_ceiling"], ceiling["upper_bound"]
    assert 0 < lo < hi <= lo + 0.01 and ceiling["V"] > 4000
    for c in range(64):  # every corner trims at the ceiling ...
        trim(ceiling["V"], ceiling["h"], p=np.array(corner_signs(c, N)) * lo)
    failed = {f["corner"] for f in ceiling["failures_at_upper_bound"]}
    assert failed  # ... and these do not just above it
    for c in failed:
        with pytest.raises(TrimError):
            trim(ceiling["V"], ceiling["h"], p=np.array(corner_signs(c, N)) * hi)
    first = ceiling["first_failure"]
    assert first["corner"] in failed and first["reason"].startswith("no trim")
    assert {c["corner"] for c in first["identical_corners"]} <= failed


# --------------------------------------------------------------------------- end to end

@pytest.fixture(scope="module")
def toy(tmp_path_factory) -> tuple[Path, Path, str]:
    """margin on the toy scenario, tol 0.02 (six campaigns of 64 corners: ~10 s)."""
    folder = tmp_path_factory.mktemp("margin")
    scenario = folder / "toy.toml"
    scenario.write_text(TOY)
    out = folder / "m"
    done = subprocess.run([sys.executable, "-m", "ahv_codegen.margin", "--controller", "rbf-dsc",
                           "--scenario", str(scenario), "--tol", "0.02", "--workers", "2",
                           "--out", str(out)], cwd=PROJECT_ROOT, capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, done.stderr
    return out, scenario, done.stdout


def _records(folder: Path) -> list[dict]:
    return [json.loads(p.read_text()) for p in sorted((folder / "runs").glob("*.json"))]


def test_margin_on_a_toy_bracket_finds_the_largest_delta_where_all_corners_hold(toy) -> None:
    out, _, stdout = toy
    report = json.loads((out / "margin.json").read_text())
    lo, hi = report["delta_margin"], report["upper_bound"]
    assert 0 < lo < hi and hi - lo <= 0.02 and report["statement"] == f"{lo:g} <= margin < {hi:g}"
    held = _records(out / f"runs_delta_{lo!r}")
    failed = _records(out / f"runs_delta_{hi!r}")
    assert len(held) == len(failed) == 64
    assert all(status(r) == "ok" for r in held)  # the margin really holds
    bad = {r["definition"]["point"]: r for r in failed if status(r) != "ok"}
    first = report["first_failure"]
    assert first["delta"] == hi and first["corner"] in bad  # ... and just above it does not
    stop = bad[first["corner"]]["divergence"]
    assert first["status"] == "diverged" and first["reason"] == stop["reason"]
    assert first["time"] == min(r["divergence"]["time"] for r in bad.values())
    assert first["label"] == bad[first["corner"]]["definition"]["label"]
    for c in first["identical_corners"]:  # the whole class fails alike
        assert c["corner"] in bad and bad[c["corner"]]["definition"]["label"] == c["label"]
    tried = {t["delta"]: t for t in report["tried"]}
    assert tried[0.45]["holds"] is False and tried[0.0]["holds"] is True  # the ends first
    for d, t in tried.items():
        assert t["holds"] == (d <= lo)  # monotone on this toy
        assert sum(t["status_counts"].values()) == 64
    assert report["brackets"][0] == [0.0, 0.45] and report["brackets"][-1] == [lo, hi]
    for a, b in report["brackets"]:  # printed as it went
        assert f"margin: bracket [{a:g}, {b:g}]" in stdout
    assert report["trim_ceiling"]["delta_ceiling"] > 0.4  # the trim is not what limits the toy
    assert not list(out.rglob(".*.tmp"))
    assert not list(out.rglob(".campaign.lock"))  # each campaign removed its lock when done


def test_margin_draws_its_figure_from_its_report(toy) -> None:
    """DIR/margin.png is a picture; the figure's lines are margin.json's counts per Delta."""
    from matplotlib.image import imread

    from ahv_codegen.studies.margin_figure import FIGURE_FILE, margin_figure

    out, _, _ = toy
    report = json.loads((out / "margin.json").read_text())
    png = out / FIGURE_FILE
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    pixels = imread(png)[..., :3]
    assert pixels.shape[0] > 300 and np.mean(np.any(pixels < 0.9, axis=-1)) > 0.02  # drawn
    ax = margin_figure(report).axes[0]
    lines = {ln.get_gid(): ln for ln in ax.get_lines()}
    tried = sorted(report["tried"], key=lambda t: t["delta"])
    for kind in ("ok", "oscillating", "lost", "diverged"):
        line = lines[f"status_{kind}"]
        assert list(line.get_xdata()) == [t["delta"] for t in tried]
        assert list(line.get_ydata()) == [t["status_counts"][kind] for t in tried]
    assert lines["delta_margin"].get_xdata()[0] == report["delta_margin"]
    assert lines["upper_bound"].get_xdata()[0] == report["upper_bound"]
    assert lines["trim_ceiling"].get_xdata()[0] == report["trim_ceiling"]["delta_ceiling"]
    assert report["statement"] in ax.get_title(loc="left")


def test_margin_resumes_from_its_campaigns(toy, tmp_path) -> None:
    out, scenario, _ = toy
    before = (out / "margin.json").read_bytes()
    runs = {p: p.stat().st_mtime_ns for p in out.glob("runs_delta_*/runs/*.json")}
    assert margin_cli.main(["--controller", "rbf-dsc", "--scenario", str(scenario), "--tol", "0.02",
                   "--workers", "1", "--out", str(out), "--quiet"]) == 0
    assert (out / "margin.json").read_bytes() == before
    assert {p: p.stat().st_mtime_ns for p in runs} == runs  # nothing was run again


def test_an_upper_end_that_holds_is_reported_as_a_lower_bound(toy, tmp_path, capsys) -> None:
    _, scenario, _ = toy
    out = tmp_path / "m"
    assert margin_cli.main(["--controller", "rbf-dsc", "--scenario", str(scenario), "--bracket", "0",
                   "0.005", "--tol", "0.02", "--workers", "1", "--out", str(out)]) == 0
    report = json.loads((out / "margin.json").read_text())
    assert report["delta_margin"] == 0.005 and report["upper_bound"] is None
    assert report["first_failure"] is None and [t["delta"] for t in report["tried"]] == [0.005]
    assert "margin >= 0.005" in capsys.readouterr().out


# --------------------------------------------------------------------------- bad input

BAD = {
    "no controller": ([], "the following arguments are required: --controller"),
    "unknown controller": (["--controller", "pid"], "--controller: controller: got 'pid'"),
    "unknown scenario": (["--controller", "dsc", "--scenario", "nonesuch"], "--scenario:"),
    "tol zero": (["--controller", "dsc", "--tol", "0"], "--tol: got 0.0"),
    "tol nan": (["--controller", "dsc", "--tol", "nan"], "--tol: got nan"),
    "tol tiny": (["--controller", "dsc", "--tol", "1e-9"],
                 "--tol: got 1e-09; expected a number >= 1e-06"),
    "tol not a number": (["--controller", "dsc", "--tol", "fine"], "--tol"),
    "bracket reversed": (["--controller", "dsc", "--bracket", "0.3", "0.2"], "--bracket: got"),
    "bracket too wide": (["--controller", "dsc", "--bracket", "0", "0.7"], "--bracket: got"),
    "bracket negative": (["--controller", "dsc", "--bracket", "-0.1", "0.2"], "--bracket: got"),
    "bracket one value": (["--controller", "dsc", "--bracket", "0.2"], "--bracket"),
    "workers zero": (["--controller", "dsc", "--workers", "0"], "--workers: got 0"),
}


@pytest.mark.parametrize("case", BAD)
def test_a_bad_argument_exits_2_with_one_line_and_writes_nothing(case: str, tmp_path: Path,
                                                                 capsys) -> None:
    args, expected = BAD[case]
    out = tmp_path / "out"
    assert run_main([*args, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and expected in err[0], err
    assert not out.exists()


def test_a_scenario_whose_switch_is_after_its_end_exits_2(tmp_path: Path, capsys) -> None:
    file = tmp_path / "s.toml"
    file.write_text("t_final = 3.0\n")  # the paper's switch at 80 s never comes
    assert run_main(["--controller", "dsc", "--scenario", str(file), "--out",
                     str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not below t_final" in err[0] and not (tmp_path / "o").exists()


def test_an_out_path_under_a_file_exits_2(tmp_path: Path, capsys) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert run_main(["--controller", "dsc", "--out", str(blocker / "m")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "is not a folder" in err[0] and blocker.read_text() == "x"


def test_the_module_cli_exits_2_without_a_traceback(tmp_path: Path) -> None:
    done = subprocess.run([sys.executable, "-m", "ahv_codegen.margin", "--controller", "dsc",
                           "--tol", "-1", "--out", str(tmp_path / "m")], capture_output=True,
                          text=True, cwd=PROJECT_ROOT, timeout=120)
    assert done.returncode == 2 and "Traceback" not in done.stderr
    assert done.stderr.strip().splitlines() == [
        "error: --tol: got -1.0; expected a number >= 1e-06"]
    assert not (tmp_path / "m").exists()


def test_ctrl_c_exits_130_keeps_the_finished_runs_and_writes_no_margin(tmp_path: Path) -> None:
    import os
    import signal
    import time

    out = tmp_path / "m"
    proc = subprocess.Popen([sys.executable, "-m", "ahv_codegen.margin", "--controller",
                             "rbf-dsc", "--workers", "1", "--out", str(out)], cwd=PROJECT_ROOT,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            start_new_session=True)  # its own group, as a terminal's job
    try:
        end = time.monotonic() + 60
        while not list(out.glob("runs_delta_*/runs/*.json")) and time.monotonic() < end:
            assert proc.poll() is None, proc.stderr.read().decode()
            time.sleep(0.05)
        os.killpg(proc.pid, signal.SIGINT)
        assert proc.wait(timeout=30) == 130
        err = proc.stderr.read().decode().strip().splitlines()
        assert err == ["interrupted: finished runs are kept; rerun the same command to resume"]
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert list(out.glob("runs_delta_*/runs/*.json")) and not (out / "margin.json").exists()
