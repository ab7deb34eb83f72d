"""Processor in the loop: the exported controller on a target under QEMU, the plant on the host.

aarch64 and armhf (qemu-user): the controller runs as pil_target, the host's pil_host flies the
plant and references, and every step's measurement and commands cross two pipes as raw doubles.
Cortex-M7 (qemu-system-arm, mps2-an500): the whole loop runs on the target and prints its report
through semihosting (semihosting's console is the host terminal's text, with no binary input
channel a per-step link could use without a UART driver). Either report (a row of bits every
logged step, a hash of every step's state and commands) must equal, byte for byte, the same loop
compiled for this machine; the sim's compiled closed loop is compared too, within rounding.
"""

from __future__ import annotations

import os
import subprocess
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..core.errors import InputError, ToolchainError
from ..core.scenario import model_of
from .export import check_seconds, export_files, prepare, write_folder
from .targets import CROSS, TARGETS, Target, check_tools

#: a target's PIL run may take this long before it counts as hung [s]
TIMEOUT = 600.0


@dataclass(frozen=True)
class PilResult:
    """One PIL run against the host's reference run of the same loop."""

    target: str
    scenario: str
    controller: str
    seconds: float
    steps: int
    mode: str  # "per-step link" or "whole loop on target"
    wall: float  # the target run's wall time [s] (QEMU included)
    identical: bool  # the target's report equals the host's byte for byte
    first_difference: str | None  # the first report line that differs
    hash: str
    max_dev_sim: dict[str, float]  # largest |PIL - sim| over the logged rows, per state

    def record(self) -> dict[str, Any]:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


def pil_refusal(s: dict[str, Any]) -> str | None:
    """Why the PIL's host plant cannot fly s (None: it can): it is the ideal loop."""
    held = [f"noise.{k} = {v:g}" for k, v in s["noise"].items() if k != "seed" and v > 0]
    held += [f"actuators.{k} = {v:g}" for k, v in s["actuators"].items() if v > 0]
    held += [f"delay.{k} = {v:g}" for k, v in s["delay"].items() if v > 0]
    held += [f"unmodeled.amplitude = {a:g}" for a in s["unmodeled"]["amplitude"] if a != 0][:1]
    if held:
        return ("the PIL plant is the ideal loop (no sensor noise, actuator dynamics, delays or "
                f"unmodeled terms); the scenario has {', '.join(held)}")
    return None


def make(folder: Path, goal: str, t: Target) -> Path:
    """Build goal in the export folder with its own Makefile; the binary it names."""
    done = subprocess.run(["make", "-s", f"TARGET={t.name}", goal], cwd=folder,
                          capture_output=True, text=True)
    if done.returncode:
        tail = (done.stderr or done.stdout).strip().splitlines()[-1:] or ["no output"]
        raise ToolchainError(f"make TARGET={t.name} {goal} failed: {tail[0]}")
    name = goal.removeprefix("pil-")
    return folder / "build" / ("host" if goal == "pil-host" else t.name) / f"pil_{name}"


def _run(command: list[str], **kw: Any) -> subprocess.Popen:
    return subprocess.Popen(command, **kw)


def per_step(folder: Path, t: Target) -> tuple[str, float]:
    """The host plant against the controller on t (qemu-user), linked by two pipes."""
    host, controller = make(folder, "pil-host", t), make(folder, "pil-target", t)
    report = folder / f"pil_{t.name}.txt"
    to_target_r, to_target_w = os.pipe()
    to_host_r, to_host_w = os.pipe()
    start = time.perf_counter()
    ctrl = _run([*t.run, str(controller)], stdin=to_target_r, stdout=to_host_w)
    plant = _run([str(host), str(report)], stdin=to_host_r, stdout=to_target_w)
    for fd in (to_target_r, to_target_w, to_host_r, to_host_w):
        os.close(fd)
    codes = [p.wait(timeout=TIMEOUT) for p in (plant, ctrl)]
    wall = time.perf_counter() - start
    if any(codes):
        raise ToolchainError(f"PIL on {t.name}: host exited {codes[0]}, target {codes[1]}")
    return report.read_text(), wall


def whole_loop(folder: Path, t: Target) -> tuple[str, float]:
    """The whole loop on t (natively for the host's reference run), its report from stdout."""
    program = make(folder, "pil-loop", t)
    start = time.perf_counter()
    done = subprocess.run([*t.run, str(program)], capture_output=True, text=True, timeout=TIMEOUT)
    wall = time.perf_counter() - start
    if done.returncode:
        raise ToolchainError(f"PIL loop on {t.name} exited {done.returncode}: "
                             f"{done.stderr.strip()[:200]}")
    return done.stdout, wall


