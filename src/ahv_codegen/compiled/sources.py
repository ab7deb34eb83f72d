"""The one answer to "where is this emitted code, and is it committed or generated?".

A builtin model's model and its closed loop of the default structure are committed (generated/
for the default model, generated/<name>/ for another). Everything else (another structure: other
centre counts, delays, noise, the estimator, more log rows; a model file given by path; the
lane-batched rollout) is derived and emitted on demand into the build cache, under the sha256 of
everything that decides its text (structure, the model's name and constants, derive/ and
templates/ sources, a model file's text, CasADi version), and reused from there. Only then is
the symbolic side imported: a committed source is found without CasADi or SX.
"""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path
from typing import Callable

from ..core.atomic import write_atomic
from ..core.paths import DERIVE_DIR, GENERATED_DIR, TEMPLATE_DIR, output_folder
from ..derive.loop_layout import DEFAULT_STRUCTURE, Structure, loop_names
from ..derive.model_def import ModelDefinition
from ..derive.models import BUILTIN, DEFAULT
from ..derive.models import load as load_definition
from .build import cache_dir, cache_io, check_owner, locked, make_cache_dir


def is_committed(name: str) -> bool:
    """Whether model name (a builtin name, or a path) is a builtin model, whose code is committed."""
    definition = load_definition(name)
    return definition.name in BUILTIN and load_definition(definition.name) is definition


def committed_folder(definition: ModelDefinition) -> Path:
    """The committed generated folder of a builtin model (no CasADi)."""
    return output_folder(GENERATED_DIR, definition)


def generation_key(structure: Structure, model_name: str = DEFAULT) -> str:
    """The sha256 of everything that decides the text of model_name's loop for structure."""
    import casadi as ca

    model = load_definition(model_name)
    digest = hashlib.sha256()
    digest.update(structure.digest().encode() + model.table_digest().encode())
    digest.update(b"\0model\0" + model.name.encode())
    for name in (model_name, structure.plant):  # a model file outside derive/: its own text
        if name and name not in BUILTIN:
            digest.update(b"\0" + Path(name).read_bytes())
    digest.update(ca.__version__.encode())
    for folder, pattern in ((DERIVE_DIR, "**/*.py"), (TEMPLATE_DIR, "**/*.j2")):  # models/
        for path in sorted(folder.glob(pattern)):
            name = path.relative_to(folder).as_posix()
            if folder == TEMPLATE_DIR and name.startswith(("fmu/", "embedded/")):  # never in a loop's C
                continue
            digest.update(name.encode() + b"\0" + path.read_bytes())
    return digest.hexdigest()


def generated_source(key: str, name: str, emit: Callable[[Path], None]) -> Path:
    """folder/name in the cache's generated/<key>, written by emit(folder) under a lock unless
    it is there with the text recorded when it was generated (a folder shared like the cache:
    another user of a group-shared cache reads what one user generated). Text that differs
    from its record (edited, damaged) is generated again, with one warning line."""
    folder, group = make_cache_dir("generated", key)
    source = folder / name
    with cache_io(folder):
        for entry in (source, folder / RECORD):
            check_owner(entry, cache_dir())
        if source.exists() and recorded_intact(folder):
            return source
        with locked(folder / ".lock", group):
            intact = recorded_intact(folder)
            if not (source.exists() and intact):
                if intact is False:
                    print(f"warning: {folder}: a generated source is not the text recorded when "
                          "it was generated (edited or damaged): generating it again",
                          file=sys.stderr)
                emit(folder)
                record_generated(folder)
    return source


#: A generated folder's record: the sha256 of each file's text, written after them.
RECORD = "sha256.json"


def record_generated(folder: Path) -> None:
    """Record the sha256 of every file of folder (not the hidden lock, not the record)."""
    digests = {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir())
               if p.is_file() and not p.name.startswith(".") and p.name != RECORD}
    write_atomic(folder / RECORD, (json.dumps(digests, indent=1) + "\n").encode())


def recorded_intact(folder: Path) -> bool | None:
    """Whether every file folder's record lists has its recorded text; None: no record (a
    folder an earlier version generated, regenerated without a warning)."""
    try:
        record = json.loads((folder / RECORD).read_text())
    except FileNotFoundError:
        return None
    except ValueError:
        return False
    if not isinstance(record, dict) or not record:
        return False
    for name, digest in record.items():
        path = folder / str(name)
        if "/" in str(name) or not path.is_file():
            return False
        if hashlib.sha256(path.read_bytes()).hexdigest() != digest:
            return False
    return True


def model_source(name: str = DEFAULT) -> Path:
    """prefix_model.c of a model: committed for a builtin one; for a model file, emitted on
    demand into the build cache under the hash of the file and of the toolchain's sources."""
    definition = load_definition(name)
    stem = f"{definition.prefix}_model"
    if is_committed(name):  # by name or path
        return committed_folder(definition) / f"{stem}.c"
    key = hashlib.sha256(generation_key(DEFAULT_STRUCTURE).encode() + Path(name).read_bytes())

    def emit(folder: Path) -> None:
        from ..derive.generate import model_files, write  # symbolic side, on demand

        write(folder, model_files(definition))

    return generated_source(key.hexdigest()[:20], f"{stem}.c", emit)


def emitted_folder(name: str = DEFAULT) -> Path:
    """The folder of a model's emitted files (its .c, .h and Python print): the committed one
    for a builtin model (without importing CasADi), the build cache's for a model file."""
    if name in BUILTIN:
        return committed_folder(load_definition(name))
    return model_source(name).parent


def loop_source(structure: Structure, model_name: str = DEFAULT) -> Path:
    """The C source of model_name's closed loop for structure: committed for a builtin model's
    default structure, else generated (with its header and the controller's) into the cache."""
    model = load_definition(model_name)
    basename = loop_names(model).closed_loop
    if structure == DEFAULT_STRUCTURE and model_name in BUILTIN:
        return committed_folder(model) / f"{basename}.c"

    def emit(folder: Path) -> None:
        from ..derive.generate import structure_files, write  # symbolic side, on demand

        write(folder, structure_files(structure, model))

    return generated_source(generation_key(structure, model_name)[:20], f"{basename}.c", emit)


def loop_files(structure: Structure, model_name: str, basename: str) -> dict[str, bytes]:
    """basename.c and basename.h of model_name's loop code for structure (the closed loop's or
    the controller's), from where loop_source finds them."""
    folder = loop_source(structure, model_name).parent
    return {n: (folder / n).read_bytes() for n in (f"{basename}.c", f"{basename}.h")}


def batch_key(structure: Structure, lanes: int, model_name: str = DEFAULT) -> str:
    digest = hashlib.sha256(b"lane-batched rollout\0")
    digest.update(generation_key(structure, model_name).encode() + b"\0" + str(lanes).encode())
    return digest.hexdigest()


def batch_source(structure: Structure, lanes: int, model_name: str = DEFAULT) -> Path:
    """The C source of model_name's batched rollout, generated into the cache if it is not
    there."""
    def emit(folder: Path) -> None:
        from ..derive.batch_emit import batch_source as text  # symbolic side, on demand

        source = text(structure, lanes, model)
        write_atomic(folder / f"{basename}.c", source.encode())

    model = load_definition(model_name)
    basename, key = loop_names(model).batch, batch_key(structure, lanes, model_name)
    return generated_source("batch-" + key[:20], f"{basename}.c", emit)
