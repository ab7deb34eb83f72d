"""Signals: every signal held during a compiled call takes effect afterwards (a pool worker that
ignores the terminal's SIGINT still dies of the SIGTERM that stops it, so the pool never waits
for it), and a Ctrl-C while a command is still importing is one line, exit 130."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from ahv_codegen.core.paths import PROJECT_ROOT
from ahv_codegen.sim.simulate import held_signals

#: A campaign or margin worker (its initializer ignores SIGINT) in a compiled call when the
#: terminal's SIGINT and then stop_workers' SIGTERM arrive: the order that hung margin.
WORKER = """
import os, signal
from ahv_codegen.studies.pool import _worker_init
from ahv_codegen.sim.simulate import held_signals
_worker_init(os.getppid())
with held_signals():
    signal.raise_signal(signal.SIGINT)
    signal.raise_signal(signal.SIGTERM)
print("still running", flush=True)
"""


def test_a_worker_dies_of_the_sigterm_held_after_an_ignored_sigint() -> None:
    done = subprocess.run([sys.executable, "-c", WORKER], capture_output=True, text=True,
                          cwd=PROJECT_ROOT, timeout=60)
    assert done.returncode == -signal.SIGTERM, (done.returncode, done.stdout, done.stderr)
    assert done.stdout == ""


def test_every_held_signal_reaches_its_handler_even_after_one_raises() -> None:
    seen: list[int] = []

    def first(signum: int, _frame) -> None:
        seen.append(signum)
        raise KeyboardInterrupt

    def second(signum: int, _frame) -> None:
        seen.append(signum)

    previous = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    signal.signal(signal.SIGINT, first)
    signal.signal(signal.SIGTERM, second)
    try:
        with pytest.raises(KeyboardInterrupt):
            with held_signals() as noted:
                for signum in (signal.SIGINT, signal.SIGTERM, signal.SIGINT):
                    signal.raise_signal(signum)
                assert seen == [] and noted == [signal.SIGINT, signal.SIGTERM, signal.SIGINT]
        assert seen == [signal.SIGINT, signal.SIGTERM]  # each once, in the order they came
        assert signal.getsignal(signal.SIGINT) is first
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)


def test_a_signal_ignored_before_a_compiled_call_is_not_noted_during_it() -> None:
    """A pool worker ignores the terminal's SIGINT: it must not cut the worker's run short."""
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        with held_signals() as noted:
            signal.raise_signal(signal.SIGINT)
        assert noted == []
    finally:
        signal.signal(signal.SIGINT, previous)


#: The pool's wait with its loop over the futures' locks slowed down (a busy main thread
#: preempted there): a SIGINT raised inside it left a lock taken, the manager thread blocked on
#: it and shutdown waited for that thread forever. Runs are abs(i), so the main thread is busy.
PREEMPTED = """
import os, signal, sys, threading, time
from concurrent.futures import _base
def slow_enter(self):
    for future in self.futures:
        future._condition.acquire()
        time.sleep(0.001)
_base._AcquireFutures.__enter__ = slow_enter
from ahv_codegen.cli import install_signal_handlers
install_signal_handlers()
from ahv_codegen.studies import campaign
from ahv_codegen.studies.pool import process_pool, stop_workers
campaign.run_one = abs
done = []
def on_record(record):
    done.append(record)
    if len(done) == 100:
        threading.Timer(0.05, os.kill, (os.getpid(), signal.SIGINT)).start()
try:
    with process_pool(2) as pool:
        try:
            while True:
                campaign.execute(range(200), pool, window=32, on_record=on_record)
        except KeyboardInterrupt:
            stop_workers(pool)
            raise
except KeyboardInterrupt:
    sys.exit(130)
"""


def test_a_ctrl_c_inside_the_pools_wait_does_not_hang_its_shutdown(tmp_path: Path) -> None:
    for attempt in range(3):
        try:
            done = subprocess.run([sys.executable, "-c", PREEMPTED], capture_output=True,
                                  text=True, cwd=PROJECT_ROOT, timeout=60,
                                  env={**os.environ, "AHV_CODEGEN_CACHE": str(tmp_path)})
        except subprocess.TimeoutExpired:
            pytest.fail(f"the pool's shutdown hung after a Ctrl-C in its wait (try {attempt})")
        assert done.returncode == 130 and done.stderr == "", (done.returncode, done.stderr)


#: Two workers started and the group interrupted at once, while they still import.
STARTING = """
import sys, time
from ahv_codegen.cli import install_signal_handlers
install_signal_handlers()
from ahv_codegen.studies.pool import process_pool, stop_workers
pool = process_pool(2)
try:
    futures = [pool.submit(abs, i) for i in range(4)]
    print("started", flush=True)
    [f.result() for f in futures]
