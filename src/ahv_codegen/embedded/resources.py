"""What the exported controller needs on each target: sections, the worst stack of a step, the
libm functions it calls, and (on this machine, by callgrind) the instructions of a step, with
libm's exp, sin and cos and with the closed loop's own.

Everything is built by the export folder's own Makefile (TARGET=..., OWN_MATH=..., B=...), so
the numbers are those of the folder a user gets.
"""

from __future__ import annotations

import re
import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

from ..derive.loop_layout import loop_names
from ..core.errors import ToolchainError
from .export import STACK_BUDGET, Export, export_files, write_folder
from .targets import TARGETS, Target

#: the demo's steps: callgrind's count over them, divided by it, is a step's
DEMO_STEPS = 1000
#: the host builds callgrind counts: the default flags (x86-64 has no FMA instruction: the own
#: exp's fma is a libm call) and with FMA instructions, as aarch64 and Cortex-M7 have
HOST_OPTS = ("-O2", "-O2 -mfma")
#: a 400 MHz Cortex-M7 at 1 kHz: cycles per period
M7_CYCLES_PER_MS = 400_000


@dataclass(frozen=True)
class Footprint:
    """The controller object of one target and math."""

    target: str
    own_math: bool
    text: int
    data: int
    bss: int
    stack: int  # worst stack of ahv_ctrl_step: its frame and its callees' along the worst path
    stack_path: tuple[str, ...]
    libm: tuple[str, ...]  # the functions it leaves to the C library


def _make(folder: Path, t: Target, own: bool, goal: str, opt: str = "-O2",
          budget: int = STACK_BUDGET) -> Path:
    b = folder / "build" / f"{t.name}-{'own' if own else 'libm'}{opt.replace(' ', '')}"
    done = subprocess.run(["make", "-s", f"TARGET={t.name}", f"OWN_MATH={int(own)}", f"B={b}",
                           f"OPT={opt}", f"STACK_BUDGET={budget}", str(b / goal)], cwd=folder, capture_output=True, text=True)
    if done.returncode:
        raise ToolchainError(f"make TARGET={t.name} {goal}: "
                             f"{(done.stderr or done.stdout).strip().splitlines()[-1:]}")
    return b / goal


def _tool(t: Target, name: str) -> str:
    return f"{t.prefix}{name}" if t.prefix else name


def sections(t: Target, obj: Path) -> tuple[int, int, int]:
    """(.text, .data, .bss) of obj in bytes (Berkeley size: .text includes read-only data)."""
    out = subprocess.run([_tool(t, "size"), str(obj)], capture_output=True, text=True, check=True)
    text, data, bss = out.stdout.splitlines()[1].split()[:3]
    return int(text), int(data), int(bss)


def worst_stack(ci: Path, root: str) -> tuple[int, tuple[str, ...]]:
    """The deepest stack from root in gcc's -fcallgraph-info=su graph: the sum of the frames
    along the worst call path (a callee outside the file, e.g. libm, counts 0)."""
    text = ci.read_text()
    frames: dict[str, int] = {}
    for m in re.finditer(r'node: \{ title: "([^"]+)" label: "([^"]*)"', text):
        size = re.search(r"(\d+) bytes", m[2])
        frames[m[1]] = int(size[1]) if size else 0
    edges: dict[str, list[str]] = {}
    for m in re.finditer(r'edge: \{ sourcename: "([^"]+)" targetname: "([^"]+)"', text):
        edges.setdefault(m[1], []).append(m[2])
    start = next((n for n in frames if n.split(":")[-1] == root), None)
    if start is None:
        raise ToolchainError(f"{ci}: no function {root} in the call graph")

    def deepest(node: str, seen: frozenset) -> tuple[int, tuple[str, ...]]:
        below = [deepest(c, seen | {node}) for c in set(edges.get(node, [])) if c not in seen]
        best = max(below, default=(0, ()))
        return frames.get(node, 0) + best[0], (node.split(":")[-1].split(".")[0], *best[1])

    return deepest(start, frozenset())


def undefined(t: Target, obj: Path) -> tuple[str, ...]:
    """The functions obj calls in the C library (memcpy and the like excluded)."""
    out = subprocess.run([_tool(t, "nm"), "-u", str(obj)], capture_output=True, text=True, check=True)
    names = [line.split()[-1] for line in out.stdout.splitlines() if line.strip()]
    return tuple(sorted(n for n in names if not n.startswith(("_", "mem"))))


