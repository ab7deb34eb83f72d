"""Faults on the way out: a full disk, another user's cache files, a stale temporary file, a
signal during a compile. Each is one line naming the path and what to do (exit 1), or a clean
recovery, and leaves nothing half-written."""

from __future__ import annotations

import contextlib
import fcntl
import math
import os
import pwd
import secrets
import shutil
import signal
import subprocess
import sys
import sysconfig
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from ahv_codegen.compiled.build import (STALE_SECONDS, CacheError, LibrarySpec, build_key,
                               compiler_command, ensure_library)
from ahv_codegen.core.paths import PROJECT_ROOT
from ahv_codegen.cli.sim import main

TINY_C = "double ahv_tiny(double x) { return 2.0 * x; }\n"


def tiny_spec(folder: Path) -> LibrarySpec:
    source = folder / "tiny.c"
    source.write_text(TINY_C)
    source.chmod(0o644)
    return LibrarySpec(stem="tiny", sources=(source,))


@pytest.fixture()
def cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    folder = tmp_path / "cache"
    monkeypatch.setenv("AHV_CODEGEN_CACHE", str(folder))
    return folder


@contextlib.contextmanager
def small_disk(where: Path, size: int) -> Iterator[Path]:
    """A tmpfs of size bytes mounted on where (root only; else the test is skipped)."""
    if os.geteuid() != 0 or not shutil.which("mount"):
        pytest.skip("a small disk needs root and mount(8) to mount a tmpfs")
    where.mkdir()
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(where)],
                          capture_output=True, text=True)
    if done.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {done.stderr.strip()}")
    try:
        yield where
    finally:
        subprocess.run(["umount", "-l", str(where)], capture_output=True)


def one_line(text: str) -> str:
    lines = text.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in text, text
    return lines[0]


# -- a full disk ----------------------------------------------------------------------------------


def test_a_full_disk_under_out_is_one_line_exit_1_and_leaves_nothing(tmp_path: Path,
                                                                       capsys) -> None:
    """The folder can be created (check_writable passes) but not filled: a 2 s run's time
    series does not fit in 64 KiB."""
    with small_disk(tmp_path / "disk", 64 * 1024) as disk:
        out = disk / "run"
        assert main(["--t-final", "2", "--out", str(out), "--quiet"]) == 1
        line = one_line(capsys.readouterr().err)
        assert line.startswith(f"error: {out}/") and "No space left on device" in line, line
        assert "choose another --out" in line
        assert list(out.iterdir()) == []  # no output, no temporary file


def test_a_cache_with_room_for_the_library_but_not_its_manifest(tmp_path: Path,
                                                               cache: Path,
                                                               monkeypatch) -> None:
    spec = tiny_spec(tmp_path)
    size = ensure_library(spec).stat().st_size  # the same library, into a roomy cache first
    pages = math.ceil(size / os.sysconf("SC_PAGE_SIZE")) * os.sysconf("SC_PAGE_SIZE")
    with small_disk(tmp_path / "disk", pages) as disk:
        full = disk / "cache"
        monkeypatch.setenv("AHV_CODEGEN_CACHE", str(full))
        with pytest.raises(CacheError) as info:
            ensure_library(spec)
        line = one_line(str(info.value))
        assert line.startswith(f"{full}/tiny-") and ".json: No space left on device" in line
        assert "set AHV_CODEGEN_CACHE" in line
        # nothing half-written: no library without its manifest, no temporary file
        assert [p.suffix for p in full.iterdir()] == [".lock"]
        subprocess.run(["mount", "-o", f"remount,size={16 * pages}", str(disk)], check=True)
        library = ensure_library(spec)  # room again: built, with its manifest
        assert library.parent == full and library.with_suffix(".json").exists()


def test_a_cache_with_no_room_for_the_library_is_one_line(tmp_path: Path, cache: Path,
                                                          monkeypatch) -> None:
    """The linker meets the full disk: not a compile error with the compiler's text."""
    with small_disk(tmp_path / "disk", 2 * os.sysconf("SC_PAGE_SIZE")) as disk:
        monkeypatch.setenv("AHV_CODEGEN_CACHE", str(disk / "cache"))
        with pytest.raises(CacheError) as info:
            ensure_library(tiny_spec(tmp_path))
        line = one_line(str(info.value))
        assert ".so: No space left on device; free space" in line, line
        assert [p.suffix for p in (disk / "cache").iterdir()] == [".lock"]


# -- stale temporary files ------------------------------------------------------------------------


def test_stale_temporary_files_are_swept_unless_recent_or_locked(tmp_path: Path,
                                                                cache: Path) -> None:
    spec = tiny_spec(tmp_path)
    library = ensure_library(spec)
    old = time.time() - 2 * STALE_SECONDS
    stale = cache / ".tiny-00000000000000000000.so.k1l2m3.tmp"    # a killed builder's
    recent = cache / ".tiny-00000000000000000000.json.n4o5p6.tmp"  # maybe a live writer's
    busy = cache / ".tiny-11111111111111111111.so.q7r8s9.tmp"      # its key is being built
    for path in (stale, recent, busy):
        path.write_bytes(b"\x7fELF" + bytes(1000))
    for path in (stale, busy):
        os.utime(path, (old, old))
    holder = os.open(cache / "tiny-11111111111111111111.lock", os.O_RDONLY | os.O_CREAT, 0o600)
    try:
        fcntl.flock(holder, fcntl.LOCK_EX)
        assert ensure_library(spec) == library  # a warm cache sweeps too
    finally:
        os.close(holder)
    assert not stale.exists() and recent.exists() and busy.exists()


