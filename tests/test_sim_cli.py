"""The simulation CLI: outputs, bad input (exit 2, one line, nothing written), divergence (exit 3)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ahv_codegen.core import scenario as scenarios
from ahv_codegen.sim.outputs import OUTPUT_FILES
from ahv_codegen.cli.sim import main
from ahv_codegen.core.paths import PROJECT_ROOT

SHORT = ["--t-final", "2"]


def run_cli(args: list[str], cwd: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "ahv_codegen.sim", *args], capture_output=True,
                          text=True, cwd=cwd or PROJECT_ROOT, timeout=300)


def test_no_arguments_runs_the_paper_scenario_end_to_end(tmp_path: Path) -> None:
    done = run_cli([], cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    out = tmp_path / "results" / "paper"
    assert sorted(p.name for p in out.iterdir()) == sorted(OUTPUT_FILES)
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["steps"] == 200_000 and metrics["controller"] == "rbf-dsc"
    assert metrics["delta"] == 0.2 and metrics["diverged"] is False
    assert "RMS error, whole run" in done.stdout


def test_outputs_have_the_documented_keys_and_columns(tmp_path: Path, capsys) -> None:
    assert main([*SHORT, "--out", str(tmp_path), "--quiet"]) == 0
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    for key in ("rms_V", "rms_h", "rms_V_after", "rms_h_after", "max_abs_V", "max_abs_h",
                "max_abs_V_after", "max_abs_h_after", "tv_eta_c", "tv_delta_e", "t_final", "dt",
                "steps", "controller", "delta", "diverged", "wall_seconds"):
        assert key in metrics, key
    header = (tmp_path / "timeseries.csv").read_text().splitlines()[0].split(",")
    assert header[:14] == ["t", "V", "h", "gamma", "alpha", "q", "eta", "eta_dot", "V_ref",
                           "h_ref", "e_V", "e_h", "eta_c", "delta_e"]
    assert any(c.startswith("rbf_") for c in header) and any(c.startswith("wnorm_") for c in header)
    npz = np.load(tmp_path / "timeseries.npz")
    csv = np.loadtxt(tmp_path / "timeseries.csv", delimiter=",", skiprows=1)
    assert csv.shape == (41, len(header))  # 2 s every 0.05 s, both ends
    np.testing.assert_array_equal(npz["e_h"], csv[:, header.index("e_h")])
    assert capsys.readouterr().out == ""


def test_the_resolved_scenario_is_accepted_back(tmp_path: Path) -> None:
    assert main([*SHORT, "--delta", "0.1", "--controller", "dsc", "--out", str(tmp_path / "a"),
                 "--quiet"]) == 0
    again = tmp_path / "a" / "scenario.toml"
    assert main(["--scenario", str(again), "--out", str(tmp_path / "b"), "--quiet"]) == 0
    first = json.loads((tmp_path / "a" / "metrics.json").read_text())
    second = json.loads((tmp_path / "b" / "metrics.json").read_text())
    assert first["rms_h"] == second["rms_h"] and second["controller"] == "dsc"
    assert scenarios.load(str(again)) == scenarios.load("paper", {
        "t_final": 2.0, "controller": "dsc", "uncertainty": {"delta": 0.1}})


BAD_SCENARIOS = {
    "unknown top-level key": ("speed = 3\n", "speed: unknown key"),
    "unknown key in a table": ("[gains]\nc_x = [1.0]\n", "gains.c_x: unknown key"),
    "out of range": ("[uncertainty]\ndelta = 0.9\n", "uncertainty.delta: got 0.9"),
    "wrong type": ("t_final = \"long\"\n", "t_final: got str"),
    "wrong length": ("[gains]\nc_v = [1.0, 2.0]\n", "gains.c_v: got list of length 2"),
    "non-finite": ("dt = nan\n", "dt: got non-finite nan"),
    "infinite in a list": ("[gains]\nc_h = [1.0, inf, 1.0, 1.0]\n", "gains.c_h: got non-finite"),
    "bool as number": ("t_final = true\n", "t_final: got bool"),
    "table expected": ("gains = 3\n", "gains: expected a table"),
    "bad controller": ("controller = \"pid\"\n", "controller: got 'pid'"),
    "not toml": ("t_final = = 3\n", "not valid TOML"),
    "crossed limits": ("[limits]\neta_c = [1.0, 0.5]\n", "limits.eta_c: lower limit"),
    "filter below two steps": ("[gains]\ntau_v = [0.001, 0.02]\n", "gains.tau_v: 0.001 is below 2 dt"),
    "non-square centre grid": ("[rbf]\ncentres = [9, 24, 25, 9, 25, 25, 25]\n", "perfect square"),
    "log interval below dt": ("log_interval = 0.0001\n", "log_interval:"),
    "unknown model": ("model = \"flat\"\n", "model: unknown model 'flat': give one of ahv, "
                      "curved, parker, parker-design or the path of a model file (.py)"),
    "model not a name": ("model = 3\n", "model: got int"),
    "signs not one per parameter": ("[uncertainty]\nsigns = [1.0, 1.0]\n",
                                    "uncertainty.signs: got list of length 2"),
}


@pytest.mark.parametrize("case", BAD_SCENARIOS)
def test_a_bad_scenario_file_exits_2_with_one_line_naming_it(case: str, tmp_path: Path,
                                                             capsys) -> None:
    text, expected = BAD_SCENARIOS[case]
    path = tmp_path / "bad.toml"
    path.write_text(text)
    out = tmp_path / "out"
    assert main(["--scenario", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and expected in err[0], err
    assert not out.exists() or list(out.iterdir()) == []


BAD_FLAGS = {
    "delta out of range": (["--delta", "0.7"], "--delta: uncertainty.delta"),
    "delta non-finite": (["--delta", "inf"], "--delta: uncertainty.delta: got non-finite"),
    "dt negative": (["--dt", "-1"], "--dt: dt: got -1.0"),
    "t-final zero": (["--t-final", "0"], "--t-final: t_final: got 0.0"),
    "controller": (["--controller", "lqr"], "--controller: controller: got 'lqr'"),
    "missing file": (["--scenario", "no/such/file.toml"], "cannot read 'no/such/file.toml'"),
    "unknown name": (["--scenario", "nonesuch"], "neither a builtin scenario"),
    "unknown model": (["--model", "flat"], "--model: model: unknown model 'flat': give one of"),
}


@pytest.mark.parametrize("case", BAD_FLAGS)
def test_a_bad_flag_exits_2_with_one_line_naming_it(case: str, tmp_path: Path, capsys) -> None:
    args, expected = BAD_FLAGS[case]
    out = tmp_path / "out"
    assert main([*args, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and expected in err[0], err
    assert not out.exists() or list(out.iterdir()) == []


def test_a_non_number_flag_exits_2_without_a_traceback(tmp_path: Path) -> None:
    done = run_cli(["--delta", "lots", "--out", str(tmp_path / "out")])
    assert done.returncode == 2
    assert len(done.stderr.strip().splitlines()) == 1 and "--delta" in done.stderr
    assert "Traceback" not in done.stderr and not (tmp_path / "out").exists()


def test_an_unwritable_out_folder_exits_2(tmp_path: Path, capsys) -> None:
    # /proc refuses new folders even to root; a 0o500 folder stops everyone else
    locked = tmp_path / "locked"
    locked.mkdir(mode=0o500)
    target = Path("/proc/ahv-codegen-test/run") if os.geteuid() == 0 else locked / "run"
    assert main([*SHORT, "--out", str(target)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--out" in err[0] and "cannot create" in err[0]


def test_an_out_path_that_is_a_file_exits_2(tmp_path: Path, capsys) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert main([*SHORT, "--out", str(blocker / "run")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--out" in err[0]
    assert blocker.read_text() == "x"


def test_a_forced_divergence_exits_3_with_a_partial_time_series(tmp_path: Path) -> None:
    scenario = tmp_path / "absurd.toml"
    scenario.write_text("t_final = 20.0\n[gains]\nc_h = [400.0, 400.0, 400.0, 400.0]\n")
    done = run_cli(["--scenario", str(scenario), "--out", str(tmp_path / "out")])
    assert done.returncode == 3, done.stderr
    assert "diverged:" in done.stderr and "at t =" in done.stderr
    metrics = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert metrics["diverged"] is True
    stop = metrics["divergence"]
    assert 0 < stop["time"] < 20.0 and len(stop["state"]) == 7
    series = np.load(tmp_path / "out" / "timeseries.npz")
    assert 0 < len(series["t"]) < 401 and series["t"][-1] <= stop["time"]


# --------------------------------------------------------------------------- the model flown

def test_sim_model_curved_flies_the_paper_scenario_from_its_own_trim(tmp_path: Path) -> None:
    """--model curved: the curved-earth model's trim (less lift needed: a smaller alpha), the
    paper scenario flown without divergence; the model is in the written scenario."""
    flat, curved = tmp_path / "flat", tmp_path / "curved"
    assert main(["--t-final", "5", "--out", str(flat), "--quiet"]) == 0
    assert main(["--model", "curved", "--t-final", "5", "--out", str(curved), "--quiet"]) == 0
    back = scenarios.load(str(curved / "scenario.toml"))
    assert back["model"] == "curved" and scenarios.load(str(flat / "scenario.toml"))["model"] == "ahv"
    m = json.loads((curved / "metrics.json").read_text())
    assert m["status"] == "ok" and m["steps"] == 5000
    series = {name: np.load(folder / "timeseries.npz") for name, folder in (("flat", flat),
                                                                         ("curved", curved))}
    alpha0 = {name: float(z["alpha"][0]) for name, z in series.items()}
    assert 0 < alpha0["curved"] < alpha0["flat"] - 0.01, alpha0
    assert series["curved"]["V"][0] == series["flat"]["V"][0]  # the same operating point


def test_the_scenario_key_model_is_what_sim_model_sets(tmp_path: Path) -> None:
    path = tmp_path / "c.toml"
    path.write_text('name = "c"\nmodel = "curved"\nt_final = 1.0\n')
    assert scenarios.load(str(path)) == scenarios.load("paper", {"model": "curved",
                                                                 "t_final": 1.0, "name": "c"})
    assert scenarios.load(str(path), {"model": "ahv"})["model"] == "ahv"  # the flag wins


def test_list_lengths_follow_the_model() -> None:
    """The lengths of per-parameter, per-net and per-state lists come from the model: the
    builtin ones and test_loop_model's short chains (outputs of degree 2 and 3, not the AHV's 3
    and 4), so lengths fixed to the AHV's would not pass."""
    from dataclasses import replace

    from ahv_codegen.derive.model_def import Output
    from ahv_codegen.derive.models import DEFAULT_MODEL, load

    short = replace(DEFAULT_MODEL, name="short", outputs=(Output("V", 2, "velocity", "v"),
                                                          Output("h", 3, "altitude", "h")))
    assert short.channel_sizes == (2, 3) != DEFAULT_MODEL.channel_sizes
    for d in (load("ahv"), load("curved"), short):
        rules = scenarios.schema(d)
        assert rules["uncertainty"]["signs"].length == d.n_params
        assert rules["robust"]["observer"].length == d.n_states
        assert rules["rbf"]["centres"].length == sum(d.channel_sizes)
        assert rules["gains"]["c_h"].length == d.channel_sizes[1]
        assert rules["gains"]["c_v"].length == d.channel_sizes[0]
        assert rules["gains"]["tau_h"].length == d.channel_sizes[1] - 1
