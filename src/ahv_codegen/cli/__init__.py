"""The command line: `ahv <command>`, and every old entry point (`python -m ahv_codegen.<command>`,
the `ahv-*` scripts) as an alias of it. The only subpackage with argparse, exit codes and signal
handling. Each command is a module here with `parser()` (prog "ahv <command>") and `run(args)`,
run by one wrapper (app.run_command); this module stays light (a Ctrl-C during the command's
imports is exit 130 too).

May import: every other subpackage (core, compiled, sim, studies, report, fmu, embedded) and
derive.

Exit codes, for every command:
  0    done
  2    bad input: an argument, a scenario, a model or campaign file, an output folder one
       cannot use (one line on stderr naming it; nothing written)
  1    the toolchain or the disk: no compiler, a foreign cache, a failed write; in a campaign
       or margin, a run that raised (finished runs are kept: rerun to resume)
  3    sim: the run diverged (its outputs are written up to the divergence); report: a run
       diverged (the report is written and says which)
  130  interrupted by SIGINT (Ctrl-C), 143 by SIGTERM: one line, no traceback; what a command
       leaves behind is complete or absent (its INTERRUPTED line says which)
A closed stdout (`ahv sim ... | head -2`) ends the command quietly, exit 0 (what it wrote to
disk is complete).
"""

from __future__ import annotations

import os
import signal
import sys
from collections.abc import Callable


class Command:
    """A subcommand: its module under ahv_codegen.cli (imported when it runs) and its summary.
    (A plain class: dataclasses and typing would cost this light module tens of ms.)"""

    __slots__ = ("module", "summary")

    def __init__(self, module: str, summary: str) -> None:
        self.module, self.summary = module, summary


class Interrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM arrived: stop (a command's `except KeyboardInterrupt` cleans up as for
    Ctrl-C), exit 128 + the signal's number."""

    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.exit_code = 128 + signum


def raise_interrupted(signum: int, frame: object) -> None:
    raise Interrupted(signum)


def install_signal_handlers() -> None:
    """SIGINT and SIGTERM raise Interrupted in the main thread (SIGTERM then also ends a compile
    in flight with its temporary file, like Ctrl-C)."""
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, raise_interrupted)


#: Every command, in the order `ahv --help` lists them.
COMMANDS = {
    "sim": Command("sim", "run a closed-loop scenario (or Table 5 with --compare) and write its "
                          "numbers and time series"),
    "campaign": Command("campaign", "robustness sweeps over the uncertainty box (sign corners, "
                                    "random samples), resumable"),
    "margin": Command("margin", "a controller's robustness margin over the sign corners, and the "
                                "trim ceiling"),
    "conditions": Command("conditions", "each controller under the conditions of a flight-control "
                                        "test, one at a time"),
    "oracle": Command("oracle", "the best any controller could do over a window: optimal "
                                "control on the true plant (IPOPT), a lower bound"),
    "tune": Command("tune", "tune a controller's runtime keys by CMA-ES over a declared campaign, "
                            "resumable"),
    "report": Command("report", "the paper's figures and Table 5: PNG, PDF, report.md, index.html"),
    "fmu": Command("fmu", "a model's plant, controller and closed loop as FMUs (and an SSP)"),
    "derive": Command("derive", "derive a model's exact terms and emit its C (or --check "
                                "generated/)"),
    "prebuild": Command("prebuild", "compile every builtin model's committed C into the build "
                                    "cache"),
    "bench": Command("bench", "the closed loop's speed, five ways, and the campaign's throughput"),
    "cruise": Command("cruise", "trim a builtin model at its operating point and print the exact "
                                "Lie terms"),
    "export": Command("export", "a scenario's controller as a folder for a flight computer (C, "
                                "parameters, trim, Makefile, CMake, PIL drivers)"),
    "pil": Command("pil", "processor in the loop: the exported controller on aarch64, armhf or "
                          "Cortex-M7 under QEMU, bit for bit against the host"),
}


def usage() -> str:
    width = max(map(len, COMMANDS))
    lines = ["usage: ahv <command> [options]  (ahv <command> --help for its options)", "",
             "commands:"]
    lines += [f"  {name:{width}}  {c.summary}" for name, c in COMMANDS.items()]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """The console script `ahv`: the command named first, with the rest of argv."""
    install_signal_handlers()  # before the command's imports: Ctrl-C there is exit 130 too
    argv = sys.argv[1:] if argv is None else list(argv)
    if not argv or argv[0] in ("-h", "--help"):
        try:
            print(usage(), flush=True)
        except BrokenPipeError:  # `ahv --help | head`: the reader has what it wanted
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0 if argv else 2
    name, rest = argv[0], argv[1:]
    if name not in COMMANDS:
        print(f"ahv: error: unknown command {name!r}; expected one of {', '.join(COMMANDS)}",
              file=sys.stderr)
        return 2
    return _run(name, rest)


def alias(name: str, argv: list[str] | None = None) -> int:
    """An old entry point of command name (`python -m ahv_codegen.<name>`, `ahv-<name>`)."""
    install_signal_handlers()
    return _run(name, sys.argv[1:] if argv is None else argv)


def _run(name: str, argv: list[str]) -> int:
    """app.run_command(name, argv); a Ctrl-C while app itself imports is its one line too."""
    try:
        from .app import run_command
    except KeyboardInterrupt as stop:
        print("interrupted: stopped", file=sys.stderr)
        return getattr(stop, "exit_code", 130)
    return run_command(name, argv)


def entry(name: str) -> Callable[[list[str] | None], int]:
    """The main(argv) of command name: the ahv-<name> script's, and the way into it in-process."""
    def main(argv: list[str] | None = None) -> int:
        return alias(name, argv)

    main.__doc__ = f"`ahv {name}` with argv (default: sys.argv[1:])."
    return main
