"""Shared fixtures: the cruise trim, the compiled default model, a short paper scenario, and the
models the generic tests (test_models.py) run over.

The models are the builtin ones (derive/models BUILTIN), the tutorial model of
docs/extending.md (its one python block, written to a temporary folder and emitted with the
doc's own derive command) and every `--model-file PATH` given to pytest.
"""

from __future__ import annotations

import re
import shlex
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

from ahv_codegen.compiled.build import LibrarySpec, ensure_library
from ahv_codegen.derive.loop_layout import (net_inputs, net_names, run_layout, step_metrics,
                                            summary_fields)
from ahv_codegen.derive.model_def import ModelDefinition
from ahv_codegen.derive.models import BUILTIN, DEFAULT_MODEL, load
from ahv_codegen.compiled.model import CompiledModel, load_model
from ahv_codegen.compiled.sources import committed_folder
from ahv_codegen.core.paths import PROJECT_ROOT
from ahv_codegen.sim.trim import TrimPoint, trim

#: The default model's names and layouts, for the tests of the default loop.
NET_NAMES = net_names(DEFAULT_MODEL)
NET_INPUTS = net_inputs(DEFAULT_MODEL)
RUN_LAYOUT = run_layout(DEFAULT_MODEL)
STEP_METRICS = step_metrics(DEFAULT_MODEL)
SUMMARY_FIELDS = summary_fields(DEFAULT_MODEL)

TUTORIAL = PROJECT_ROOT / "docs" / "extending.md"
TUTORIAL_ID = "tutorial"


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption("--model-file", action="append", default=[], metavar="PATH",
                     help="also run tests/test_models.py on this model file")


def pytest_generate_tests(metafunc: pytest.Metafunc) -> None:
    """Parametrise `model_name` over every model, once per session each."""
    if "model_name" in metafunc.fixturenames:
        files = [str(Path(f).resolve()) for f in metafunc.config.getoption("model_file")]
        names = [*BUILTIN, TUTORIAL_ID, *files]
        metafunc.parametrize("model_name", names, scope="session",
                             ids=[Path(n).stem if n in files else n for n in names])


# the default model ----------------------------------------------------------------------------
@pytest.fixture(scope="session")
def compiled_model() -> CompiledModel:
    """The default model, compiled."""
    return load_model()


@pytest.fixture(scope="session")
def cruise(compiled_model: CompiledModel) -> TrimPoint:
    """The default model's trim at its operating point (the AHV: V0, h0 level flight)."""
    return trim(*DEFAULT_MODEL.operating_point, model=compiled_model)


# the tutorial ---------------------------------------------------------------------------------
def tutorial_blocks() -> list[tuple[str, str]]:
    """The fenced code blocks of docs/extending.md: (language, text)."""
    blocks, language, lines = [], None, []
    for line in TUTORIAL.read_text().splitlines(keepends=True):
        if line.startswith("```"):
            if language is None:
                language, lines = line[3:].strip(), []
            else:
                blocks.append((language, "".join(lines)))
                language = None
        elif language is not None:
            lines.append(line)
    return blocks


def tutorial_model_source() -> str:
    """The one python code block of docs/extending.md: the tutorial's model file."""
    blocks = [text for language, text in tutorial_blocks() if language == "python"]
    assert len(blocks) == 1, f"{TUTORIAL} must hold exactly one python block, has {len(blocks)}"
    return blocks[0]


ExampleOutput = tuple[dict[str, list[tuple[str, str]]], dict[str, list[str]]]


def example_output(text: str) -> ExampleOutput:
    """(names, values) of the example program's output: per key, the (name, unit) pairs of its
    comment line `# key: name [unit], ...` and the values of its line `key value...` (other
    lines, make's, are skipped)."""
    names, values = {}, {}
    for line in text.splitlines():
        if line.startswith("# "):
            key, _, rest = line[2:].partition(": ")
            names[key] = re.findall(r"(.+?) \[([^\]]*)\](?:, |$)", rest)
            assert ", ".join(f"{n} [{u}]" for n, u in names[key]) == rest, line
        elif line.split()[:1] and line.split()[0] in names:
            values[line.split()[0]] = line.split()[1:]
    return names, values