def footprint(folder: Path, e: Export, t: Target, own: bool) -> Footprint:
    names = loop_names(e.model)
    obj = _make(folder, t, own, f"{names.controller}.o")
    stack, path = worst_stack(obj.with_suffix(".ci"), names.ctrl_step)
    return Footprint(t.name, own, *sections(t, obj), stack, path, undefined(t, obj))


def instructions_per_step(folder: Path, e: Export, own: bool, opt: str) -> float:
    """Instructions of one ahv_ctrl_step call on this machine (callgrind, the demo's steps)."""
    if shutil.which("valgrind") is None:
        raise ToolchainError("valgrind not found: install it with `apt-get install valgrind`")
    names = loop_names(e.model)
    demo = _make(folder, TARGETS["native"], own, f"{names.prefix}_ctrl_demo", opt,
                 budget=4 * STACK_BUDGET)  # counted, not shipped
    out = demo.with_name("callgrind.out")
    subprocess.run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}",
                    f"--toggle-collect={names.ctrl_step}", str(demo)], capture_output=True,
                   check=True)
    totals = re.search(r"^totals: (\d+)", out.read_text(), re.M) or \
        re.search(r"^summary: (\d+)", out.read_text(), re.M)
    if totals is None:
        raise ToolchainError(f"callgrind wrote no totals into {out}")
    return int(totals[1]) / DEMO_STEPS


@dataclass(frozen=True)
class Resources:
    footprints: tuple[Footprint, ...]
    per_step: dict[tuple[str, bool], float]  # (OPT, own math?) -> instructions per step here
    budget: int


def measure(e: Export, targets: tuple[str, ...] = tuple(TARGETS)) -> Resources:
    """Every target's footprint with both maths, the host's instructions per step."""
    from .targets import check_tools

    with tempfile.TemporaryDirectory(prefix="ahv-res-") as tmp:
        folder = Path(tmp) / "export"
        write_folder(folder, export_files(e))
        prints = []
        for name in targets:
            check_tools(TARGETS[name])
            prints += [footprint(folder, e, TARGETS[name], own) for own in (True, False)]
        steps = {(opt, own): instructions_per_step(folder, e, own, opt)
                 for opt in HOST_OPTS for own in (True, False)}
    return Resources(tuple(prints), steps, STACK_BUDGET)


def table(r: Resources) -> str:
    """The resources as README/docs markdown."""
    lines = ["| target | exp, sin, cos | .text [B] | .data [B] | .bss [B] | worst stack of a step [B] | C library calls |",
             "|---|---|---:|---:|---:|---:|---|"]
    for f in r.footprints:
        lines.append(f"| {f.target} | {'own' if f.own_math else 'libm'} | {f.text:,} | {f.data:,} | "
                     f"{f.bss:,} | {f.stack:,} | {', '.join(f.libm) or 'none'} |")
    own, libm = r.per_step[("-O2 -mfma", True)], r.per_step[("-O2 -mfma", False)]
    base_own, base_libm = r.per_step[("-O2", True)], r.per_step[("-O2", False)]
    worst = max(r.footprints, key=lambda f: f.stack)
    lines += ["",
              f"The worst stack of a step is {worst.stack:,} B ({worst.target}, "
              f"{'own' if worst.own_math else 'libm'} math: {' -> '.join(worst.stack_path)}; gcc "
              f"-fcallgraph-info=su, a C library callee counted 0); every function is within the "
              f"budget -Wstack-usage={r.budget} (the build fails otherwise).",
              "",
              f"Instructions per step on x86-64 (callgrind, the demo's {DEMO_STEPS} steps): with FMA "
              f"instructions (-mfma, as aarch64 and Cortex-M7 have) {libm:,.0f} with libm's exp, sin "
              f"and cos, {own:,.0f} with the closed loop's own ({100 * (libm - own) / libm:.0f} % "
              f"fewer); without (plain x86-64, where the own exp's fma is a libm call) {base_libm:,.0f} "
              f"and {base_own:,.0f}.",
              f"At 1 kHz a 400 MHz Cortex-M7 has {M7_CYCLES_PER_MS:,} cycles per period; on paper, "
              f"at 1 to 3 cycles per instruction (double-precision FPU, divisions and square roots "
              f"slower), a step takes {own:,.0f} to {3 * own:,.0f} cycles: "
              f"{100 * own / M7_CYCLES_PER_MS:.1f} to {300 * own / M7_CYCLES_PER_MS:.1f} % of the period. "
              "The own sin and cos call libm only beyond |x| > pi/4, outside the envelope "
              "(alpha_max 0.5 rad): the C library calls listed are linked, not run."]
    return "\n".join(lines)
