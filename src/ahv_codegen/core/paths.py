"""Where the project's data folders are: generated/ (the committed C the runtime compiles),
templates/ (what derive renders) and derive/ (whose sources key the cached loops).

An installed package carries its own copies (package data, see pyproject.toml); a checkout, or
an editable install of one, uses the checkout's folders, which `make generate` writes.
"""

from __future__ import annotations

import atexit
import contextlib
from importlib import resources
from importlib.resources.abc import Traversable
from pathlib import Path

from ..derive.model_def import ModelDefinition
from ..derive.models import DEFAULT

PROJECT_ROOT = Path(__file__).resolve().parents[3]
"""The checkout this module lies in (meaningless in an installed package)."""

PACKAGE = __package__.split(".")[0]
"""The installed package (ahv_codegen), whose data folders these are."""

_held = contextlib.ExitStack()  # real paths of the package's data, for the process's lifetime
atexit.register(_held.close)


def _real_path(resource: Traversable) -> Path:
    """A path the compiler and jinja can open (extracted once if the package is not plain files)."""
    return _held.enter_context(resources.as_file(resource))


def data_folder(name: str) -> Path:
    """The installed package's copy of the folder `name` if it has one, else the checkout's."""
    packaged = resources.files(PACKAGE) / name
    return _real_path(packaged) if packaged.is_dir() else PROJECT_ROOT / name


GENERATED_DIR = data_folder("generated")
TEMPLATE_DIR = data_folder("templates")
DERIVE_DIR = _real_path(resources.files(f"{PACKAGE}.derive"))


def output_folder(root: Path, definition: ModelDefinition) -> Path:
    """Where a builtin model's generated files are under root (GENERATED_DIR, or the folder a
    generation writes): root itself for the default model, root/<name>/ for another. No CasADi."""
    return root if definition.name == DEFAULT else root / definition.name
