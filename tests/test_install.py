"""`pip install .` (not editable) into a fresh venv works from the installed package alone.

The checkout is copied, installed from the copy, and the copy deleted; everything then runs with
`python -I` (no cwd, no PYTHONPATH on sys.path) from an empty folder, so a template, a generated
source or a module read through the checkout's path fails here.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

from ahv_codegen.compiled.build import CACHE_ENV
from ahv_codegen.core.paths import GENERATED_DIR, PROJECT_ROOT, TEMPLATE_DIR

pytestmark = pytest.mark.slow

#: What a copy of the checkout leaves out: environments, history, outputs, build products.
NOT_SOURCES = shutil.ignore_patterns(".venv", ".git", "results", "build", "dist", "out", "site",
                                     "*.egg-info", "__pycache__", ".pytest_cache", ".ci-cache")


@dataclass(frozen=True)
class Installed:
    """A fresh venv with the package installed, and an empty folder to run it from."""

    python: Path
    cwd: Path
    env: dict[str, str]

    def run(self, *args: str, timeout: float = 300) -> subprocess.CompletedProcess:
        done = subprocess.run([str(self.python), "-I", *args], cwd=self.cwd, env=self.env,
                              capture_output=True, text=True, timeout=timeout)
        assert done.returncode == 0, f"{args}: {done.stderr}"
        return done


def sources(folder: Path) -> set[str]:
    """The committed kind of files under folder (templates, C, Makefiles, Python prints)."""
    return {str(p.relative_to(folder)) for p in folder.rglob("*") if p.is_file()
            and (p.suffix in (".j2", ".c", ".h", ".py") or p.name == "Makefile")}


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> Installed:
    tmp = tmp_path_factory.mktemp("install")
    source = tmp / "checkout"
    shutil.copytree(PROJECT_ROOT, source, ignore=NOT_SOURCES)
    env = {k: v for k, v in os.environ.items()
           if k not in ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV", CACHE_ENV)}
    env[CACHE_ENV] = str(tmp / "cache")  # never the user's build cache
    subprocess.run([sys.executable, "-m", "venv", str(tmp / "venv")], check=True, timeout=120)
    python = tmp / "venv" / "bin" / "python"
    done = subprocess.run([str(python), "-m", "pip", "install", "--quiet", str(source)], env=env,
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    shutil.rmtree(source)  # from here on nothing can be read from a source tree
    cwd = tmp / "elsewhere"
    cwd.mkdir()
    return Installed(python, cwd, env)


def test_the_package_data_is_found_inside_the_installed_package(installed: Installed) -> None:
    done = installed.run("-c", "import json, ahv_codegen, ahv_codegen.core.paths as p; print(json.dumps("
                               "[str(x) for x in (ahv_codegen.__file__, p.GENERATED_DIR, "
                               "p.TEMPLATE_DIR, p.DERIVE_DIR)]))")
    package, generated, templates, derive = (Path(p) for p in json.loads(done.stdout))
    assert package.is_relative_to(installed.python.parent.parent), package
    for folder in (generated, templates, derive):
        assert folder.is_relative_to(package.parent) and folder.is_dir(), folder
    assert sources(templates) == sources(TEMPLATE_DIR)  # fmu/ too
    assert sources(generated) == sources(GENERATED_DIR)  # every builtin model's folder
    check = installed.run("-m", "ahv_codegen.derive", "--check")  # and they agree
    assert "up to date" in check.stdout


def test_the_sim_runs_a_scenario_from_the_installed_package(installed: Installed) -> None:
    scenario = installed.cwd / "short.toml"
    scenario.write_text('name = "short"\nt_final = 2.0\n')
    done = installed.run("-m", "ahv_codegen.sim", "--scenario", str(scenario), "--out", "short")
    assert "RMS error, whole run" in done.stdout
    metrics = json.loads((installed.cwd / "short" / "metrics.json").read_text())
    assert metrics["t_final"] == 2.0 and metrics["diverged"] is False
    built = list(Path(installed.env[CACHE_ENV]).rglob("*.so"))
    assert built, "the sim compiled nothing into the test's cache"


def test_derive_emits_a_model_that_compiles_from_the_installed_package(installed: Installed) -> None:
    out = installed.cwd / "curved"
    installed.run("-m", "ahv_codegen.derive", "--model", "curved", "--out", str(out))
    packaged = installed.run("-c", "import ahv_codegen.core.paths as p; print(p.GENERATED_DIR)")
    shipped = Path(packaged.stdout.strip()) / "curved"
    names = sources(out)
    assert names == sources(shipped)
    for name in names:
        assert (out / name).read_bytes() == (shipped / name).read_bytes(), name
    make = subprocess.run(["make", "-C", str(out), "run"], capture_output=True, text=True,
                          timeout=300)
    assert make.returncode == 0, make.stderr
    assert make.stdout.strip()
