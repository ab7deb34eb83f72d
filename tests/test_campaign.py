"""Campaigns: corners, seeded samples, fan-out, resume after SIGKILL, Dask, summary, bad input."""

from __future__ import annotations

import csv
import json
import os
import pickle
import signal
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from ahv_codegen import campaign
from ahv_codegen.campaign import (CampaignSpec, RunSpec, corner_signs, execute, main, process_pool,
                                  run_one, sample_signs)
from ahv_codegen.campaign_summary import CSV_COLUMNS, METRICS
from ahv_codegen.paths import PROJECT_ROOT

SHORT = ["--t-final", "20", "--t-switch", "8"]
CORNERS = ["--corners", "--delta", "0.2", *SHORT]  # 64 runs of 20 s: ~3 s on two processes


def run_main(argv: list[str]) -> int:
    try:
        return main(argv)
    except SystemExit as exc:  # argparse errors
        return int(exc.code)


def without_timing(path: Path) -> dict:
    summary = json.loads(path.read_text())
    assert set(summary["timing"]) >= {"wall_seconds", "new_runs", "resumed_runs", "executor"}
    del summary["timing"]
    return summary


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    """The 64 corners at Delta = 20 %, uninterrupted, on two processes (plots: see below)."""
    out = tmp_path_factory.mktemp("reference") / "c"
    assert main([*CORNERS, "--workers", "2", "--out", str(out), "--quiet", "--no-plots"]) == 0
    return out


# --------------------------------------------------------------------------- the points

def test_the_64_corners_are_distinct_sign_vectors_in_a_documented_order() -> None:
    corners = [corner_signs(c) for c in range(64)]
    assert len(set(corners)) == 64
    assert all(s in (-1.0, 1.0) for signs in corners for s in signs)
    assert corners[0] == (1.0,) * 6 and corners[63] == (-1.0,) * 6
    assert corners[1] == (1, 1, 1, 1, 1, -1) and corners[32] == (-1, 1, 1, 1, 1, 1)
    runs = CampaignSpec.create(corners=True, delta=0.1).runs()
    assert [r.index for r in runs] == list(range(64))
    assert len({tuple(r.p) for r in runs}) == 64
    assert all(abs(p) == 0.1 for r in runs for p in r.p)


def test_samples_are_reproducible_per_index_and_independent_of_the_campaign_size() -> None:
    small = CampaignSpec.create(samples=5, seed=7, delta=[0.1, 0.2], t_final=20, t_switch=8)
    large = CampaignSpec.create(samples=50, seed=7, delta=[0.2, 0.1], controller=["dsc", "rbf-dsc"],
                                t_final=20, t_switch=8, corners=True)
    assert small.runs() == CampaignSpec.create(samples=5, seed=7, delta=[0.1, 0.2], t_final=20,
                                               t_switch=8).runs()
    points = {(r.delta, r.point): r.signs for r in large.runs() if r.kind == "sample"}
    for r in small.runs():
        assert r.signs == sample_signs(7, r.point) == points[(r.delta, r.point)]
        assert all(-1 <= u <= 1 for u in r.signs)
        assert all(abs(p) <= r.delta for p in r.p)
    samples = [sample_signs(7, j) for j in range(50)]
    assert len(set(samples)) == 50  # distinct points
    assert sample_signs(8, 0) != sample_signs(7, 0)  # the seed matters


def test_runs_are_the_cartesian_product_with_the_points_fastest() -> None:
    spec = CampaignSpec.create(delta=[0.1, 0.2], controller=["rbf-dsc", "dsc"], t_switch=[5, 8],
                               t_final=20, corners=True, samples=3)
    runs = spec.runs()
    assert len(runs) == len(spec) == 2 * 2 * 2 * 67
    for r in runs:
        i_d, i_c, i_t = (0.1, 0.2).index(r.delta), ("rbf-dsc", "dsc").index(r.controller), \
            (5.0, 8.0).index(r.t_switch)
        i_p = r.point if r.kind == "corner" else 64 + r.point
        assert r.index == ((i_d * 2 + i_c) * 2 + i_t) * 67 + i_p
    assert len({json.dumps(r.definition()) for r in runs}) == len(runs)
    s = runs[-1].scenario()
    assert s["controller"] == "dsc" and s["uncertainty"]["t_switch"] == 8.0
    assert s["uncertainty"]["signs"] == list(runs[-1].signs) and s["t_final"] == 20.0
    assert spec.scenario["uncertainty"]["signs"] == [1.0] * 6  # the base is not mutated


