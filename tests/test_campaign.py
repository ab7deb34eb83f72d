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

from ahv_codegen.studies import campaign
from ahv_codegen.cli import campaign as campaign_cli
from ahv_codegen.cli.campaign import main
from ahv_codegen.studies.campaign import (CampaignError, CampaignSpec, RunSpec, corner_signs, execute, process_pool,
                                  run_one, sample_signs)
from ahv_codegen.derive.models import DEFAULT_MODEL
from ahv_codegen.studies.campaign_summary import METRICS, csv_columns
from ahv_codegen.core.paths import PROJECT_ROOT

N = DEFAULT_MODEL.n_params  # the AHV's six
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
    corners = [corner_signs(c, N) for c in range(64)]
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
        assert r.signs == sample_signs(7, r.point, N) == points[(r.delta, r.point)]
        assert all(-1 <= u <= 1 for u in r.signs)
        assert all(abs(p) <= r.delta for p in r.p)
    samples = [sample_signs(7, j, N) for j in range(50)]
    assert len(set(samples)) == 50  # distinct points
    assert sample_signs(8, 0, N) != sample_signs(7, 0, N)  # the seed matters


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
    strip = [{**r, "metrics": {k: v for k, v in r["metrics"].items() if k != "wall_seconds"},
              "checksum": None} for r in in_process]  # the checksum covers wall_seconds
    assert [r["run"] for r in on_processes] == [1, 2, 3]  # sorted by run
    for r in on_processes:
        assert r["checksum"] == campaign.checksum(r)
        r["metrics"].pop("wall_seconds")
        assert {**r, "checksum": None} == strip[r["run"]]


# --------------------------------------------------------------------------- outputs

