"""The build cache trusts only what this user wrote, or what a group shares on purpose: a library
another user planted is refused in one line and never loaded (its constructor never runs); a
generated source whose text is not the one recorded when it was generated is generated again
with one warning; a compile failure's line keeps the compiler's first error."""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from ahv_codegen.compiled.build import (BuildError, CacheError, LibrarySpec, build_key,
                                        compiler_command, ensure_library)
from ahv_codegen.core.paths import PROJECT_ROOT
from test_faults import (BUILD_TINY, OtherUser, cache, one_line, other_user,  # noqa: F401
                         shared, tiny_spec)

#: A library whose loading writes the marker file: what a planted library would run.
PLANTED_C = """
#include <stdio.h>
__attribute__((constructor)) static void planted(void) {{
  FILE *f = fopen("{marker}", "w");
  if (f) {{ fputs("ran", f); fclose(f); }}
}}
double ahv_tiny(double x) {{ return 3.0 * x; }}
"""


def plant(spec: LibrarySpec, folder: Path, marker: Path, owner: int, group: int) -> Path:
    """The library of spec's key in folder, built from PLANTED_C, with a manifest that matches
    it (its key, its sha256), both owned by owner: what the other user swapped in."""
    source = marker.parent / "planted.c"
    source.write_text(PLANTED_C.format(marker=marker))
    stem = f"{spec.stem}-{build_key(spec, compiler_command())[:20]}"
    library = folder / f"{stem}.so"
    subprocess.run([*compiler_command(), "-shared", "-fPIC", "-o", str(library), str(source)],
                   check=True)
    record = {"key": build_key(spec, compiler_command()), "stem": spec.stem,
              "sha256": hashlib.sha256(library.read_bytes()).hexdigest()}
    (folder / f"{stem}.json").write_text(json.dumps(record))
    for path in (library, folder / f"{stem}.json"):
        path.chmod(0o640)
        os.chown(path, owner, group)
    return library


def test_a_library_planted_in_another_users_cache_folder_is_refused(
        other_user: OtherUser, tmp_path: Path, cache: Path) -> None:
    """The issue's probe: the cache folder is the other user's (mode 0700), who swapped the
    library and fixed its manifest. It is refused at the folder, before anything is read."""
    spec, marker = tiny_spec(tmp_path), tmp_path / "marker"
    cache.mkdir(mode=0o700)
    plant(spec, cache, marker, other_user.uid, other_user.gid)
    os.chown(cache, other_user.uid, other_user.gid)
    with pytest.raises(CacheError) as info:
        ensure_library(spec)
    line = one_line(str(info.value))
    assert line.startswith(f"{cache}: owned by {other_user.name} (uid {other_user.uid}), not by "
                           "you"), line
    assert "set AHV_CODEGEN_CACHE" in line
    assert not marker.exists()


@pytest.mark.parametrize("what", ["library", "manifest"])
def test_an_entry_of_another_owner_in_our_own_cache_is_refused(
        other_user: OtherUser, tmp_path: Path, cache: Path, what: str) -> None:
    spec, marker = tiny_spec(tmp_path), tmp_path / "marker"
    ensure_library(spec)  # the folder is ours
    library = plant(spec, cache, marker, os.geteuid(), os.getegid())
    entry = library if what == "library" else library.with_suffix(".json")
    os.chown(entry, other_user.uid, other_user.gid)
    with pytest.raises(CacheError) as info:
        ensure_library(spec)
    assert one_line(str(info.value)).startswith(f"{entry}: owned by {other_user.name}")
    assert not marker.exists()


SIM_IN_CACHE = """
import sys
from ahv_codegen.cli.sim import main
sys.exit(main(["--t-final", "0.01", "--out", {out!r}, "--quiet"]))
"""


