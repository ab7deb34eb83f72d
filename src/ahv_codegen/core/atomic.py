"""Write a file so that readers see the old content or the new, never half of it."""

from __future__ import annotations

import errno
import os
import signal
import tempfile
from pathlib import Path

from .errors import InputError, ToolchainError


class WriteError(ToolchainError, OSError):
    """A file cannot be written (a full disk, no permission). The message is one line: the
    path, what happened and what to do; the commands print it and exit 1."""


def describe(path: Path | str, exc: OSError, elsewhere: str = "write elsewhere") -> str:
    """'<path>: <what happened>; <what to do>' for an OSError met on path; elsewhere says how to
    go around it (e.g. 'choose another --out')."""
    if exc.errno in (errno.ENOSPC, errno.EDQUOT):
        todo = f"free space on that disk or {elsewhere}"
    elif exc.errno == errno.EROFS:
        todo = f"the file system is read-only: {elsewhere}"
    elif exc.errno in (errno.EACCES, errno.EPERM):
        todo = f"ask its owner for access or {elsewhere}"
    else:
        todo = elsewhere
    return f"{path}: {exc.strerror or exc}; {todo}"


def write_atomic(path: Path, data: bytes) -> None:
    """Write data to a temporary name beside path, then rename it into place; an OSError is a
    WriteError naming path, and no temporary file is left."""
    tmp = None
    try:
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException as exc:
        if tmp is not None:
            Path(tmp).unlink(missing_ok=True)
        if isinstance(exc, OSError) and not isinstance(exc, WriteError):
            raise WriteError(describe(path, exc)) from None
        raise


def write_all_atomic(folder: Path, contents: dict[str, bytes],
                     elsewhere: str = "write elsewhere") -> list[Path]:
    """Every file (name -> bytes) to a temporary name in folder first, then all renamed into
    place with SIGINT and SIGTERM held off between the renames: the set is complete or absent,
    never half of it, and no temporary file is left. An OSError is a WriteError naming the file."""
    staged: list[tuple[str, Path]] = []
    current = folder
    try:
        for name, data in contents.items():
            current = folder / name
            fd, tmp = tempfile.mkstemp(dir=folder, prefix=f".{name}.", suffix=".tmp")
            staged.append((tmp, current))
            with os.fdopen(fd, "wb") as fh:
                fh.write(data)
            os.chmod(tmp, 0o644)
        blocked = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
        try:
            for tmp, final in staged:
                current = final
                os.replace(tmp, final)
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, blocked)
    except BaseException as exc:
        for tmp, _ in staged:
            Path(tmp).unlink(missing_ok=True)
        if isinstance(exc, OSError) and not isinstance(exc, WriteError):
            raise WriteError(describe(current, exc, elsewhere)) from None
        raise
    return [final for _, final in staged]


class OutputError(InputError, OSError):
    """The output folder cannot be created or written."""


def check_writable(folder: Path) -> None:
    """Fail early (before any work) when folder cannot hold the outputs."""
    try:
        occupied = folder.exists() and not folder.is_dir()
    except OSError as exc:  # e.g. a name too long, a folder on the way not readable
        raise OutputError(f"--out {folder}: cannot use it ({exc.strerror})") from None
    if occupied:
        raise OutputError(f"--out {folder}: exists and is not a folder")
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"--out {folder}: cannot create it ({exc.strerror})") from None
    try:
        fd, probe = tempfile.mkstemp(dir=folder, prefix=".probe.")
    except OSError as exc:
        raise OutputError(f"--out {folder}: not writable ({exc.strerror})") from None
    os.close(fd)
    os.unlink(probe)