def test_a_campaign_writes_run_files_and_a_sorted_summary(reference: Path) -> None:
    runs = sorted((reference / "runs").iterdir())
    assert [p.name for p in runs] == [f"{k:06d}.json" for k in range(64)]
    record = json.loads(runs[5].read_text())
    assert record["definition"]["label"] == "+++-+-" and record["definition"]["delta"] == 0.2
    assert record["metrics"]["steps"] == 20_000 and record["divergence"] is None
    with open(reference / "summary.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert tuple(rows[0]) == csv_columns(DEFAULT_MODEL) and "wall_seconds" not in rows[0]
    assert [int(r["run"]) for r in rows] == list(range(64))
    summary = json.loads((reference / "summary.json").read_text())
    assert summary["runs"] == 64 and summary["diverged"] == 0 and summary["diverged_runs"] == []
    present = [name for name in METRICS if name in record["metrics"]]
    assert set(summary["metrics"]) == set(present)  # a metric the records lack is not invented
    for name in present:
        agg = summary["metrics"][name]
        column = [float(r[name]) if r[name] else None for r in rows]  # empty cell: no data
        assert agg["null_runs"] == [k for k, v in enumerate(column) if v is None]
        values = [v for v in column if v is not None]
        assert agg["runs"] == len(values)
        if not values:
            assert agg["worst"] is None
            continue
        assert agg["worst"] == max(values) and column[agg["worst_run"]] == agg["worst"]
        assert min(values) <= agg["p50"] <= agg["p90"] <= agg["p99"] <= agg["worst"]
        assert column[agg["p50_run"]] == agg["p50"]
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
    rms_h = summary["metrics"]["rms_h"]
    assert rms_h["worst"] == "diverged" and rms_h["worst_run"] == stop["run"]  # counted, worst
    assert rms_h["worst_not_diverged"] == max(kept) and rms_h["mean"] == "diverged"
    assert rms_h["runs"] == 64 and rms_h["diverged"] == summary["diverged"]
    assert all(r["status"] == ("diverged" if r["diverged"] == "1" else "ok") for r in rows)
    out_text = capsys.readouterr().out
    assert "diverged: run" in out_text and "0.2 " in out_text and "20%" not in out_text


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
    args = campaign_cli.parser().parse_args(["--campaign", str(file), "--samples", "2"])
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
    from ahv_codegen.core import scenario as scenarios

    r: RunSpec = CampaignSpec.create(samples=1, controller="dsc", t_final=20, t_switch=8).runs()[0]
    assert scenarios.load("paper", {**r.overrides, "t_final": 20.0}) == r.scenario()


# --------------------------------------------------------------------------- honest aggregates

def _record(run: int, *, delta: float = 0.2, signs=(1.0,) * 6, diverged: bool = False,
            **metrics) -> dict:
    """A run record built by hand (a unit test of the aggregation, no simulation)."""
    base = {name: 0.01 * (run + 1) for name in METRICS[:10]}
    base.update(guard_steps=0, t_final=20.0, dt=0.001, steps=20_000, controller="rbf-dsc",
                delta=delta, diverged=diverged, wall_seconds=0.1)
    base.update(metrics)
    definition = {"run": run, "kind": "corner", "point": run, "label": "", "delta": delta,
                  "controller": "rbf-dsc", "t_switch": 8.0, "signs": list(signs),
                  "p": [delta * s for s in signs]}
    stop = {"reason": "|alpha| above limit", "time": 9.5, "step": 9500, "state": []} \
        if diverged else None
    return campaign.sealed({"run": run, "definition": definition, "metrics": base,
                            "divergence": stop})


DEFINITION = {"scenario": {"name": "paper"}, "delta": [0.2]}


def test_worst_cases_and_percentiles_count_diverged_and_lost_runs() -> None:
    from ahv_codegen.studies.campaign_summary import aggregates, print_table

    records = [_record(0, rms_h=0.1, status="ok"), _record(1, rms_h=0.2, status="ok"),
               _record(2, rms_h=5.0, status="lost", lost_track=True),
               _record(3, rms_h=0.3, status="oscillating", oscillating=True, osc_delta_e=0.5),
               _record(4, rms_h=0.001, diverged=True, status="diverged")]
    s = aggregates(DEFINITION, records)
    h = s["metrics"]["rms_h"]
    # the diverged run ranks above every finished one, whatever its number
    assert h["worst"] == "diverged" and h["worst_run"] == 4 and h["worst_status"] == "diverged"
    assert h["p99"] == "diverged" and h["p99_run"] == 4 and h["mean"] == "diverged"
    assert h["p90"] == "diverged"  # order statistic ceil(0.9 * 4) = 4: the diverged run
    assert h["p50"] == 0.3 and h["p50_run"] == 3  # sorted 0.1, 0.2, 0.3, 5.0, inf
    assert h["worst_not_diverged"] == 5.0 and h["worst_not_diverged_run"] == 2  # lost counts
    assert h["mean_not_diverged"] == pytest.approx((0.1 + 0.2 + 5.0 + 0.3) / 4)
    assert h["runs"] == 5 and h["diverged"] == 1 and h["null_runs"] == []
    assert s["status_counts"] == {"ok": 2, "oscillating": 1, "lost": 1, "diverged": 1}
    assert [e["run"] for e in s["diverged_runs"]] == [4]
    assert s["diverged_runs"][0]["reason"] == "|alpha| above limit"
    assert s["diverged_runs"][0]["time"] == 9.5
    assert [e["run"] for e in s["lost_runs"]] == [2] and s["lost_runs"][0]["max_abs_h"] == 0.03
    assert s["lost_runs"][0]["max_abs_h_final"] is None  # not in this record: no data, not 0
    assert s["oscillating_runs"] == [{"run": 3, "case": s["oscillating_runs"][0]["case"],
                                      "p": [0.2] * 6, "osc_delta_e": 0.5}]
    assert s["metrics"]["osc_delta_e"]["worst"] == "diverged"
    assert s["metrics"]["osc_delta_e"]["null_runs"] == [0, 1, 2]  # absent there: no data
    assert s["groups"][0]["status_counts"] == s["status_counts"]
    assert s["groups"][0]["lost_runs"] == [2] and s["groups"][0]["oscillating_runs"] == [3]
    s["timing"] = {"runs_per_second": None, "new_runs": 5, "resumed_runs": 0,
                   "wall_seconds": 1.0, "executor": "test"}
    table = print_table(s, Path("x"))
    assert "1 diverged, 1 lost, 1 oscillating" in table
    assert "diverged: run 4 (" in table and "at t = 9.5 s" in table
    assert "lost: run 2 (" in table and "oscillating: run 3 (" in table and "= 0.5 rad/s" in table


def test_null_metrics_are_reported_as_null_never_as_zero_nor_averaged() -> None:
    from ahv_codegen.studies.campaign_summary import aggregates, summary_csv

    records = [_record(0, rms_h_after=None, osc_delta_e=None, status="ok"),
               _record(1, rms_h_after=0.4, osc_delta_e=0.01, status="ok")]
    s = aggregates(DEFINITION, records)
    after = s["metrics"]["rms_h_after"]
    assert after["null_runs"] == [0] and after["runs"] == 1
    assert after["worst"] == after["p50"] == after["mean"] == 0.4  # not (0 + 0.4) / 2
    rows = list(csv.DictReader(summary_csv(records, DEFAULT_MODEL).splitlines()))
    assert rows[0]["rms_h_after"] == "" and rows[1]["rms_h_after"] == "0.4"
    assert rows[0]["osc_delta_e"] == "" and rows[0]["status"] == "ok"
    everything_null = aggregates(DEFINITION, records[:1])["metrics"]["osc_delta_e"]
    assert everything_null["worst"] is None and everything_null["null_runs"] == [0]


def test_records_without_the_status_metrics_are_read_as_diverged_or_ok() -> None:
    from ahv_codegen.studies.campaign_summary import aggregates, status, summary_csv

    old = [_record(0), _record(1, diverged=True)]  # no status, sat_*, osc_delta_e keys
    assert [status(r) for r in old] == ["ok", "diverged"]
    s = aggregates(DEFINITION, old)
    assert "sat_eta_c" not in s["metrics"] and "osc_delta_e" not in s["metrics"]
    assert s["status_counts"] == {"ok": 1, "oscillating": 0, "lost": 0, "diverged": 1}
    rows = list(csv.DictReader(summary_csv(old, DEFAULT_MODEL).splitlines()))
    assert [r["status"] for r in rows] == ["ok", "diverged"] and rows[0]["sat_eta_c"] == ""


def test_delta_is_printed_with_enough_digits_everywhere() -> None:
    from ahv_codegen.studies.campaign_summary import aggregates, describe, print_table

    records = [_record(0, delta=0.185), _record(1, delta=0.18)]
    records[1]["definition"]["run"] = records[1]["run"] = 1
    s = aggregates({"scenario": {"name": "paper"}}, records)
    s["timing"] = {"runs_per_second": 2.0, "new_runs": 2, "resumed_runs": 0,
                   "wall_seconds": 1.0, "executor": "test"}
    table = print_table(s, Path("x"))
    assert " 0.185 " in table and " 0.18 " in table and "%" not in table
    assert "Delta = 0.185" in describe(records[0])


def test_corners_differing_only_by_swapped_S_and_rho_are_reported_identical() -> None:
    from ahv_codegen.studies.campaign_summary import aggregates, print_table

    spec = CampaignSpec.create(corners=True, delta=0.2, t_final=20, t_switch=8)
    records = [_record(r.index, signs=r.signs) for r in spec.runs()]
    for r in records:
        r["definition"]["label"] = campaign.signs_label(r["definition"]["signs"])
    s = aggregates(DEFINITION, records)
    pairs = [c["runs"] for c in s["identical_corners"]]
    assert len(pairs) == 16 and all(len(p) == 2 for p in pairs)
    for a, b in pairs:  # S is bit 4, rho bit 3: the pair differs in both, nothing else
        assert a ^ b == 0b011000 and corner_signs(a, N)[1] != corner_signs(a, N)[2]
    assert s["groups"][0]["distinct_models"] == 48
    assert [c["labels"] for c in s["identical_corners"]][0] == ["++-+++", "+-++++"]
    s["timing"] = {"runs_per_second": None, "new_runs": 0, "resumed_runs": 64,
                   "wall_seconds": 1.0, "executor": "test"}
    assert "identical corners (the same run" in print_table(s, Path("x"))
    zero = aggregates(DEFINITION, [_record(r.index, delta=0.0, signs=r.signs)
                                   for r in spec.runs()])
    assert [len(c["runs"]) for c in zero["identical_corners"]] == [64]  # Delta 0: one model


def test_identical_corners_run_alike(reference: Path) -> None:
    """The claim itself: S and rho swapped give the same run (to rounding of the product)."""
    summary = json.loads((reference / "summary.json").read_text())
    assert len(summary["identical_corners"]) == 16
    for c in summary["identical_corners"]:
        assert c["largest_relative_metric_difference"] < 1e-6, c
        assert len(set(c["statuses"])) == 1


# --------------------------------------------------------------------------- trusted records

def _sound(out_runs: Path) -> dict:
    return json.loads((out_runs / "000001.json").read_text())


def _dropped_metric(r: dict) -> dict:
    del r["metrics"]["rms_h"]
    return r


def _set(r: dict, key: str, value) -> dict:
    r["metrics"][key] = value
    return r


MALFORMED = {
    "a list": lambda r: [1, 2, 3],
    "null": lambda r: None,
    "an empty object": lambda r: {},
    "a metric deleted": _dropped_metric,
    "a metric set to a string": lambda r: _set(r, "rms_h", "0.1"),
    "a metric edited to a plausible number": lambda r: _set(r, "rms_h", 123.0),
    "a count set to a float": lambda r: _set(r, "steps", 3000.5),
    "a bad status": lambda r: _set(r, "status", "fine"),
    "diverged flipped": lambda r: _set(r, "diverged", True),
    "no checksum": lambda r: {k: v for k, v in r.items() if k != "checksum"},
    "checksum recomputed on another run number": lambda r: campaign.sealed(
        {**{k: v for k, v in r.items() if k != "checksum"}, "run": 7}),
    "a string": lambda r: "hello",
}


@pytest.fixture(scope="module")
def small(tmp_path_factory) -> Path:
    """Two samples of 3 s: the campaign the malformed-record tests damage (copies of it)."""
    out = tmp_path_factory.mktemp("small") / "c"
    assert main(["--samples", "2", "--t-final", "3", "--t-switch", "1", "--workers", "1",
                 "--out", str(out), "--quiet", "--no-plots"]) == 0
    return out


@pytest.mark.parametrize("case", MALFORMED)
def test_a_malformed_run_record_is_run_again_with_one_warning(case: str, small: Path, tmp_path,
                                                               capsys) -> None:
    import shutil

    out = tmp_path / "c"
    shutil.copytree(small, out)
    path = out / "runs" / "000001.json"
    damaged = MALFORMED[case](_sound(out / "runs"))
    path.write_text(json.dumps(damaged))
    spec = CampaignSpec.from_toml(out / "campaign.toml")
    done = campaign.finished_runs(out, spec.runs())
    assert sorted(done) == [0]  # the damaged one is not trusted
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(path) in err[0] and "running it again" in err[0], err


def test_an_edited_record_is_recomputed_and_the_summary_restored(small: Path, tmp_path,
                                                                 capsys) -> None:
    import shutil

    out = tmp_path / "c"
    shutil.copytree(small, out)
    path = out / "runs" / "000001.json"
    sound = _sound(out / "runs")
    path.write_text(json.dumps(_set(_sound(out / "runs"), "rms_h", 123.0)))
    assert main(["--campaign", str(out / "campaign.toml"), "--out", str(out), "--quiet",
                 "--no-plots"]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "checksum does not match" in err[0] and str(path) in err[0]
    again = json.loads(path.read_text())
    assert campaign.record_problem(again) is None
    assert {**again["metrics"], "wall_seconds": 0} == {**sound["metrics"], "wall_seconds": 0}
    assert (out / "summary.csv").read_bytes() == (small / "summary.csv").read_bytes()
    assert "123.0" not in (out / "summary.csv").read_text()


def test_a_sound_record_of_another_campaign_is_refused(small: Path, tmp_path, capsys) -> None:
    import shutil

    out = tmp_path / "c"
    shutil.copytree(small, out)
    other = tmp_path / "other"
    assert main(["--samples", "2", "--t-final", "3", "--t-switch", "1", "--seed", "5",
                 "--workers", "1", "--out", str(other), "--quiet", "--no-plots"]) == 0
    foreign = other / "runs" / "000001.json"
    assert campaign.record_problem(json.loads(foreign.read_text())) is None  # sound
    shutil.copy(foreign, out / "runs" / "000001.json")
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    assert main(["--campaign", str(out / "campaign.toml"), "--out", str(out), "--quiet",
                 "--no-plots"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "000001.json does not belong to this campaign" in err[0], err
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == before


def test_every_run_file_carries_a_checksum_of_its_content(small: Path) -> None:
    for path in sorted((small / "runs").glob("*.json")):
        record = json.loads(path.read_text())
        assert record["checksum"] == campaign.checksum(record)
        assert len(record["checksum"]) == 64 and campaign.record_problem(record) is None


def test_a_record_with_non_finite_numbers_survives_its_round_trip(tmp_path: Path) -> None:
    record = _record(3, diverged=True, rms_h=float("inf"), status="diverged")
    record["divergence"]["state"] = [float("nan"), 1.0, -0.0]
    record = campaign.sealed({k: v for k, v in record.items() if k != "checksum"})
    (tmp_path / "runs").mkdir()
    campaign.write_record(tmp_path, record)
    again = json.loads(campaign.run_path(tmp_path, 3).read_text())
    assert campaign.record_problem(again) is None  # NaN and -0.0 hash as written
    again["divergence"]["state"][2] = 0.0
    assert "checksum" in campaign.record_problem(again)


def test_a_campaign_on_the_curved_model_has_its_2_to_the_n_corners() -> None:
    """The corners come from the scenario's model: curved has the AHV's six parameters, so 64
    corners, every run flying the curved model; the sign patterns all distinct."""
    from ahv_codegen.derive.models import load

    spec = CampaignSpec.create(model="curved", corners=True, delta=0.1)
    runs = spec.runs()
    assert len(spec) == len(runs) == 2 ** load("curved").n_params == 64
    assert len({r.signs for r in runs}) == 64
    assert {r.scenario()["model"] for r in runs} == {"curved"}
    assert all(len(r.signs) == load("curved").n_params for r in runs)
    with pytest.raises(CampaignError, match="model: unknown model 'flat'"):
        CampaignSpec.create(model="flat", corners=True)


def test_each_failure_is_one_line_with_its_exit_code(capsys) -> None:
    """Bad input 2; a failed run, the toolchain or the disk 1 (finished runs are kept, the line
    says so; an OSError names its path); anything else is not the campaign's to report."""
    from ahv_codegen.compiled.build import BuildError

    kept = "; finished runs are kept, rerun to resume"
    cases = [(CampaignError("--delta: got 0.9\nmore"), 2, "error: --delta: got 0.9"),
             (campaign.RunFailed("run 3 failed: ValueError: x"), 1,
              f"error: run 3 failed: ValueError: x{kept}"),
             (BuildError("cc: not found\ndetails"), 1, f"error: cc: not found{kept}"),
             (PermissionError(13, "Permission denied", "/x/runs/000001.json"), 1,
              f"error: /x/runs/000001.json: Permission denied{kept}"),
             (OSError("no such device"), 1, f"error: no such device{kept}")]
    for exc, code, line in cases:
        assert campaign_cli.failure_exit(exc) == code
        assert capsys.readouterr().err.splitlines() == [line], exc
    assert campaign_cli.failure_exit(ValueError("a bug")) is None
    assert capsys.readouterr().err == ""


# --------------------------------------------------------------------------- the plotted runs

def _series(late_amplitude: float, early_amplitude: float, t_final: float = 60.0) -> dict:
    """delta_e with a 3 Hz oscillation of early_amplitude that decays by t = 30 s, plus
    late_amplitude sustained to the end (log every 50 ms)."""
    import numpy as np

    t = np.arange(0.0, t_final + 1e-9, 0.05)
    ring = early_amplitude * np.exp(-np.clip(t - 10.0, 0, None) / 2.0) * (t >= 10.0)
    x = (ring + late_amplitude) * np.sin(2 * np.pi * 3.0 * t + 0.3)
    return {"t": t, "delta_e": x}


def test_the_oscillation_plot_shows_the_sustained_limit_cycle_not_a_ring_that_died() -> None:
    """A long ring fills the largest window of osc_delta_e (run 3 first and largest there); the
    plot picks the run still oscillating at the end (run 7), and worst_runs simulates both."""
    from ahv_codegen.studies.campaign_summary import (_most_sustained, aggregates,
                                                      sustained_oscillation, worst_runs)

    records = [_record(0, status="ok"),
               _record(3, status="oscillating", oscillating=True, osc_delta_e=0.9),
               _record(7, status="oscillating", oscillating=True, osc_delta_e=0.3)]
    s = aggregates(DEFINITION, records)
    assert [e["run"] for e in s["oscillating_runs"]] == [3, 7]
    assert {3, 7} <= set(worst_runs(s))
    series = {0: _series(0.0, 0.0), 3: _series(0.0, 0.05), 7: _series(0.005, 0.0)}
    assert sustained_oscillation(series[3]) < 1e-6  # died out
    assert sustained_oscillation(series[7]) == pytest.approx(4 * 3.0 * 0.005, rel=0.05)
    assert [run for _, run, _ in _most_sustained(s, series)] == [7]
    sparse = {"t": [0.0, 200.0], "delta_e": [0.0, 0.1]}  # one logged sample in the last 10 s
    assert sustained_oscillation(sparse) is None  # no data, not 0
    assert [run for _, run, _ in _most_sustained(s, {**series, 7: sparse})] == [3]


def test_a_finished_campaign_leaves_no_lock_file(reference: Path, tmp_path: Path) -> None:
    assert not (reference / ".campaign.lock").exists()
    from ahv_codegen.studies.store import folder_lock

    out = tmp_path / "c"
    with folder_lock(out):
        assert (out / ".campaign.lock").exists()
        with pytest.raises(CampaignError, match="another campaign process is writing it"):
            with folder_lock(out):
                pass
        assert (out / ".campaign.lock").exists()  # the refused one leaves the holder's file
    assert not (out / ".campaign.lock").exists()
