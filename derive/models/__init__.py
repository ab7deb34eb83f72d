"""The models the toolchain knows by name, and the loading of a model file given by path.

A model is one module that defines `MODEL`, a ModelDefinition (derive/model_def.py). The
builtin ones live in this folder; `load(name_or_path)` also takes the path of any such file.
"""

from __future__ import annotations

import functools
import hashlib
import importlib
import importlib.util
import sys
from pathlib import Path

from ..model_def import ModelDefinition, ModelDefinitionError

#: Builtin models by name; the first is the default (the seed's vehicle, emitted into generated/).
BUILTIN: tuple[str, ...] = ("ahv", "curved", "parker", "parker-design")
DEFAULT = BUILTIN[0]
#: The file each model given by path was loaded from (the builtins are not in it).
_FILES: dict[ModelDefinition, Path] = {}


class UnknownModelError(ModelDefinitionError):
    """Neither a builtin model's name nor a readable model file."""


def load(name_or_path: str = DEFAULT) -> ModelDefinition:
    """The model called name_or_path, or defined by the Python file at that path (one
    definition per file, however the path is written)."""
    path = Path(name_or_path)
    if path.suffix == ".py" and path.is_file():
        resolved = path.resolve()
        name = path.stem.replace("_", "-")
        builtin = resolved.parent == Path(__file__).parent and name in BUILTIN
        name_or_path = name if builtin else str(resolved)  # a builtin's path: the builtin
    return _load(str(name_or_path))


def module_name(name: str) -> str:
    """The module of a builtin model: its name with "-" written "_" (parker-design)."""
    return name.replace("-", "_")


@functools.lru_cache(maxsize=None)
def _load(name_or_path: str) -> ModelDefinition:
    path = Path(name_or_path)
    if name_or_path in BUILTIN:
        module = importlib.import_module(f"{__name__}.{module_name(name_or_path)}")
    else:
        if path.suffix != ".py" or not path.is_file():
            raise UnknownModelError(f"unknown model {name_or_path!r}: give one of "
                                    f"{', '.join(BUILTIN)} or the path of a model file (.py)")
        key = hashlib.sha256(str(path.resolve()).encode()).hexdigest()[:12]
        spec = importlib.util.spec_from_file_location(f"ahv_codegen_model_{key}", path)
        module = importlib.util.module_from_spec(spec)
        sys.modules[spec.name] = module  # dataclasses (and pickling) look the module up by name
        try:
            spec.loader.exec_module(module)
        except Exception as exc:  # a user's file: say which and why, in one line
            del sys.modules[spec.name]
            raise UnknownModelError(f"model file {path}: {type(exc).__name__}: {exc}") from None
    model = getattr(module, "MODEL", None)
    if not isinstance(model, ModelDefinition):
        raise UnknownModelError(f"model {name_or_path!r} defines no MODEL (a ModelDefinition)")
    if name_or_path not in BUILTIN:
        _FILES.setdefault(model, path)
    return model


DEFAULT_MODEL = load(DEFAULT)


def model_file(definition: ModelDefinition) -> Path | None:
    """The file a model given by path was loaded from; None for a builtin model."""
    return None if is_builtin(definition) else _FILES.get(definition)


def regenerate_command(definition: ModelDefinition, out: Path | str = "<this folder>") -> str:
    """The command, in backquotes, that emits a model's files again: `make generate` for a
    builtin model, derive with the file's name and out for one given by path."""
    path = model_file(definition)
    if path is None:
        return "`make generate`"
    return f"`python -m ahv_codegen.derive --model {path.name} --out {out}`"


def is_builtin(definition: ModelDefinition) -> bool:
    """definition is a builtin model's (given by name or by its file's path)."""
    return definition.name in BUILTIN and load(definition.name) is definition
