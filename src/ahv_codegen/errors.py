"""The one base class of the errors the commands report, and the exit code each kind means.

Every command catches AhvError at its top, prints its message as one line and exits with its
exit_code: 2 for bad input (a scenario, an argument, a model definition: fix what you gave),
1 for the toolchain or the disk (a compiler, the cache, a write: fix the machine). Nothing
else is caught, so a bug still shows its traceback.
"""

from __future__ import annotations


class AhvError(Exception):
    """An error the commands print as one line and exit with exit_code."""

    exit_code = 2


class InputError(AhvError, ValueError):
    """What the user gave is wrong (the message names it): exit code 2."""

    exit_code = 2


class ToolchainError(AhvError):
    """The machine cannot do it (no compiler, a foreign cache, a full disk): exit code 1."""

    exit_code = 1


def report(exc: AhvError, prog: str | None = None) -> int:
    """Print exc as the command's one-line error and return its exit code."""
    import sys

    first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
    print(f"{prog}: error: {first}" if prog else f"error: {first}", file=sys.stderr)
    return exc.exit_code
