"""The one base class of the errors the commands report, and the exit code each kind means.

The command line's one wrapper (ahv_codegen.cli.app.run_command) catches AhvError, prints its
message as one line and exits with its exit_code: 2 for bad input (a scenario, an argument, a
model definition: fix what you gave), 1 for the toolchain or the disk (a compiler, the cache, a
write: fix the machine); an OSError the project did not wrap (the disk, a permission) is
reported the same way, exit 1. Nothing else is caught, so a bug still shows its traceback. The
exit codes of every command are listed once, in ahv_codegen.cli.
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


#: The longest line a command prints for an error: what it echoes of the input is cut to fit.
MAX_LINE = 1000


def shown(value: object, limit: int = 80) -> str:
    """repr(value) for a message, at most about limit characters however long or deeply nested
    value is (a 50 MB name, 10,000 nested lists): what a message echoes of the input."""
    import reprlib

    brief = reprlib.Repr()
    brief.maxlevel, brief.maxstring, brief.maxother, brief.maxlong = 3, limit, limit, limit
    text = brief.repr(value)
    return text if len(text) <= limit + 10 else text[:limit] + "..."


def cut(text: str, limit: int = 80) -> str:
    """text (a key, a path of the input) as is, or cut to limit characters ending in '...'."""
    return text if len(text) <= limit else text[:limit - 3] + "..."


def one_line(text: str) -> str:
    """The first line of text, cut to MAX_LINE characters."""
    return cut(text.splitlines()[0] if text else "", MAX_LINE)


def report(exc: BaseException, prog: str | None = None, then: str = "") -> int:
    """Print exc as the command's one-line error (its first line, then `then`) and return its
    exit code: an AhvError's own; anything else a command chose to report 1 (an OSError the
    project did not wrap, e.g. a disk or a permission: '<path>: <what happened>')."""
    import sys

    text = str(exc)
    if isinstance(exc, OSError) and not isinstance(exc, AhvError) and exc.strerror:
        names = [str(f) for f in (exc.filename, exc.filename2) if f is not None]
        text = ": ".join([*names, exc.strerror])
    first = one_line(text) if text else type(exc).__name__
    print(f"{prog}: error: {first}{then}" if prog else f"error: {first}{then}", file=sys.stderr)
    return exc.exit_code if isinstance(exc, AhvError) else 1