# -- a signal during a compile --------------------------------------------------------------------

SLOW_CC = """#!/bin/sh
# answers the flag probes; a real compile records its pid and hangs (a long compile)
case " $* " in *" --version "*|*" -### "*) exec gcc "$@" ;; esac
echo $$ > "{pidfile}"
exec sleep 60
"""


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


@contextlib.contextmanager
def slow_compile(tmp_path: Path, args: list[str]) -> Iterator[tuple[subprocess.Popen, int, Path]]:
    """Python with args, its cache in tmp_path and a compiler that hangs: the process, the
    compiler's pid once it compiles, the cache folder; both ended on the way out."""
    pidfile, cc, cache_folder = tmp_path / "cc.pid", tmp_path / "cc.sh", tmp_path / "cache"
    cc.write_text(SLOW_CC.format(pidfile=pidfile))
    cc.chmod(0o755)
    env = {**os.environ, "AHV_CODEGEN_CACHE": str(cache_folder), "CC": str(cc)}
    proc = subprocess.Popen([sys.executable, *args], env=env, cwd=PROJECT_ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    pid = None
    try:
        deadline = time.time() + 90
        while not (pidfile.exists() and pidfile.read_text().strip()) and time.time() < deadline:
            assert proc.poll() is None, proc.communicate()
            time.sleep(0.05)
        pid = int(pidfile.read_text())  # mid-compile
        yield proc, pid, cache_folder
    finally:
        if proc.poll() is None:
            proc.kill()
        if pid is not None and _alive(pid):
            os.kill(pid, signal.SIGKILL)


def _gone(pid: int, seconds: float = 5.0) -> bool:
    deadline = time.time() + seconds
    while _alive(pid) and time.time() < deadline:
        time.sleep(0.05)
    return not _alive(pid)


def test_sigterm_to_report_ends_its_compiler_and_leaves_no_temporary_file(tmp_path: Path) -> None:
    args = ["-m", "ahv_codegen.report", "--out", str(tmp_path / "report"), "--quiet"]
    with slow_compile(tmp_path, args) as (proc, pid, cache_folder):
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=30)
        assert proc.returncode == 143, err
        assert "Traceback" not in err
        assert _gone(pid), "the compiler outlived report"
        assert [p.name for p in cache_folder.iterdir() if p.name.endswith(".tmp")] == []