def test_the_run_function_is_picklable_and_a_run_is_the_same_wherever_it_runs() -> None:
    spec = CampaignSpec.create(samples=4, seed=1, t_final=20, t_switch=8)
    runs = spec.runs()
    assert pickle.loads(pickle.dumps(runs[2])) == runs[2]
    assert pickle.loads(pickle.dumps(run_one)) is run_one
    record = run_one(runs[2])
    assert json.loads(json.dumps(record)) == record  # a plain, JSON-ready dict
    with process_pool(2) as pool:  # a subset, reversed, on processes
        on_processes = execute(list(reversed(runs[1:])), pool)
    with ThreadPoolExecutor(1) as threads:  # the same runs in another order, in this process
        in_process = execute(runs, threads)
    strip = [{**r, "metrics": {k: v for k, v in r["metrics"].items() if k != "wall_seconds"}}
             for r in in_process]
    assert [r["run"] for r in on_processes] == [1, 2, 3]  # sorted by run
    for r in on_processes:
        r["metrics"].pop("wall_seconds")
        assert r == strip[r["run"]]


# --------------------------------------------------------------------------- outputs

def test_a_campaign_writes_run_files_and_a_sorted_summary(reference: Path) -> None:
    runs = sorted((reference / "runs").iterdir())
    assert [p.name for p in runs] == [f"{k:06d}.json" for k in range(64)]
    record = json.loads(runs[5].read_text())
    assert record["definition"]["label"] == "+++-+-" and record["definition"]["delta"] == 0.2
    assert record["metrics"]["steps"] == 20_000 and record["divergence"] is None
    with open(reference / "summary.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert tuple(rows[0]) == CSV_COLUMNS and "wall_seconds" not in rows[0]
    assert [int(r["run"]) for r in rows] == list(range(64))
    summary = json.loads((reference / "summary.json").read_text())
    assert summary["runs"] == 64 and summary["diverged"] == 0 and summary["diverged_runs"] == []
    for name in METRICS:
        agg = summary["metrics"][name]
        column = [float(r[name]) for r in rows]
        assert agg["worst"] == max(column) and column[agg["worst_run"]] == agg["worst"]
        assert min(column) <= agg["p50"] <= agg["p90"] <= agg["p99"] <= agg["worst"]
    assert summary["groups"][0]["runs"] == 64 and summary["groups"][0]["controller"] == "rbf-dsc"
    assert not (reference / "plots").exists()  # --no-plots
    again = CampaignSpec.from_toml(reference / "campaign.toml")
    assert again == CampaignSpec.create(corners=True, delta=0.2, t_final=20, t_switch=8)
    assert not list(reference.rglob(".*.tmp"))


def test_diverged_runs_are_results_counted_in_the_summary_and_plotted(tmp_path: Path,
                                                                     capsys) -> None:
    file = tmp_path / "tight.toml"  # a tight alpha limit: the lift-deficit corners leave it
    file.write_text("corners = true\ndelta = 0.2\nt_final = 10.0\nt_switch = 8.0\n"
                    "[scenario.envelope]\nalpha_max = 0.055\n")
    out = tmp_path / "c"
    assert main(["--campaign", str(file), "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert 0 < summary["diverged"] < 64
    stop = summary["diverged_runs"][0]
    assert stop["reason"] == "|alpha| above limit" and 8.0 < stop["time"] < 10.0
    with open(out / "summary.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert sum(r["diverged"] == "1" for r in rows) == summary["diverged"]
    assert all(r["diverged_reason"] for r in rows if r["diverged"] == "1")
    for name in ("hist_rms.png", "worst_rms_V.png", "worst_rms_h.png", "first_diverged.png"):
        assert (out / "plots" / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    kept = [float(r["rms_h"]) for r in rows if r["diverged"] == "0"]
    assert summary["metrics"]["rms_h"]["worst"] == max(kept)
    assert "diverged: run" in capsys.readouterr().out


# --------------------------------------------------------------------------- resume

def _cli(args: list[str]) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "ahv_codegen.campaign", *args],
                            cwd=PROJECT_ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            start_new_session=True)  # its own process group, workers included


def _live_in_group(pgid: int) -> list[int]:
    """Processes of the group that are alive (not zombies)."""
    live = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[2]) == pgid and fields[0] != "Z":
            live.append(int(stat.parent.name))
    return live


def _wait_for_runs(out: Path, n: int, proc: subprocess.Popen, timeout: float = 60) -> None:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if (out / "runs").is_dir() and len(list((out / "runs").glob("*.json"))) >= n:
            return
        assert proc.poll() is None, proc.stderr.read().decode()
        time.sleep(0.01)
    raise AssertionError(f"fewer than {n} run files after {timeout} s")


def test_a_campaign_killed_mid_way_resumes_to_the_same_summary(tmp_path: Path,
                                                               reference: Path) -> None:
    out = tmp_path / "c"
    proc = _cli([*CORNERS, "--workers", "1", "--out", str(out), "--quiet", "--no-plots"])
    try:
        _wait_for_runs(out, 3, proc)
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
        end = time.monotonic() + 10
        while _live_in_group(proc.pid) and time.monotonic() < end:
            time.sleep(0.05)
        assert _live_in_group(proc.pid) == []  # the workers died with it
    finally:
        if _live_in_group(proc.pid):
            os.killpg(proc.pid, signal.SIGKILL)
    done = sorted((out / "runs").glob("*.json"))
    assert 3 <= len(done) < 64 and not (out / "summary.csv").exists()
    for path in done:  # complete or absent
        assert json.loads(path.read_text())["run"] == int(path.stem)
    before = {p.name: (p.stat().st_ino, p.stat().st_mtime_ns) for p in done}

    assert main([*CORNERS, "--workers", "2", "--out", str(out), "--quiet", "--no-plots"]) == 0
    assert (out / "summary.csv").read_bytes() == (reference / "summary.csv").read_bytes()
    assert without_timing(out / "summary.json") == without_timing(reference / "summary.json")
    for name, stamp in before.items():  # finished runs were skipped, not rerun
        path = out / "runs" / name
        assert (path.stat().st_ino, path.stat().st_mtime_ns) == stamp
    timing = json.loads((out / "summary.json").read_text())["timing"]
    assert timing["resumed_runs"] == len(done) and timing["new_runs"] == 64 - len(done)


def test_workers_do_not_outlive_a_killed_campaign_process(tmp_path: Path) -> None:
    out = tmp_path / "c"
    proc = _cli([*CORNERS, "--workers", "2", "--out", str(out), "--quiet", "--no-plots"])
    try:
        _wait_for_runs(out, 1, proc)
        os.kill(proc.pid, signal.SIGKILL)  # the campaign process only, not its group
        proc.wait(timeout=10)
        end = time.monotonic() + 15
        while _live_in_group(proc.pid) and time.monotonic() < end:
            time.sleep(0.1)
        assert _live_in_group(proc.pid) == []
    finally:
        if _live_in_group(proc.pid):
            os.killpg(proc.pid, signal.SIGKILL)


def test_ctrl_c_stops_cleanly_with_exit_130_and_keeps_finished_runs(tmp_path: Path) -> None:
    out = tmp_path / "c"
    proc = _cli([*CORNERS, "--workers", "2", "--out", str(out), "--quiet", "--no-plots"])
    try:
        _wait_for_runs(out, 2, proc)
        os.killpg(proc.pid, signal.SIGINT)  # what a terminal's Ctrl-C sends: the whole group
        assert proc.wait(timeout=30) == 130
        err = proc.stderr.read().decode().strip().splitlines()
        assert len(err) == 1 and "rerun the same command to resume" in err[0], err
    finally:
        if _live_in_group(proc.pid):
            os.killpg(proc.pid, signal.SIGKILL)
    assert 2 <= len(list((out / "runs").glob("*.json"))) < 64
    assert not (out / "summary.csv").exists()


def test_resuming_into_a_folder_of_another_campaign_exits_2_and_changes_nothing(
        tmp_path: Path, capsys) -> None:
    out = tmp_path / "c"
    assert main(["--samples", "2", *SHORT, "--out", str(out), "--quiet", "--no-plots"]) == 0
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    assert main(["--samples", "3", *SHORT, "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "holds another campaign (differs in samples)" in err[0]
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == before
    assert main(["--campaign", str(out / "campaign.toml"), "--out", str(out), "--quiet",
                 "--no-plots"]) == 0  # its own definition resumes


# --------------------------------------------------------------------------- Dask

def test_a_dask_local_cluster_gives_the_same_results(tmp_path: Path, reference: Path) -> None:
    distributed = pytest.importorskip("dask.distributed")
    out = tmp_path / "c"
    with distributed.LocalCluster(n_workers=2, processes=True, threads_per_worker=1,
                                  dashboard_address=":0") as cluster:
        assert main([*CORNERS, "--scheduler", cluster.scheduler_address, "--out", str(out),
                     "--quiet", "--no-plots"]) == 0
    assert (out / "summary.csv").read_bytes() == (reference / "summary.csv").read_bytes()
    assert without_timing(out / "summary.json") == without_timing(reference / "summary.json")
    assert json.loads((out / "summary.json").read_text())["timing"]["executor"].startswith("dask")


def test_scheduler_without_dask_installed_is_one_line(tmp_path: Path, monkeypatch,
                                                       capsys) -> None:
    monkeypatch.setitem(sys.modules, "dask.distributed", None)  # import raises ImportError
    out = tmp_path / "c"
    assert main([*CORNERS, "--scheduler", "tcp://127.0.0.1:8786", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "pip install 'ahv-codegen[dask]'" in err[0]
    assert not out.exists()


# --------------------------------------------------------------------------- bad input

BAD_FLAGS = {
    "nothing to run": (["--delta", "0.2"], "--corners: nothing to run"),
    "delta out of range": (["--corners", "--delta", "0.1", "0.9"], "--delta: uncertainty.delta"),
    "delta non-finite": (["--corners", "--delta", "nan"], "--delta: uncertainty.delta: got non"),
    "delta twice": (["--corners", "--delta", "0.1", "0.1"], "--delta: 0.1 is given twice"),
    "delta not a number": (["--corners", "--delta", "lots"], "--delta"),
    "controller": (["--corners", "--controller", "rbf-dsc", "pid"], "--controller: controller"),
    "samples negative": (["--samples", "-1"], "--samples: got -1"),
    "samples not an int": (["--samples", "2.5"], "--samples"),
    "seed negative": (["--samples", "2", "--seed", "-3"], "--seed: got -3"),
    "t-final": (["--corners", "--t-final", "0"], "--t-final: t_final: got 0.0"),
    "t-switch after t-final": (["--corners", "--t-final", "20", "--t-switch", "5", "30"],
                               "--t-switch: 30.0 is not below t_final 20.0"),
    "t-switch negative": (["--corners", "--t-switch", "-1"], "--t-switch: uncertainty.t_switch"),
    "workers zero": (["--corners", "--workers", "0"], "--workers: got 0"),
    "workers with scheduler": (["--corners", "--workers", "2", "--scheduler", "tcp://x:1"],
                               "--workers: not with --scheduler"),
    "unknown scenario": (["--corners", "--scenario", "nonesuch"], "--scenario: 'nonesuch' is"),
    "missing campaign file": (["--campaign", "no/such.toml"], "--campaign: cannot read"),
    "unknown flag": (["--corners", "--colour"], "unrecognized arguments"),
}


@pytest.mark.parametrize("case", BAD_FLAGS)
def test_a_bad_flag_exits_2_with_one_line_naming_it(case: str, tmp_path: Path, capsys) -> None:
    args, expected = BAD_FLAGS[case]
    out = tmp_path / "out"
    assert run_main([*args, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and expected in err[0], err
    assert not out.exists()


BAD_FILES = {
    "unknown key": ("corners = true\nspeed = 3\n", "speed: unknown key"),
    "bad type": ("corners = \"yes\"\n", ": corners: got 'yes'"),
    "bad delta": ("corners = true\ndelta = [0.1, 0.7]\n", ": delta: uncertainty.delta: got 0.7"),
    "empty list": ("corners = true\ncontroller = []\n", ": controller: an empty list"),
    "samples bool": ("samples = true\n", ": samples: got True"),
    "bad scenario table": ("corners = true\n[scenario.gains]\nc_v = [1.0]\n",
                           ": scenario: gains.c_v: got list of length 1"),
    "scenario of wrong type": ("corners = true\nscenario = 3\n", ": scenario: got int"),
    "not toml": ("corners = = true\n", "not valid TOML"),
}


@pytest.mark.parametrize("case", BAD_FILES)
def test_a_bad_campaign_file_exits_2_with_one_line_naming_the_key(case: str, tmp_path: Path,
                                                                  capsys) -> None:
    text, expected = BAD_FILES[case]
    file = tmp_path / "bad.toml"
    file.write_text(text)
    out = tmp_path / "out"
    assert main(["--campaign", str(file), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and expected in err[0] and str(file) in err[0], err
    assert not out.exists()


def test_flags_override_the_campaign_file_and_errors_name_their_origin(tmp_path: Path,
                                                                       capsys) -> None:
    file = tmp_path / "c.toml"
    file.write_text("samples = 4\nt_final = 20.0\nt_switch = 8.0\nscenario = \"s.toml\"\n")
    (tmp_path / "s.toml").write_text("controller = \"dsc\"\n")  # relative to the file
    args = campaign.parser().parse_args(["--campaign", str(file), "--samples", "2"])
    spec = campaign.spec_from_args(args)
    assert spec.samples == 2 and spec.controllers == ("dsc",) and spec.scenario["t_final"] == 20
    assert main(["--campaign", str(file), "--t-final", "5", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert f"--campaign {file}: t_switch: 8.0 is not below t_final 5.0" in err


def test_a_folder_another_campaign_process_is_writing_exits_2(tmp_path: Path, capsys) -> None:
    import fcntl

    out = tmp_path / "c"
    out.mkdir()
    with open(out / ".campaign.lock", "w") as held:
        fcntl.flock(held, fcntl.LOCK_EX)
        assert main([*CORNERS, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "another campaign process is writing it" in err[0]
    assert sorted(p.name for p in out.iterdir()) == [".campaign.lock"]


def test_an_out_path_under_a_file_exits_2(tmp_path: Path, capsys) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert main([*CORNERS, "--out", str(blocker / "c")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--out" in err[0] and blocker.read_text() == "x"


def test_the_module_cli_exits_2_without_a_traceback(tmp_path: Path) -> None:
    done = subprocess.run([sys.executable, "-m", "ahv_codegen.campaign", "--corners", "--delta",
                           "0.9", "--out", str(tmp_path / "c")], capture_output=True, text=True,
                          cwd=PROJECT_ROOT, timeout=120)
    assert done.returncode == 2 and "Traceback" not in done.stderr
    assert done.stderr.strip().splitlines() == [
        "error: --delta: uncertainty.delta: got 0.9; expected a number in [0, 0.5]"]
    assert not (tmp_path / "c").exists()


def test_runspec_scenarios_are_valid_scenarios() -> None:
    from ahv_codegen import scenario as scenarios

    r: RunSpec = CampaignSpec.create(samples=1, controller="dsc", t_final=20, t_switch=8).runs()[0]
    assert scenarios.load("paper", {**r.overrides, "t_final": 20.0}) == r.scenario()
