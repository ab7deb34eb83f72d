"""The build cache: keyed by what goes in, rebuilt when invalid, safe under concurrent builders."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from ahv_codegen.compiled.build import (BASE_FLAGS, TUNING_FLAGS, BuildError, LibrarySpec, default_flags,
                               ensure_library)
from ahv_codegen.core.paths import GENERATED_DIR

WRAPPER = """#!/bin/sh
# a compiler that logs each real compile (not --version or the -### listing), to count them
case " $* " in *" --version "*|*" -### "*) ;; *) echo compile >> "{log}" ;; esac
exec gcc "$@"
"""


@pytest.fixture()
def cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    folder = tmp_path / "cache"
    monkeypatch.setenv("AHV_CODEGEN_CACHE", str(folder))
    return folder


@pytest.fixture()
def counting_cc(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    log = tmp_path / "compiles.log"
    script = tmp_path / "cc.sh"
    script.write_text(WRAPPER.format(log=log))
    script.chmod(0o755)
    monkeypatch.setenv("CC", str(script))
    return log


def model_copy(tmp_path: Path) -> LibrarySpec:
    source = tmp_path / "ahv_model.c"
    source.write_bytes((GENERATED_DIR / "ahv_model.c").read_bytes())
    return LibrarySpec(stem="ahv_model", sources=(source,))


def compiles(log: Path) -> int:
    return len(log.read_text().splitlines()) if log.exists() else 0


def test_a_changed_source_triggers_a_rebuild(cache: Path, counting_cc: Path, tmp_path: Path) -> None:
    spec = model_copy(tmp_path)
    first = ensure_library(spec)
    assert ensure_library(spec) == first and compiles(counting_cc) == 1
    spec.sources[0].write_text(spec.sources[0].read_text() + "\n/* changed */\n")
    second = ensure_library(spec)
    assert second != first and compiles(counting_cc) == 2


def test_a_changed_flag_is_a_different_key(cache: Path, tmp_path: Path) -> None:
    spec = model_copy(tmp_path)
    other = LibrarySpec(spec.stem, spec.sources, (*spec.flags, "-DAHV_TEST_FLAG"))
    assert ensure_library(spec) != ensure_library(other)


@pytest.mark.parametrize("damage", ["truncate", "garbage", "delete manifest"])
def test_a_damaged_cached_library_is_rebuilt_not_loaded(cache: Path, counting_cc: Path,
                                                         tmp_path: Path, damage: str) -> None:
    spec = model_copy(tmp_path)
    library = ensure_library(spec)
    good = library.read_bytes()
    if damage == "truncate":
        library.write_bytes(good[: len(good) // 2])
    elif damage == "garbage":
        library.write_bytes(b"\x7fELF" + os.urandom(len(good)))
    else:
        library.with_suffix(".json").unlink()
    assert ensure_library(spec) == library and compiles(counting_cc) == 2
    load = f"import casadi; f = casadi.external('ahv_lie', {str(library)!r}); print(f.n_out())"
    done = subprocess.run([sys.executable, "-c", load], capture_output=True, text=True)
    assert done.stdout.strip() == "4", done.stderr


def test_concurrent_builders_of_one_key_all_succeed_with_one_compile(
        cache: Path, counting_cc: Path, tmp_path: Path) -> None:
    spec = model_copy(tmp_path)
    program = textwrap.dedent(f"""
        from pathlib import Path
        import casadi
        from ahv_codegen.compiled.build import LibrarySpec, ensure_library
        lib = ensure_library(LibrarySpec('ahv_model', (Path({str(spec.sources[0])!r}),)))
        print(casadi.external('ahv_dynamics', str(lib)).n_in())
    """)
    workers = [subprocess.Popen([sys.executable, "-c", program], stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True) for _ in range(4)]
    results = [w.communicate(timeout=120) for w in workers]
    assert [w.returncode for w in workers] == [0] * 4, results
    assert [out.strip() for out, _ in results] == ["3"] * 4
    assert compiles(counting_cc) == 1
    leftovers = [p.name for p in cache.iterdir() if p.name.endswith(".tmp")]
    assert leftovers == []


def test_cache_files_are_private(cache: Path, tmp_path: Path) -> None:
    library = ensure_library(model_copy(tmp_path))
    for path in (library, library.with_suffix(".json"), library.with_suffix(".lock")):
        assert path.stat().st_mode & 0o077 == 0, path


def test_cache_files_follow_a_group_shared_folder(cache: Path, tmp_path: Path) -> None:
    """A group-writable cache folder (chmod 2770): its group reads the files (and may take the
    lock), nobody else."""
    cache.mkdir()
    cache.chmod(0o2770)
    library = ensure_library(model_copy(tmp_path))
    for suffix, mode in ((".so", 0o640), (".json", 0o640), (".lock", 0o660)):
        path = library.with_suffix(suffix)
        assert path.stat().st_mode & 0o777 == mode, path
        assert path.stat().st_gid == cache.stat().st_gid, path


@pytest.mark.parametrize("mode", [0o1777, 0o777])
def test_a_cache_folder_every_user_can_write_is_refused(cache: Path, tmp_path: Path,
                                                        mode: int) -> None:
    """Anyone could plant a library there (with a matching manifest) that would be loaded."""
    cache.mkdir()
    cache.chmod(mode)
    with pytest.raises(BuildError) as info:
        ensure_library(model_copy(tmp_path))
    message = str(info.value)
    assert "\n" not in message and message.startswith(f"{cache}: writable by every user")
    assert "set AHV_CODEGEN_CACHE" in message and "chmod 2770" in message
    assert list(cache.iterdir()) == []


def test_a_missing_compiler_is_a_clear_error(cache: Path, tmp_path: Path,
                                            monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("CC", str(tmp_path / "no-such-cc"))
    with pytest.raises(BuildError, match="not found: install one or set CC"):
        ensure_library(model_copy(tmp_path))


def test_a_failed_compile_carries_the_compiler_message(cache: Path, tmp_path: Path) -> None:
    source = tmp_path / "broken.c"
    source.write_text("int ahv_broken(void) { return undefined_name; }\n")
    with pytest.raises(BuildError, match="undefined_name") as info:
        ensure_library(LibrarySpec(stem="broken", sources=(source,)))
    assert "compiling broken failed" in str(info.value)
    assert [p.name for p in cache.iterdir() if p.suffix in (".so", ".tmp")] == []


def test_tuning_flags_the_compiler_refuses_are_left_out(tmp_path: Path,
                                                         monkeypatch: pytest.MonkeyPatch) -> None:
    """A compiler without -march=native or -mprefer-vector-width (another target, an old
    compiler) still gets the portable flags; one that takes both gets both, after -O3."""
    picky, lenient = tmp_path / "picky-cc.sh", tmp_path / "lenient-cc.sh"
    refused = "|".join(f'*" {flag} "*' for flag in TUNING_FLAGS)
    picky.write_text(f'#!/bin/sh\ncase " $* " in {refused}) echo "error: unsupported option" >&2; '
                     'exit 1 ;; esac\nexec gcc "$@"\n')
    lenient.write_text('#!/bin/sh\ncase " $* " in *" -### "*) exit 0 ;; esac\nexec gcc "$@"\n')
    for script in (picky, lenient):
        script.chmod(0o755)
    monkeypatch.setenv("CC", str(picky))
    assert default_flags() == BASE_FLAGS
    monkeypatch.setenv("CC", str(lenient))
    assert default_flags() == (BASE_FLAGS[0], *TUNING_FLAGS, *BASE_FLAGS[1:])