BUILD_IN_CACHE = """
from pathlib import Path
from ahv_codegen.compiled.build import LibrarySpec, ensure_library
ensure_library(LibrarySpec("tiny", (Path({source!r}),)))
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux's")
def test_a_sigkilled_builder_takes_its_compiler_along_and_leaves_no_file(tmp_path: Path) -> None:
    """SIGKILL runs no handler: the compiler must die of its own accord with its parent, and
    what it was writing must not stay in the cache under any name."""
    source = tiny_spec(tmp_path).sources[0]
    with slow_compile(tmp_path, ["-c", BUILD_IN_CACHE.format(source=str(source))]) as (
            proc, pid, cache_folder):
        proc.kill()
        proc.communicate(timeout=30)
        assert _gone(pid), "the compiler outlived its SIGKILLed parent"
        assert sorted(p.name for p in cache_folder.iterdir()
                      if not p.name.endswith(".lock")) == []


# -- a cache shared between two users -------------------------------------------------------------


class OtherUser:
    """A throwaway account and a Python it can run that imports this project."""

    def __init__(self, name: str, python: str) -> None:
        entry = pwd.getpwnam(name)
        self.name, self.uid, self.gid, self.python = name, entry.pw_uid, entry.pw_gid, python

    def command(self, *args: str) -> list[str]:
        return ["setpriv", f"--reuid={self.uid}", f"--regid={self.gid}", "--clear-groups", *args]

    def run(self, program: str, cache_folder: Path) -> subprocess.CompletedProcess:
        prelude = f"import site; site.addsitedir({sysconfig.get_paths()['purelib']!r})\n"
        env = {"PATH": os.environ.get("PATH", "/usr/bin:/bin"), "HOME": str(cache_folder.parent),
               "AHV_CODEGEN_CACHE": str(cache_folder),
               **{k: v for k, v in os.environ.items() if k in ("PYTHONPATH", "CC")}}
        return subprocess.run(self.command(self.python, "-c", prelude + program), env=env,
                              capture_output=True, text=True, timeout=120)


@pytest.fixture(scope="module")
def other_user() -> Iterator[OtherUser]:
    if os.geteuid() != 0:
        pytest.skip("a second user needs root to create it")
    if not (shutil.which("useradd") and shutil.which("userdel") and shutil.which("setpriv")):
        pytest.skip("a second user needs useradd, userdel and setpriv")
    name = f"ahvt{secrets.token_hex(3)}"
    done = subprocess.run(["useradd", "--system", "--no-create-home", "--user-group", "--shell",
                           "/usr/sbin/nologin", name], capture_output=True, text=True)
    if done.returncode != 0:
        pytest.skip(f"cannot create a second user: {done.stderr.strip()}")
    try:
        probe = f"import sys; print(sys.version_info[:2] == {tuple(sys.version_info[:2])})"
        for python in (sys.executable, "/usr/bin/python3"):
            user = OtherUser(name, python)
            ran = subprocess.run(user.command(python, "-c", probe), capture_output=True, text=True)
            if ran.stdout.strip() == "True":
                yield user
                return
        pytest.skip("no Python of this version that a second user may run")
    finally:
        subprocess.run(["userdel", name], capture_output=True)


@pytest.fixture()
def shared(other_user: OtherUser) -> Iterator[Path]:
    """A folder both users can reach (tmp_path is root's alone), holding a cache folder of the
    other user's group, group-writable with setgid (chmod 2770)."""
    base = Path(tempfile.mkdtemp(prefix="ahv-two-users-"))
    try:
        base.chmod(0o755)
        folder = base / "cache"
        folder.mkdir()
        os.chown(folder, 0, other_user.gid)
        folder.chmod(0o2770)
        yield folder
    finally:
        shutil.rmtree(base)


BUILD_TINY = """
import sys
from pathlib import Path
from ahv_codegen.compiled.build import BuildError, LibrarySpec, ensure_library
try:
    print(ensure_library(LibrarySpec("tiny", (Path({source!r}),))))
except BuildError as exc:
    sys.exit(f"error: {{exc}}")
"""


@pytest.mark.slow
def test_a_group_shared_cache_serves_a_second_user_without_a_compile(
        other_user: OtherUser, shared: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("AHV_CODEGEN_CACHE", str(shared))
    spec = tiny_spec(shared.parent)
    library = ensure_library(spec)
    for suffix, mode in ((".so", 0o640), (".json", 0o640), (".lock", 0o660)):
        path = library.with_suffix(suffix)
        assert (path.stat().st_mode & 0o777, path.stat().st_gid) == (mode, other_user.gid), path
    built = library.stat().st_mtime_ns
    done = other_user.run(BUILD_TINY.format(source=str(spec.sources[0])), shared)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == str(library) and library.stat().st_mtime_ns == built


@pytest.mark.slow
@pytest.mark.parametrize("mode, expected", [(0o2770, "{lock}: Permission denied"),
                                            (0o1777, "writable by every user")],
                         ids=["group-shared", "world-writable"])
def test_another_users_private_lock_is_one_line(other_user: OtherUser, shared: Path,
                                                mode: int, expected: str) -> None:
    """A lock that another user made owner-only (as this code did before it followed the folder),
    in a group-shared folder; or a folder every user can write (refused before any lock)."""
    shared.chmod(mode)
    spec = tiny_spec(shared.parent)
    lock = shared / f"tiny-{build_key(spec, compiler_command())[:20]}.lock"
    os.close(os.open(lock, os.O_CREAT | os.O_RDWR, 0o600))
    os.chmod(lock, 0o600)
    done = other_user.run(BUILD_TINY.format(source=str(spec.sources[0])), shared)
    assert done.returncode == 1
    line = one_line(done.stderr)
    assert line.startswith("error: ") and expected.format(lock=lock) in line, line
    assert "set AHV_CODEGEN_CACHE" in line


LOAD_SOURCE = """
import sys
from ahv_codegen.compiled.build import BuildError
from ahv_codegen.derive.loop_layout import Structure
from ahv_codegen.compiled.sources import loop_source
try:
    print(loop_source(Structure(log_rows=7)).read_text(), end="")
except BuildError as exc:
    sys.exit(f"error: {exc}")
"""


@pytest.mark.slow
@pytest.mark.parametrize("private", [False, True], ids=["shared", "private"])
def test_a_structure_generated_by_one_user_is_run_by_another(
        other_user: OtherUser, shared: Path, monkeypatch: pytest.MonkeyPatch,
        private: bool) -> None:
    """Generated by root into the group-shared cache, the other user reads it; a folder made
    owner-only (as this code did before) is one line naming it."""
    from ahv_codegen.derive import generate
    from ahv_codegen.derive.loop_layout import Structure
    from ahv_codegen.compiled.sources import loop_source

    text = "/* the first user's structure */\n"
    monkeypatch.setenv("AHV_CODEGEN_CACHE", str(shared))
    monkeypatch.setattr(generate, "structure_files", lambda structure, model=None: {"ahv_closed_loop.c": text})
    source = loop_source(Structure(log_rows=7))
    if private:
        source.parent.chmod(0o700)
    done = other_user.run(LOAD_SOURCE, shared)
    if private:
        assert done.returncode == 1
        line = one_line(done.stderr)
        assert line.startswith(f"error: {source.parent}: Permission denied"), line
    else:
        assert done.returncode == 0 and done.stdout == text, done.stderr