def tutorial_output() -> ExampleOutput:
    """The example program's output as docs/extending.md shows it (the block that starts with
    `# trim:`), read as example_output reads the program's."""
    for _, block in tutorial_blocks():
        if block.startswith("# trim: "):
            return example_output(block)
    raise AssertionError(f"{TUTORIAL} shows no output of the example program")


def tutorial_line(prefix: str) -> str:
    """The first line of docs/extending.md (code lines included) that starts with prefix."""
    for line in TUTORIAL.read_text().splitlines():
        if line.strip().startswith(prefix):
            return line.strip()
    raise AssertionError(f"{TUTORIAL} has no line starting with {prefix!r}")


def tutorial_argv(prefix: str) -> list[str]:
    """A command of the tutorial as argv; `python` is this interpreter."""
    argv = shlex.split(tutorial_line(prefix))
    return [sys.executable, *argv[1:]] if argv[0] == "python" else argv


def run(argv: list[str], cwd: Path) -> subprocess.CompletedProcess:
    done = subprocess.run(argv, cwd=cwd, capture_output=True, text=True)
    assert done.returncode == 0, f"{' '.join(argv)} failed:\n{done.stdout}\n{done.stderr}"
    return done


# the models of the generic tests --------------------------------------------------------------
@dataclass(frozen=True)
class ModelCase:
    """One model under test: its definition, a folder of its emitted files (a copy, free to
    build in) and the command that builds and runs its example program there."""

    name: str
    definition: ModelDefinition
    folder: Path
    model_file: Path | None  # None for a builtin model
    example_argv: tuple[str, ...]
    cwd: Path  # where example_argv runs

    @property
    def derive_argv(self) -> list[str]:
        """The derive command that emits this model (without --out)."""
        return [sys.executable, "-m", "ahv_codegen.derive", "--model",
                str(self.model_file or self.name)]


def _model_file_case(name: str, path: Path, root: Path) -> ModelCase:
    folder = root / "build" / path.stem
    run([sys.executable, "-m", "ahv_codegen.derive", "--model", str(path), "--out", str(folder)],
        root)
    return ModelCase(name, load(str(path)), folder, path, ("make", "-C", str(folder), "run"), root)


def _tutorial_case(root: Path) -> ModelCase:
    """The doc followed literally: its model file written out, its derive command run."""
    derive_argv = tutorial_argv("python -m ahv_codegen.derive --model")
    model_file = root / derive_argv[derive_argv.index("--model") + 1]
    model_file.write_text(tutorial_model_source())
    run(derive_argv, root)
    folder = root / derive_argv[derive_argv.index("--out") + 1]
    return ModelCase(TUTORIAL_ID, load(str(model_file)), folder, model_file,
                     tuple(tutorial_argv("make -C")), root)


@pytest.fixture(scope="session")
def case(model_name: str, tmp_path_factory: pytest.TempPathFactory) -> ModelCase:
    root = tmp_path_factory.mktemp(Path(model_name).stem)
    if model_name == TUTORIAL_ID:
        return _tutorial_case(root)
    if model_name not in BUILTIN:
        return _model_file_case(model_name, Path(model_name), root)
    definition = load(model_name)
    folder = root / definition.name
    shutil.copytree(committed_folder(definition), folder,
                    ignore=shutil.ignore_patterns("*.py", "__pycache__", *(n for n in BUILTIN)))
    return ModelCase(model_name, definition, folder, None, ("make", "-C", str(folder), "run"),
                     root)


@pytest.fixture(scope="session")
def compiled(case: ModelCase) -> CompiledModel:
    """The model compiled from the case's emitted prefix_model.c."""
    stem = f"{case.definition.prefix}_model"
    return CompiledModel(ensure_library(LibrarySpec(stem, sources=(case.folder / f"{stem}.c",))),
                         case.definition)


@pytest.fixture(scope="session")
def operating_trim(compiled: CompiledModel) -> TrimPoint:
    """The case's trim at its operating point."""
    return trim(*compiled.definition.operating_point, model=compiled)
