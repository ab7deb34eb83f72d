"""The command line as a new user meets it: one wrapper for every command (a closed pipe, a signal
during the first imports), what `ahv sim` says about a run that may not be what was meant, cruise
by --model, and the small things of the model API and the generated folder."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from ahv_codegen.cli.cruise import main as cruise_main
from ahv_codegen.cli.sim import main as sim_main
from ahv_codegen.cli.sim import paper_row
from ahv_codegen.core import scenario as scenarios
from ahv_codegen.core.paths import GENERATED_DIR, PROJECT_ROOT

SHORT = ["--t-final", "2"]


def test_a_closed_pipe_ends_the_command_quietly(tmp_path: Path) -> None:
    """`ahv sim ... | head -2`: the reader is gone before the summary is printed (its end of the
    pipe closed at once); no BrokenPipeError traceback, exit 0 (the outputs are on disk)."""
    sim = subprocess.Popen([sys.executable, "-m", "ahv_codegen.sim", *SHORT, "--out",
                            str(tmp_path / "out")], stdout=subprocess.PIPE,
                           stderr=subprocess.PIPE, cwd=PROJECT_ROOT)
    sim.stdout.close()
    err = sim.stderr.read().decode()
    assert sim.wait(timeout=120) == 0, err
    assert "Traceback" not in err and "BrokenPipe" not in err and err == "", err
    assert (tmp_path / "out" / "metrics.json").exists()


def test_the_command_list_into_a_closed_pipe_ends_quietly() -> None:
    """`ahv --help | head -1`: the list of commands printed into a pipe already closed is exit 0
    and nothing on stderr (it was a BrokenPipeError traceback)."""
    ahv = subprocess.Popen([sys.executable, "-c", "import sys; from ahv_codegen.cli import main; "
                            "sys.exit(main(['--help']))"], stdout=subprocess.PIPE,
                           stderr=subprocess.PIPE, cwd=PROJECT_ROOT)
    ahv.stdout.close()
    err = ahv.stderr.read().decode()
    assert ahv.wait(timeout=60) == 0 and err == "", err


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_during_the_first_imports_is_one_line_and_128_plus_n(signum: int) -> None:
    """The handlers are in place before the command's imports (numpy, CasADi, the build cache):
    a signal 0.3 s after the start ends it with one line, no traceback."""
    proc = subprocess.Popen([sys.executable, "-m", "ahv_codegen.sim", "--compare"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            cwd=PROJECT_ROOT)
    time.sleep(0.3)
    proc.send_signal(signum)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 128 + signum, err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err


def test_a_switch_time_the_run_never_reaches_is_said(tmp_path: Path, capsys) -> None:
    """t_switch = 300 in a 200 s run: the uncertainty never switches on; one warning line (a run
    shortened below the paper's own switch time is a short run and says nothing)."""
    late = tmp_path / "late.toml"
    late.write_text("t_final = 2.0\n[uncertainty]\nt_switch = 3.0\n")
    assert sim_main(["--scenario", str(late), "--out", str(tmp_path / "a"), "--quiet"]) == 0
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and "t_switch = 3 s" in err[0] and "never switches on" in err[0], err
    assert sim_main([*SHORT, "--out", str(tmp_path / "b"), "--quiet"]) == 0
    assert capsys.readouterr().err == ""


def test_the_paper_row_is_shown_under_the_papers_experiment_only() -> None:
    paper = scenarios.load("paper")
    assert paper_row(paper) is not None and paper_row(paper).rms_V == 0.074
    assert paper_row(scenarios.load("paper", {"controller": "dsc"})).rms_V == 0.089
    for other in ({"t_final": 20.0}, {"dt": 0.01}, {"uncertainty": {"delta": 0.1}},
                  {"controller": "rbf-dsc-robust"}, {"model": "curved"}):
        assert paper_row(scenarios.load("paper", other)) is None, other


def test_a_short_run_prints_no_paper_row(tmp_path: Path, capsys) -> None:
    assert sim_main([*SHORT, "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "RMS error, whole run" in out and "paper Table 5" not in out


def test_flags_over_the_default_folder_say_they_replace_it(tmp_path: Path, monkeypatch,
                                                           capsys) -> None:
    """`sim --t-final 0.5` writes results/paper/ like `make run`: one line says so."""
    monkeypatch.chdir(tmp_path)
    assert sim_main([*SHORT, "--quiet"]) == 0
    assert capsys.readouterr().err == ""  # nothing there yet
    assert sim_main(["--t-final", "1", "--quiet"]) == 0
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and "results/paper/" in err[0] and "--out" in err[0], err


@pytest.mark.parametrize("argv", [["curved"], ["--model", "curved"]])
def test_cruise_takes_the_model_by_name_or_by_flag(argv: list[str], capsys) -> None:
    assert cruise_main(argv) == 0
    out = capsys.readouterr().out
    assert out.startswith("level-flight trim of the curved-earth AHV model") and "B = [[" in out


def test_cruise_refuses_an_unknown_model_in_one_line(capsys) -> None:
    with pytest.raises(SystemExit) as stop:
        cruise_main(["--model", "flat"])
    err = capsys.readouterr().err
    assert stop.value.code == 2 and err.count("\n") == 1 and "'flat'" in err, err


def test_a_batch_of_another_length_names_its_argument(compiled_model, cruise) -> None:
    """x of 3 rows with u of 2: one ValueError naming u, not numpy's broadcast error."""
    x = np.tile(cruise.state, (3, 1))
    with pytest.raises(ValueError, match=r"^u has 2 rows where the batch has 3"):
        compiled_model.dynamics(x, np.tile(cruise.input, (2, 1)))
    assert compiled_model.dynamics(x, cruise.input).shape == (3, 7)


def test_the_generated_makefile_preamble_ends_its_line() -> None:
    for folder in (GENERATED_DIR, GENERATED_DIR / "curved"):
        lines = (folder / "Makefile").read_text().splitlines()
        casadi = next(line for line in lines if line.startswith("# CasADi "))
        assert casadi.endswith(".") and casadi.count("#") == 1, casadi
