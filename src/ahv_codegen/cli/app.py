"""What every command shares: an argument parser whose errors are one line, and the one wrapper
that runs a command (its errors, signals and a closed pipe, as the exit codes of ahv_codegen.cli
say)."""

from __future__ import annotations

import argparse
import importlib
import os
import signal
import sys
from typing import NoReturn


class OneLineParser(argparse.ArgumentParser):
    """argparse, but a usage error is one line on stderr and exit code 2 (no usage block)."""

    def error(self, message: str) -> NoReturn:
        from ..core.errors import one_line

        print(f"{self.prog}: error: {one_line(message)}", file=sys.stderr)
        raise SystemExit(2)


def command_parser(name: str, description: str) -> OneLineParser:
    """The parser of command name, `ahv <name>` in its usage and its errors."""
    return OneLineParser(prog=f"ahv {name}", description=description)


def add_model_flag(p: argparse.ArgumentParser) -> None:
    """--model of the commands that fly a loop (sim and the studies)."""
    from ..derive.models import BUILTIN

    p.add_argument("--model", help=f"model flown: a builtin one ({', '.join(BUILTIN)}) or the "
                                   "path of a model file (default: the scenario's, ahv)")


def quiet_stdout() -> None:
    """Point stdout at /dev/null, so that the interpreter's last flush into a closed pipe does
    not print its own error."""
    os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())


def run_command(name: str, argv: list[str]) -> int:
    """Parse argv with command name's parser() and run(args) it; an AhvError or an OSError is one
    line (errors.report), SIGINT / SIGTERM one line and 130 / 143, a closed stdout a quiet end."""
    from ..core.errors import AhvError, report
    from . import COMMANDS

    what = "stopped"
    try:
        held = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
        try:  # held while the command imports: numpy turns an interrupt there into ImportError
            command = importlib.import_module(f"{__package__}.{COMMANDS[name].module}")
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, held)
        what = getattr(command, "INTERRUPTED", what)
        return command.run(command.parser().parse_args(argv))
    except KeyboardInterrupt as stop:
        print(f"interrupted: {what}", file=sys.stderr)
        return getattr(stop, "exit_code", 130)
    except BrokenPipeError:  # e.g. `ahv sim ... | head -2`: the reader has what it wanted
        quiet_stdout()
        return 0
    except (AhvError, OSError) as exc:  # bad input 2, the toolchain or the disk 1: one line
        return report(exc)
