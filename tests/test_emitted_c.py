"""The emitted C: strict C99 and C++ compiles, ahv_-prefixed symbols, an example that agrees."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from ahv_codegen.model import load_model
from ahv_codegen.paths import GENERATED_DIR
from ahv_codegen.trim import trim

STRICT_C = ["gcc", "-std=c99", "-pedantic", "-Wall", "-Wextra", "-Werror", "-Wno-unused-parameter"]
STRICT_CXX = ["g++", "-x", "c++", "-Wall", "-Wextra", "-Werror", "-Wno-unused-parameter"]
C_SOURCES = sorted(p.name for p in GENERATED_DIR.glob("*.c"))


def run(cmd: list[str], cwd: Path) -> subprocess.CompletedProcess:
    done = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True)
    assert done.returncode == 0, f"{' '.join(cmd)} failed:\n{done.stderr}"
    return done


@pytest.mark.parametrize("source", C_SOURCES)
def test_compiles_as_strict_c99_with_its_header(source: str, tmp_path: Path) -> None:
    header = GENERATED_DIR / source.replace(".c", ".h")
    include = ["-include", str(header)] if header.exists() else []
    run([*STRICT_C, *include, "-c", str(GENERATED_DIR / source), "-o", str(tmp_path / "a.o")],
        tmp_path)


@pytest.mark.parametrize("source", C_SOURCES)
def test_compiles_as_cxx(source: str, tmp_path: Path) -> None:
    run([*STRICT_CXX, "-I", str(GENERATED_DIR), "-c", str(GENERATED_DIR / source),
         "-o", str(tmp_path / "a.o")], tmp_path)


def test_every_exported_symbol_is_prefixed(tmp_path: Path) -> None:
    run([*STRICT_C, "-c", str(GENERATED_DIR / "ahv_model.c"), "-o", str(tmp_path / "m.o")], tmp_path)
    symbols = run(["nm", "-g", "--defined-only", str(tmp_path / "m.o")], tmp_path).stdout.split("\n")
    names = [line.split()[-1] for line in symbols if line.strip()]
    assert "ahv_lie" in names and "ahv_dynamics" in names
    assert [n for n in names if not n.startswith("ahv_")] == []


def test_example_program_builds_from_generated_alone_and_agrees(tmp_path: Path) -> None:
    folder = tmp_path / "generated"
    shutil.copytree(GENERATED_DIR, folder, ignore=shutil.ignore_patterns("*.py", "__pycache__"))
    run(["make", "--no-print-directory", "ahv_example"], folder)
    out = run([str(folder / "ahv_example")], folder).stdout
    values = {line.split()[0]: np.array(line.split()[1:], dtype=float) for line in out.splitlines()}
    point = trim(4590.288, 33528.0)
    np.testing.assert_allclose(values["trim"], [point.alpha, point.eta, point.delta_e],
                               rtol=1e-12, atol=0)
    terms = load_model().lie(values["x"])
    np.testing.assert_allclose(values["f_v"], terms.f[0], rtol=1e-12, atol=0)
    np.testing.assert_allclose(values["f_h"], terms.f[1], rtol=1e-12, atol=0)
    np.testing.assert_allclose(values["B"], terms.B.ravel(), rtol=1e-12, atol=0)