def parse_report(text: str, n_x: int) -> tuple[np.ndarray, np.ndarray, str]:
    """(steps, rows of x and u as floats, hash) of a PIL report."""
    steps, rows, digest = [], [], ""
    for line in text.splitlines():
        words = line.split()
        if words[:1] == ["row"]:
            steps.append(int(words[1]))
            rows.append([np.frombuffer(bytes.fromhex(w), ">f8")[0] for w in words[2:]])
        elif words[:1] == ["hash"]:
            digest = words[1]
    return np.array(steps), np.array(rows), digest


def sim_deviation(s: dict[str, Any], seconds: float, steps: np.ndarray,
                  rows: np.ndarray) -> dict[str, float]:
    """Largest |PIL - sim| per state over the logged rows (the sim's compiled closed loop)."""
    from ..sim.simulate import simulate

    model = model_of(s)
    result = simulate(s | {"t_final": seconds})
    t = result["t"]
    k = np.rint(t / s["dt"]).astype(int)
    common = np.intersect1d(k, steps)
    if len(common) < 2:
        raise ToolchainError("the PIL report and the sim share no logged step")
    mine = rows[np.searchsorted(steps, common)]
    theirs = result.log[np.searchsorted(k, common)]
    return {n: float(np.max(np.abs(mine[:, i] - theirs[:, result.columns.index(n)])))
            for i, n in enumerate(model.state_names)}


def run_pil(name: str, s: dict[str, Any], seconds: float = 20.0) -> PilResult:
    """The PIL run of scenario s on target name for its first `seconds`."""
    if name not in CROSS:
        raise InputError(f"--target: unknown target {name!r} (known: {', '.join(CROSS)})")
    t = TARGETS[name]
    check_seconds(s, seconds)
    why = pil_refusal(s)
    if why:
        raise InputError(f"--scenario {s['name']}: {why}")
    e = prepare(s)
    check_tools(t, (("make", "make"), ("cc", "gcc")))
    with tempfile.TemporaryDirectory(prefix="ahv-pil-") as tmp:
        folder = Path(tmp) / "export"
        write_folder(folder, export_files(e, seconds))
        reference, _ = whole_loop(folder, TARGETS["native"])
        report, wall = whole_loop(folder, t) if t.whole_loop else per_step(folder, t)
    steps, rows, digest = parse_report(report, e.model.n_states)
    ref_lines, lines = reference.splitlines(), report.splitlines()
    first = next((_difference(i, a, b, name) for i, (a, b)
                  in enumerate(zip(ref_lines, lines)) if a != b), None)
    if first is None and len(ref_lines) != len(lines):
        first = f"{len(ref_lines)} report lines on the host, {len(lines)} on {name}"
    n_steps = round(seconds / s["dt"])
    return PilResult(name, s["name"], s["controller"], seconds, n_steps,
                     "whole loop on target" if t.whole_loop else "per-step link", wall,
                     first is None and bool(digest), first, digest,
                     sim_deviation(s, seconds, steps, rows[:, :e.model.n_states]))


def _difference(i: int, host: str, there: str, name: str) -> str:
    """Where two report lines first differ: the line, its step and the first differing word."""
    a, b = host.split(), there.split()
    j = next((k for k, (u, v) in enumerate(zip(a, b)) if u != v), min(len(a), len(b)))
    step = f" (step {a[1]})" if a[:1] == ["row"] else ""
    return (f"report line {i + 1}{step}, word {j + 1}: host {a[j] if j < len(a) else '<end>'}, "
            f"{name} {b[j] if j < len(b) else '<end>'}")


def summary(r: PilResult) -> str:
    verdict = "bit-identical to" if r.identical else f"DIFFERS from ({r.first_difference})"
    dev = ", ".join(f"{n} {v:.1e}" for n, v in r.max_dev_sim.items() if n in ("V", "h"))
    return (f"{r.target}: {r.controller}, scenario {r.scenario}, {r.seconds:g} s ({r.steps} steps, "
            f"{r.mode}) in {r.wall:.1f} s: {verdict} the host's compiled loop (hash {r.hash}); "
            f"largest deviation from the sim's closed loop: {dev}")
