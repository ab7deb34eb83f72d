"""A run is rolled out in bounded slices: the numbers are those of one call, the log buffer is
the default's whatever the run's length, and a signal is acted on within a second, on a
terminal or not, without a traceback."""

from __future__ import annotations

import os
import pty
import signal
import subprocess
import sys
import time
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from ahv_codegen.core import scenario as scenarios
from ahv_codegen.derive.loop_layout import DEFAULT_STRUCTURE
from ahv_codegen.compiled.loop_library import load_loop
from ahv_codegen.compiled.params import run_inputs
from ahv_codegen.sim.simulate import rollout, simulate
from ahv_codegen.sim.trim import trim


def test_a_long_run_in_slices_equals_one_call() -> None:
    """30 s logged at every step: 30001 rows, seven slices of the 4001-row buffer, against one
    call into a loop compiled with a buffer for all of them."""
    s = scenarios.load("paper", {"t_final": 30.0, "log_interval": 0.001,
                                 "uncertainty": {"t_switch": 10.0}})
    sliced = simulate(s)
    assert sliced.trim is not None and len(sliced.log) == 30001
    point = trim(s["initial"]["V"], s["initial"]["h"])
    inputs = run_inputs(s, point.state, point.input)
    assert inputs.structure.log_rows == DEFAULT_STRUCTURE.log_rows  # no structure per length
    big = inputs.structure.__class__(**{**inputs.structure.__dict__, "log_rows": 30001})
    whole = rollout(load_loop(big), inputs, s, point, [(0, inputs.n_steps)], None)
    np.testing.assert_array_equal(sliced.log, whole.log)
    np.testing.assert_array_equal(sliced.final_state, whole.final_state)
    assert {k: v for k, v in sliced.metrics.items() if k != "wall_seconds"} == \
        {k: v for k, v in whole.metrics.items() if k != "wall_seconds"}


def test_a_sliced_run_writes_its_log_once() -> None:
    """The chunked path costs what one call costs: each slice's rows go straight to their place
    in the run's one log array, never copied per slice or joined at the end (either would at
    least double the peak memory a run allocates). Memory, not time: the suite never times."""
    s = scenarios.load("paper", {"t_final": 30.0, "log_interval": 0.001})
    simulate(s)  # the library loaded, the trim cached
    tracemalloc.start()
    try:
        result = simulate(s)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert len(result.log) == 30001  # eight slices of the 4001-row buffer
    assert peak < 1.5 * result.log.nbytes, (peak, result.log.nbytes)


def _long_run(args: list[str], terminal: bool) -> subprocess.Popen:
    command = [sys.executable, "-m", "ahv_codegen.sim", "--t-final", "20000", *args]
    if not terminal:
        return subprocess.Popen(command, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True)
    leader, follower = pty.openpty()
    proc = subprocess.Popen(command, stdin=follower, stdout=follower, stderr=follower,
                            start_new_session=True)
    os.close(follower)
    proc.terminal = leader  # type: ignore[attr-defined]
    return proc


def _output(proc: subprocess.Popen) -> str:
    if hasattr(proc, "terminal"):
        chunks = []
        while True:
            try:
                data = os.read(proc.terminal, 65536)
            except OSError:
                break
            if not data:
                break
            chunks.append(data)
        os.close(proc.terminal)
        return b"".join(chunks).decode(errors="replace")
    return proc.communicate()[1]


@pytest.mark.slow
@pytest.mark.parametrize("terminal", [True, False], ids=["terminal", "pipe"])
@pytest.mark.parametrize("signum, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_is_acted_on_within_two_seconds(tmp_path: Path, terminal: bool, signum: int,
                                                 code: int) -> None:
    out = tmp_path / "out"
    proc = _long_run(["--out", str(out)], terminal)
    deadline = time.time() + 60
    while not out.exists() and time.time() < deadline:  # made before the run starts
        time.sleep(0.05)
    time.sleep(1.5)  # well inside the 20,000 s run (about 15 s of compute)
    assert proc.poll() is None
    sent = time.time()
    proc.send_signal(signum)
    proc.wait(timeout=30)
    waited = time.time() - sent
    text = _output(proc)
    assert proc.returncode == code, text
    assert waited < 2.0, waited
    assert "Traceback" not in text and "SystemError" not in text
    assert "no outputs written" in text
    assert list(out.iterdir()) == []


@pytest.mark.slow
@pytest.mark.parametrize("command", [
    ["ahv_codegen.campaign", "--corners", "--delta", "0.1", "0.2", "0.3", "--no-plots", "--quiet"],
    ["ahv_codegen.conditions", "--workers", "2", "--scenario", "long.toml"],
    ["ahv_codegen.margin", "--controller", "dsc", "--quiet"],
    ["ahv_codegen.bench", "--repeats", "3"],
    ["ahv_codegen.fmu", "--fmi", "2"],
], ids=lambda c: c[0].split(".")[1])
def test_ctrl_c_stops_every_command_within_two_seconds(tmp_path: Path, command: list[str]) -> None:
    (tmp_path / "long.toml").write_text("t_final = 2000.0\n")  # longer than the wait below
    args = [sys.executable, "-m", *command]
    if command[0] != "ahv_codegen.bench":
        args += ["--out", str(tmp_path / "out")]
    proc = subprocess.Popen(args, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, cwd=tmp_path)
    out = tmp_path / "out"
    deadline = time.time() + 60
    while command[0] not in ("ahv_codegen.bench", "ahv_codegen.fmu") and not out.exists() \
            and time.time() < deadline:  # made once the command has started its work
        time.sleep(0.05)
    # into the work: the FMUs build in about 3 s, the bench has no folder to wait for
    time.sleep(4.0 if command[0] == "ahv_codegen.bench" else 1.5)
    assert proc.poll() is None, proc.communicate()
    sent = time.time()
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    waited = time.time() - sent
    assert proc.returncode == 130, err
    assert waited < 2.0, waited
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
