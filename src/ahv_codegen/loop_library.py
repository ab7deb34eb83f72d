"""The compiled closed loop for a Structure: committed for the default, generated on demand else.

A non-default structure (other centre counts, more log rows) is derived and emitted into the
build cache under the sha256 of everything that decides its text (structure, model table,
derive/ and templates/ sources, CasADi version), then compiled like any other library. Only
then is the symbolic side imported: the default path never builds an SX expression.
"""

from __future__ import annotations

import fcntl
import functools
import hashlib
import os
from dataclasses import dataclass
from pathlib import Path

import casadi as ca

from .build import LibrarySpec, cache_dir, ensure_library
from .derive.loop_layout import DEFAULT_STRUCTURE, Structure
from .derive.model_table import DEFAULT_TABLE
from .paths import GENERATED_DIR, PROJECT_ROOT

BASENAME = "ahv_closed_loop"
LOOP_FUNCTIONS = ("ahv_cl_step", "ahv_cl_log", "ahv_cl_init", "ahv_cl_rollout")


def generation_key(structure: Structure) -> str:
    digest = hashlib.sha256()
    digest.update(structure.digest().encode() + DEFAULT_TABLE.digest().encode())
    digest.update(ca.__version__.encode())
    for folder, pattern in (("derive", "*.py"), ("templates", "*.j2")):
        for path in sorted((PROJECT_ROOT / folder).glob(pattern)):
            digest.update(path.name.encode() + b"\0" + path.read_bytes())
    return digest.hexdigest()


def loop_source(structure: Structure) -> Path:
    """The C source of the closed loop for structure, generating it if needed."""
    if structure == DEFAULT_STRUCTURE:
        return GENERATED_DIR / f"{BASENAME}.c"
    folder = cache_dir() / "generated" / generation_key(structure)[:20]
    source = folder / f"{BASENAME}.c"
    if source.exists():
        return source
    folder.mkdir(mode=0o700, parents=True, exist_ok=True)
    lock_fd = os.open(folder / ".lock", os.O_CREAT | os.O_RDWR, 0o600)
    try:
        fcntl.flock(lock_fd, fcntl.LOCK_EX)
        if not source.exists():
            from .derive.generate import structure_files, write  # symbolic side, on demand only

            write(folder, structure_files(structure))
    finally:
        os.close(lock_fd)
    return source


@dataclass(frozen=True)
class CompiledLoop:
    """casadi.external handles on one compiled closed loop."""

    structure: Structure
    library: Path
    step: ca.Function
    log: ca.Function
    init: ca.Function
    rollout: ca.Function


@functools.lru_cache(maxsize=16)
def load_loop(structure: Structure = DEFAULT_STRUCTURE) -> CompiledLoop:
    library = ensure_library(LibrarySpec(stem=BASENAME, sources=(loop_source(structure),)))
    handles = {name: ca.external(name, str(library)) for name in LOOP_FUNCTIONS}
    return CompiledLoop(structure, library, handles["ahv_cl_step"], handles["ahv_cl_log"],
                        handles["ahv_cl_init"], handles["ahv_cl_rollout"])
