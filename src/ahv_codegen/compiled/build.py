"""Compile generated C into a cached shared library that casadi.external can load.

The cache key is the sha256 of everything that goes into the library: the source texts, the
compiler command and its version banner, and the flags. A library is written under a temporary
name and renamed into place (os.replace), with a manifest that records the key and the sha256
of the library's bytes; a library whose manifest does not match (stale, truncated, garbage) is
rebuilt, never loaded. A per-key file lock makes concurrent builders of one key compile once.
On Linux the compiler dies with the process that started it, even a SIGKILLed one
(PR_SET_PDEATHSIG), and writes into an unnamed file of the cache (O_TMPFILE) that is given its
name only once the compile succeeded: a killed build leaves nothing behind.
Files follow the cache folder: owner-only, or group-readable in a group-writable folder (a folder
every user can write is refused). A folder or entry another user owns is refused, never loaded,
unless the folder is shared on purpose (check_owner). Temporary files that a killed builder left
are swept after an hour. Every OSError is a one-line CacheError naming the path and what to do.
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import fcntl
import functools
import hashlib
import json
import os
import pwd
import secrets
import shlex
import signal
import subprocess
import stat
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

from ..core.atomic import WriteError, describe
from ..core.errors import ToolchainError

CACHE_ENV = "AHV_CODEGEN_CACHE"
# Chosen by measurement (W through the staged rollout, interleaved repeats, minimum of 4, on this
# 2-core machine): -O2 1.36, -O3 1.27, -O3 -march=native 0.79, + -ffp-contract=fast
# -freciprocal-math 0.59-0.65, + -mprefer-vector-width=256 0.57-0.58 us/step. -march=native
# vectorises the RBF kernel and gives the straight-line CasADi code more registers; 256-bit
# vectors beat 512-bit ones on AVX-512 machines. No contraction (-ffp-contract=off, explicit:
# clang's default is on) and no reciprocal rewriting, although fused multiply-adds and
# reciprocals are 20-25 % of the scalar rollout's speed: the compiler fuses and rewrites
# differently in vector and in scalar code, so with them the lane-batched rollout
# (ahv_codegen.sim.batch) would agree with the scalar one only to rounding (1e-9 over 3 s, 1e-8
# to 5e-6 in metrics over 200 s); without them each lane is its run bit for bit, and the paper's
# Table 5 is the same to every printed digit. -fno-math-errno: nothing reads errno. Neither
# -ffast-math nor -ffinite-math-only: NaN and Inf must keep their meaning for the divergence
# checks.
BASE_FLAGS: tuple[str, ...] = ("-O3", "-ffp-contract=off", "-fno-math-errno", "-fPIC", "-shared",
                               "-std=c99")
#: Used where the compiler takes them for this target (-mprefer-vector-width is x86 only). The
#: CPU they resolve to is part of the cache key (see _target_banner). -fno-semantic-interposition
#: (0.59 -> 0.55 us/step): the rollout calls its CasADi stages directly, not through the PLT.
TUNING_FLAGS: tuple[str, ...] = ("-march=native", "-mprefer-vector-width=256",
                                 "-fno-semantic-interposition")


#: A temporary file of the cache older than this (seconds) and not locked is swept away.
STALE_SECONDS = 3600.0


class BuildError(ToolchainError, RuntimeError):
    """The compiler is missing or refused the generated code."""


class CacheError(BuildError):
    """The cache cannot be read or written (a full disk, another user's files): one line naming
    the path, what happened and what to do."""


@dataclass(frozen=True)
class LibrarySpec:
    """What goes into one shared library: its stem, its C sources and the compiler flags."""

    stem: str
    sources: tuple[Path, ...]
    flags: tuple[str, ...] = field(default_factory=lambda: default_flags())


def cache_dir() -> Path:
    """$AHV_CODEGEN_CACHE, else $XDG_CACHE_HOME/ahv-codegen, else ~/.cache/ahv-codegen."""
    explicit = os.environ.get(CACHE_ENV)
    if explicit:
        return Path(explicit).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "ahv-codegen"


def compiler_command() -> list[str]:
    """The C compiler from $CC (default cc), split like a shell would."""
    return shlex.split(os.environ.get("CC") or "cc")


@functools.lru_cache(maxsize=8)
def _compiler_banner(command: tuple[str, ...]) -> str:
    try:
        done = subprocess.run([*command, "--version"], capture_output=True, text=True, check=False)
    except FileNotFoundError:
        raise BuildError(f"C compiler {command[0]!r} not found: install one or set CC") from None
    if done.returncode != 0:
        raise BuildError(f"C compiler {' '.join(command)!r} does not run: {done.stderr.strip()}")
    return done.stdout


@functools.lru_cache(maxsize=16)
def _driver_listing(command: tuple[str, ...], flags: tuple[str, ...]) -> subprocess.CompletedProcess | None:
    """The compiler driver's -### listing for flags (what it would run; nothing is compiled)."""
    try:
        return subprocess.run([*command, *flags, "-###", "-x", "c", "-c", os.devnull, "-o", os.devnull],
                              capture_output=True, text=True, check=False)
    except OSError:
        return None


def _accepts(command: tuple[str, ...], flags: tuple[str, ...]) -> bool:
    done = _driver_listing(command, flags)
    return done is not None and done.returncode == 0


def _with_tuning(tuning: tuple[str, ...]) -> tuple[str, ...]:
    return (BASE_FLAGS[0], *tuning, *BASE_FLAGS[1:])


@functools.lru_cache(maxsize=8)
def _accepted_tuning(command: tuple[str, ...]) -> tuple[str, ...]:
    """All of TUNING_FLAGS in one listing (the one _target_banner then reuses), else each alone."""
    if _accepts(command, _with_tuning(TUNING_FLAGS)):
        return TUNING_FLAGS
    return tuple(flag for flag in TUNING_FLAGS if _accepts(command, (flag,)))


def default_flags() -> tuple[str, ...]:
    """BASE_FLAGS with the tuning flags the compiler ($CC) accepts, after -O3."""
    return _with_tuning(_accepted_tuning(tuple(compiler_command())))


def _target_banner(command: tuple[str, ...], flags: tuple[str, ...]) -> str:
    """The target options the flags resolve to (what -march=native means on this CPU), from the
    compiler driver's -### listing; "" for a compiler that cannot print it."""
    done = _driver_listing(command, flags)
    if done is None:
        return ""
    tokens = [t.strip('"') for line in done.stderr.splitlines() if line.startswith(" ")
              for t in line.split()]
    return " ".join(t for t in tokens if t.startswith(("-m", "+", "-target")))


def build_key(spec: LibrarySpec, command: list[str]) -> str:
    digest = hashlib.sha256()
    for part in (json.dumps([command, list(spec.flags)]), _compiler_banner(tuple(command)),
                 _target_banner(tuple(command), spec.flags)):
        digest.update(part.encode())
    for source in spec.sources:
        digest.update(source.name.encode() + b"\0" + source.read_bytes() + b"\0")
    return digest.hexdigest()


def _file_sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _is_valid(library: Path, manifest: Path, key: str) -> bool:
    try:
        record = json.loads(manifest.read_text())
        return record.get("key") == key and record.get("sha256") == _file_sha256(library)
    except (OSError, ValueError):
        return False


#: The modes of what the cache writes: (owner-only, group-shared). Lock files are opened for
#: writing (flock on NFS needs it), so they are group-writable in a shared cache.
MODES = {"file": (0o600, 0o640), "lock": (0o600, 0o660), "folder": (0o700, 0o2750)}


def cache_group(directory: Path) -> int | None:
    """The group that shares the cache folder's files: its own group if the folder is
    group-writable, None (owner-only files) else. A folder every user can write is refused:
    anyone could plant a library there that this process would load."""
    st = directory.stat()
    if st.st_mode & stat.S_IWOTH:
        raise CacheError(f"{directory}: writable by every user (mode {st.st_mode & 0o7777:o}), so "
                         f"anyone could plant a library that would be loaded; set {CACHE_ENV} to a "
                         "folder of your own, or share one with a group (chgrp GROUP; chmod 2770)")
    return st.st_gid if st.st_mode & stat.S_IWGRP else None


def shared_on_purpose(st: os.stat_result) -> bool:
    """Whether a cache folder is shared with a group on purpose: group-owned by one of this
    user's groups, setgid (what is made in it keeps that group), group-writable and not
    writable by others. Only there may another user's entries be loaded."""
    mode = st.st_mode
    return (bool(mode & stat.S_ISGID and mode & stat.S_IWGRP) and not mode & stat.S_IWOTH
            and st.st_gid in {os.getegid(), *os.getgroups()})


def _user(uid: int) -> str:
    try:
        return f"{pwd.getpwuid(uid).pw_name} (uid {uid})"
    except KeyError:
        return f"uid {uid}"


def check_owner(path: Path, cache: Path) -> None:
    """Refuse (CacheError) a folder or entry of the cache folder `cache` that another user
    owns, unless the cache is shared on purpose (shared_on_purpose) and the entry is of its
    group, no symbolic link, and writable by nobody else than its owner (a folder: its group
    too). A library is then vouched for by its manifest's key, which this process computes
    from its own sources, flags and compiler (build_key), never takes from the cache. A path
    that does not exist passes: nothing of it is loaded."""
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        return
    if st.st_uid == os.geteuid():
        return
    top = os.stat(cache)
    writers = stat.S_IWOTH | (0 if stat.S_ISDIR(st.st_mode) else stat.S_IWGRP)
    if (shared_on_purpose(top) and st.st_gid == top.st_gid and not stat.S_ISLNK(st.st_mode)
            and not st.st_mode & writers):
        return
    raise CacheError(f"{path}: owned by {_user(st.st_uid)}, not by you ({_user(os.geteuid())}), "
                     "and not shared on purpose (a setgid folder of a group of yours, no write for "
                     f"others): not loaded; set {CACHE_ENV} to a folder of your own")


def _share(target: int | str | Path, group: int | None, kind: str = "file") -> None:
    """Give a file, lock or folder of the cache its mode (MODES) and the sharing group."""
    os.chmod(target, MODES[kind][group is not None])
    if group is not None:
        os.chown(target, -1, group)


@contextlib.contextmanager
def cache_io(path: Path) -> Iterator[None]:
    """Turn an OSError met on path into a one-line CacheError naming it and what to do."""
    try:
        yield
    except WriteError:  # already one line naming its file
        raise
    except OSError as exc:
        raise CacheError(describe(path, exc, f"set {CACHE_ENV} to another folder")) from None


def open_cache() -> tuple[Path, int | None]:
    """The cache folder (made owner-only if missing, its stale temporary files swept) and the
    group that shares its files (see cache_group)."""
    directory = cache_dir()
    try:
        directory.mkdir(mode=0o700, parents=True, exist_ok=True)
    except OSError as exc:
        raise CacheError(f"cache directory {directory} cannot be created ({exc.strerror}): "
                         f"set {CACHE_ENV} to a writable folder") from None
    if not os.access(directory, os.W_OK | os.X_OK):
        raise CacheError(f"cache directory {directory} is not writable: set {CACHE_ENV} "
                         "to a writable folder")
    group = cache_group(directory)
    with cache_io(directory):
        check_owner(directory, directory)
    sweep(directory, group)
    return directory, group


def make_cache_dir(*parts: str) -> tuple[Path, int | None]:
    """cache_dir() / parts..., each folder made shared like the cache, and the sharing group."""
    folder, group = open_cache()
    root = folder
    for part in parts:
        folder = folder / part
        with cache_io(folder):
            check_owner(folder, root)
            try:
                folder.mkdir()
            except FileExistsError:
                continue
            _share(folder, group, "folder")
    return folder, group


@contextlib.contextmanager
def locked(path: Path, group: int | None, wait: bool = True) -> Iterator[None]:
    """Hold an exclusive flock on path (made shared like the cache), released on exit;
    BlockingIOError at once if not wait and another process holds it."""
    fd = os.open(path, os.O_RDWR | os.O_CREAT, MODES["lock"][0])
    try:
        if os.fstat(fd).st_uid == os.geteuid():
            _share(fd, group, "lock")
        fcntl.flock(fd, fcntl.LOCK_EX if wait else fcntl.LOCK_EX | fcntl.LOCK_NB)
        yield
    finally:
        os.close(fd)


def sweep(directory: Path, group: int | None) -> None:
    """Remove the temporary files older than STALE_SECONDS whose key is not locked: what a
    builder killed mid-compile left (a live builder holds its key's lock)."""
    cutoff = time.time() - STALE_SECONDS
    for tmp in directory.glob(".*.tmp"):
        lock = directory / f"{tmp.name[1:].split('.', 1)[0]}.lock"
        try:
            if tmp.stat().st_mtime < cutoff:
                with locked(lock, group, wait=False):
                    tmp.unlink()
        except OSError:  # locked, gone, or another user's: left for its owner
            continue


def _write(directory: Path, name: str, data: bytes, group: int | None) -> None:
    fd, tmp = tempfile.mkstemp(dir=directory, prefix=f".{name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        _share(tmp, group)
        os.replace(tmp, directory / name)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


PR_SET_PDEATHSIG = 1  # <linux/prctl.h>


@functools.lru_cache(maxsize=1)
def _prctl() -> Callable[..., int] | None:
    """libc's prctl on Linux (looked up before any fork), else None."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        return ctypes.CDLL(None, use_errno=True).prctl
    except (OSError, AttributeError):
        return None


def _dies_with_parent() -> Callable[[], None] | None:
    """A preexec_fn that has the child killed (SIGKILL) when this process dies, however it dies;
    None where the system has no such thing (the child then outlives a SIGKILLed parent)."""
    prctl, parent = _prctl(), os.getpid()
    if prctl is None:
        return None

    def preexec() -> None:
        if prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0) == 0 and os.getppid() != parent:
            os._exit(1)  # the parent died before the request: nobody waits for this compile

    return preexec


def _run_compiler(cmd: list[str]) -> subprocess.CompletedProcess:
    return subprocess.run(cmd, capture_output=True, text=True, check=False,
                          preexec_fn=_dies_with_parent())


def _unnamed_output(folder: Path) -> int | None:
    """An unnamed file in folder (O_TMPFILE) that the compiler can write through /proc and that
    vanishes with the last process holding it; None where the system or filesystem has none."""
    if not hasattr(os, "O_TMPFILE") or not Path(f"/proc/{os.getpid()}/fd").is_dir():
        return None
    try:
        return os.open(folder, os.O_TMPFILE | os.O_RDWR, 0o600)
    except OSError as exc:
        if exc.errno in (errno.EOPNOTSUPP, errno.EISDIR, errno.EINVAL, errno.ENOENT):
            return None
        raise


def _name_unnamed(fd: int, target: Path) -> Path:
    """Give the unnamed file fd a temporary name beside target (to be renamed onto it)."""
    folder = os.open(target.parent, os.O_RDONLY | os.O_DIRECTORY)
    try:
        while True:
            name = f".{target.name}.{secrets.token_hex(4)}.tmp"
            try:
                os.link(f"/proc/self/fd/{fd}", name, dst_dir_fd=folder, follow_symlinks=True)
                return target.parent / name
            except FileExistsError:
                continue
    finally:
        os.close(folder)


def _check(done: subprocess.CompletedProcess, spec: LibrarySpec, cmd: list[str]) -> None:
    if done.returncode != 0 and os.strerror(errno.ENOSPC) in done.stderr:  # a full cache
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
    if done.returncode != 0:
        raise BuildError(f"compiling {spec.stem} failed: {first_error(done.stderr)} "
                         f"({' '.join(cmd)})\n{done.stderr.strip()}")


def first_error(text: str, limit: int = 300) -> str:
    """The compiler's first error line (else its first line), at most limit characters: what
    the one line a command prints must keep."""
    lines = [line.strip() for line in text.splitlines() if line.strip()]
    line = next((x for x in lines if "error" in x.lower()), lines[0] if lines else "no message")
    return line if len(line) <= limit else line[:limit - 3] + "..."


def _compile(spec: LibrarySpec, command: list[str], target: Path, group: int | None) -> None:
    """Compile spec into target, through an unnamed file where the system has one (a linker
    that cannot write there gets a named temporary file instead)."""
    inputs = [*map(str, spec.sources), "-lm"]
    fd = _unnamed_output(target.parent)
    if fd is not None:
        try:
            done = _run_compiler([*command, *spec.flags, "-o", f"/proc/{os.getpid()}/fd/{fd}", *inputs])
            if done.returncode == 0:
                tmp = _name_unnamed(fd, target)
                try:
                    _share(tmp, group)
                    os.replace(tmp, target)
                finally:
                    tmp.unlink(missing_ok=True)
                return
            if os.strerror(errno.ENOSPC) in done.stderr:
                _check(done, spec, done.args)
        finally:
            os.close(fd)
    fd, name = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=".tmp")
    os.close(fd)
    tmp = Path(name)
    cmd = [*command, *spec.flags, "-o", name, *inputs]
    try:
        _check(_run_compiler(cmd), spec, cmd)
        _share(tmp, group)
        os.replace(tmp, target)
    finally:
        tmp.unlink(missing_ok=True)


def ensure_library(spec: LibrarySpec) -> Path:
    """The absolute path of a valid compiled library for spec, compiling it if needed."""
    for source in spec.sources:
        if not source.is_file():
            raise BuildError(f"source {source} does not exist: run `make generate`")
    command = compiler_command()
    key = build_key(spec, command)
    directory, group = open_cache()
    stem = f"{spec.stem}-{key[:20]}"
    library = (directory / f"{stem}.so").resolve()
    manifest = directory / f"{stem}.json"
    with cache_io(library):
        for entry in (library, manifest):
            check_owner(entry, directory)
    if _is_valid(library, manifest, key):
        return library
    lock = directory / f"{stem}.lock"
    with cache_io(lock), locked(lock, group):
        if not _is_valid(library, manifest, key):
            with cache_io(library):
                _compile(spec, command, library, group)
            record = {"key": key, "sha256": _file_sha256(library), "stem": spec.stem,
                      "sources": [s.name for s in spec.sources], "flags": list(spec.flags)}
            try:
                with cache_io(manifest):
                    _write(directory, manifest.name, json.dumps(record, indent=1).encode(), group)
            except CacheError:
                library.unlink(missing_ok=True)  # never a library without its manifest
                raise
    return library