except KeyboardInterrupt:
    time.sleep(3)  # a parent slow to stop them (a loaded machine): what would they print?
    stop_workers(pool)
    pool.shutdown(wait=True, cancel_futures=True)
    sys.exit(130)
"""


#: A worker's start made slow (a loaded machine): the Ctrl-C lands while it starts.
SLOW_START = """
import sys, time
if "--multiprocessing-fork" in sys.orig_argv:
    time.sleep(2)
"""


def test_a_ctrl_c_while_the_workers_start_is_no_traceback_of_theirs(tmp_path: Path) -> None:
    (tmp_path / "sitecustomize.py").write_text(SLOW_START)
    path = os.pathsep.join([str(tmp_path), *filter(None, [os.environ.get("PYTHONPATH")])])
    proc = subprocess.Popen([sys.executable, "-c", STARTING], cwd=PROJECT_ROOT,
                            env={**os.environ, "AHV_CODEGEN_CACHE": str(tmp_path / "cache"),
                                 "PYTHONPATH": path},
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    try:
        assert proc.stdout.readline() == "started\n"
        time.sleep(1.0)  # the workers are in their slow start
        os.killpg(proc.pid, signal.SIGINT)  # a terminal's Ctrl-C: the workers too
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130 and err == "", err


#: An import every command makes at its top, before the rest of its imports: printed by
#: -X importtime when it is done, so the Ctrl-C lands among the imports that follow.
MARKER = "ahv_codegen.derive.models"


@pytest.mark.parametrize("args", [["ahv_codegen.sim", "--t-final", "1"],
                                  ["ahv_codegen.campaign", "--samples", "2", "--corners"],
                                  ["ahv_codegen.margin", "--controller", "dsc"],
                                  ["ahv_codegen.fmu", "--fmus", "plant"],
                                  ["ahv_codegen"], ["ahv", "sim"],
                                  ["ahv-sim"],
                                  ["ahv-campaign", "--corners"]],
                         ids=["sim", "campaign", "margin", "fmu", "package", "ahv", "ahv-sim",
                              "ahv-campaign"])
def test_a_ctrl_c_during_the_imports_is_one_line_exit_130(tmp_path: Path, args: list[str]) -> None:
    """python -m each command, and the console scripts (PYTHONPROFILEIMPORTTIME is -X
    importtime)."""
    env = {**os.environ, "AHV_CODEGEN_CACHE": str(tmp_path / "cache"),
           "PYTHONPROFILEIMPORTTIME": "1"}
    script = Path(sys.executable).parent / args[0]
    installed = args[0] == "ahv" or args[0].startswith("ahv-")  # a console script
    if installed and not script.exists():
        pytest.skip(f"{args[0]} is not installed beside {sys.executable}")
    command = [str(script)] if installed else [sys.executable, "-m", args[0]]
    proc = subprocess.Popen([*command, *args[1:], "--out", str(tmp_path / "out")], env=env,
                            cwd=PROJECT_ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)
    try:
        seen = []
        for line in proc.stderr:
            seen.append(line)
            if line.split("|")[-1].strip() == MARKER:
                break
        assert seen and seen[-1].split("|")[-1].strip() == MARKER, "".join(seen)
        os.killpg(proc.pid, signal.SIGINT)  # a terminal's Ctrl-C: the whole group
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    err = "".join(line for line in [*seen, *err.splitlines(keepends=True)]
                  if not line.startswith("import time:"))
    assert proc.returncode == 130, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err and "interrupted" in lines[0], err
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())


@pytest.mark.slow
def test_ctrl_c_to_margin_with_two_workers_never_hangs(tmp_path: Path) -> None:
    """The hang took 1 try in about 13: 16 tries, each a Ctrl-C to the whole group while both
    workers are in compiled rollouts, each must end (130, its one line) within 60 s."""
    env = {"AHV_CODEGEN_CACHE": str(tmp_path / "cache"), **os.environ}
    for attempt in range(16):
        out = tmp_path / f"m{attempt}"
        proc = subprocess.Popen([sys.executable, "-m", "ahv_codegen.margin", "--controller",
                                 "rbf-dsc", "--workers", "2", "--out", str(out)], env=env,
                                cwd=PROJECT_ROOT, stdout=subprocess.DEVNULL,
                                stderr=subprocess.PIPE, text=True, start_new_session=True)
        try:
            deadline = time.monotonic() + 120
            while not list(out.glob("runs_delta_*/runs/*.json")) and time.monotonic() < deadline:
                assert proc.poll() is None, proc.communicate()
                time.sleep(0.02)
            time.sleep(0.05 * (attempt % 5))  # at other points of the next runs
            os.killpg(proc.pid, signal.SIGINT)
            _, err = proc.communicate(timeout=60)
        except subprocess.TimeoutExpired:
            pytest.fail(f"margin hung after a Ctrl-C (attempt {attempt + 1})")
        finally:
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)
        assert proc.returncode == 130, (attempt, err)
        assert err.strip().splitlines() == [
            "interrupted: finished runs are kept; rerun the same command to resume"], err


def test_a_ctrl_c_while_the_command_wrapper_imports_is_one_line(monkeypatch, capsys) -> None:
    """The Ctrl-C lands while `ahv_codegen.cli.app` itself is imported (an interrupt raised by
    the import: the handlers are installed just before it)."""
    import ahv_codegen.cli as cli
    from ahv_codegen.cli import Interrupted

    class Interrupting:
        def find_spec(self, name, path=None, target=None):
            if name == "ahv_codegen.cli.app":
                raise Interrupted(signal.SIGINT)
            return None

    monkeypatch.setattr(cli, "install_signal_handlers", lambda: None)  # keep pytest's own
    monkeypatch.delitem(sys.modules, "ahv_codegen.cli.app", raising=False)
    monkeypatch.delattr(cli, "app", raising=False)
    monkeypatch.setattr(sys, "meta_path", [Interrupting(), *sys.meta_path])
    try:
        code = cli.alias("sim", [])
    except KeyboardInterrupt:
        pytest.fail("the interrupt escaped the wrapper (a traceback)")
    assert code == 130
    out = capsys.readouterr()
    assert out.err == "interrupted: stopped\n" and out.out == ""


def test_a_ctrl_c_during_a_trim_is_not_dropped(monkeypatch) -> None:
    """CasADi runs Python's handler inside a call and drops what it raises: a Ctrl-C during
    margin's trim ceiling was lost and the command ran on. The trim holds it and delivers it."""
    from ahv_codegen.compiled.model import load_model
    from ahv_codegen.sim.trim import trim

    model = load_model()
    real = model.function

    def swallowing(name: str):
        function = real(name)

        def call(*args):
            try:
                signal.raise_signal(signal.SIGINT)  # the handler runs inside the call ...
            except KeyboardInterrupt:
                pass  # ... and what it raises is dropped
            return function(*args)
        return call

    monkeypatch.setattr(model, "function", swallowing)
    with pytest.raises(KeyboardInterrupt):
        trim(4700.0, 34000.0, model=model)


def test_a_ctrl_c_that_a_library_import_turns_into_its_error_is_still_one_line(
        monkeypatch, capsys) -> None:
    """numpy's import turned an interrupt into ImportError (a traceback, exit 1): the signals
    are held while the command imports and delivered after."""
    import ahv_codegen.cli as cli
    from ahv_codegen.cli.app import run_command

    class NumpyLike:
        def find_spec(self, name, path=None, target=None):
            if name == "ahv_codegen.cli.cruise":
                try:
                    signal.raise_signal(signal.SIGINT)
                except KeyboardInterrupt as exc:
                    raise ImportError("importing the C-extensions failed") from exc
            return None

    previous = signal.signal(signal.SIGINT, cli.raise_interrupted)
    try:
        monkeypatch.delitem(sys.modules, "ahv_codegen.cli.cruise", raising=False)
        monkeypatch.setattr(sys, "meta_path", [NumpyLike(), *sys.meta_path])
        code = run_command("cruise", ["--help"])
    finally:
        signal.signal(signal.SIGINT, previous)
    assert code == 130 and capsys.readouterr().err.startswith("interrupted:")