@pytest.mark.slow
def test_sim_refuses_a_planted_model_library_in_one_line_exit_1(other_user: OtherUser,
                                                                 tmp_path: Path) -> None:
    """The model library sim loads first, planted with a matching manifest in a cache folder
    of the other user: exit 1, one line, and the planted code never ran as this user."""
    from ahv_codegen.compiled.model import model_library_spec

    folder, marker = tmp_path / "cache", tmp_path / "marker"
    folder.mkdir(mode=0o700)
    plant(model_library_spec(), folder, marker, other_user.uid, other_user.gid)
    os.chown(folder, other_user.uid, other_user.gid)
    done = subprocess.run([sys.executable, "-c", SIM_IN_CACHE.format(out=str(tmp_path / "run"))],
                          env={**os.environ, "AHV_CODEGEN_CACHE": str(folder)}, cwd=PROJECT_ROOT,
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 1, done.stderr
    assert one_line(done.stderr).startswith(f"error: {folder}: owned by {other_user.name}")
    assert not marker.exists()
    assert not (tmp_path / "run").exists() or not any((tmp_path / "run").iterdir())


@pytest.mark.slow
@pytest.mark.parametrize("mode, library_mode, refused", [
    (0o2770, 0o640, False), (0o0770, 0o640, True), (0o2770, 0o660, True)],
    ids=["setgid", "not-setgid", "group-writable-library"])
def test_another_users_library_is_loaded_only_from_a_cache_shared_on_purpose(
        other_user: OtherUser, shared: Path, monkeypatch: pytest.MonkeyPatch, mode: int,
        library_mode: int, refused: bool) -> None:
    """Built by root into a folder of the other user's group: the other user loads it from a
    setgid folder; without setgid (the group is not kept on purpose), or a library any group
    member could rewrite in place, it is refused."""
    monkeypatch.setenv("AHV_CODEGEN_CACHE", str(shared))
    spec = tiny_spec(shared.parent)
    library = ensure_library(spec)
    library.chmod(library_mode)
    shared.chmod(mode)
    done = other_user.run(BUILD_TINY.format(source=str(spec.sources[0])), shared)
    if refused:
        assert done.returncode == 1
        line = one_line(done.stderr)
        owner = f"{library if library_mode != 0o640 else shared}: owned by "
        assert line.startswith(f"error: {owner}") and "not shared on purpose" in line, line
    else:
        assert done.returncode == 0 and done.stdout.strip() == str(library), done.stderr


# -- generated sources in the cache ----------------------------------------------------------


def _edit_one_constant(text: str) -> str:
    """The first C hex float literal with its last digit changed."""
    import re

    match = re.search(r"0x[0-9a-f]\.[0-9a-f]+p[-+]?\d+", text)
    assert match, "no hex constant in the source"
    literal = match.group(0)
    mantissa, exponent = literal.split("p")
    changed = mantissa[:-1] + ("1" if mantissa[-1] != "1" else "2") + "p" + exponent
    return text[:match.start()] + changed + text[match.end():]


@pytest.mark.parametrize("damage", ["constant", "garbage"])
def test_an_edited_generated_source_is_generated_again_with_one_warning(
        cache: Path, capsys: pytest.CaptureFixture, damage: str) -> None:
    from ahv_codegen.derive.loop_layout import Structure
    from ahv_codegen.compiled.sources import loop_source

    structure = Structure(log_rows=7)
    source = loop_source(structure)
    original = source.read_text()
    capsys.readouterr()
    source.write_text(_edit_one_constant(original) if damage == "constant"
                      else original + "\nthis is not C\n")
    assert loop_source(structure) == source
    assert source.read_text() == original
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"warning: {source.parent}: ") and \
        "generating it again" in err[0], err
    assert loop_source(structure) == source and capsys.readouterr().err == ""  # intact: quiet


def test_a_compile_failure_keeps_the_compilers_first_error(tmp_path: Path, cache: Path) -> None:
    spec = tiny_spec(tmp_path)
    spec.sources[0].write_text(spec.sources[0].read_text() + "this is not C\n")
    with pytest.raises(BuildError) as info:
        ensure_library(spec)
    first = str(info.value).splitlines()[0]
    assert first.startswith("compiling tiny failed: ") and f"{spec.sources[0]}:2:" in first, first
    assert "error" in first.split("(")[0], first
