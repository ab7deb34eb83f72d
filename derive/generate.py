"""The files of generated/: computed in memory, then written atomically or compared.

`generated_files` is the whole emission: a mapping from file name to text, a pure function of
the model table, the templates and the CasADi version, so two runs give the same bytes.
"""

from __future__ import annotations

import difflib
from pathlib import Path

from ..atomic import write_atomic
from .c_emit import casadi_source
from .loop_emit import closed_loop_files
from .loop_layout import DEFAULT_STRUCTURE, Structure
from .model_table import DEFAULT_TABLE, ModelTable
from .python_emit import MATH_NAMES, python_function
from .render import render
from .terms import derive, model_functions
from .trim_settings import TRIM_SETTINGS

MODEL_BASENAME = "ahv_model"


def generated_files(table: ModelTable = DEFAULT_TABLE) -> dict[str, str]:
    """Every file of generated/, by name."""
    digest = table.digest()
    derivation = derive(table)
    functions = model_functions(derivation)
    source = casadi_source(MODEL_BASENAME, functions)
    common = dict(source="derive/ (model table, Lie derivatives) and templates/", table_digest=digest)
    files = {
        f"{MODEL_BASENAME}.c": render("c_source.c.j2", language="c", body=source.body, **common),
        f"{MODEL_BASENAME}.h": render(
            "c_header.h.j2", language="c", header_name=f"{MODEL_BASENAME}.h",
            summary="the AHV model and its exact feedback-linearisation terms",
            functions=functions, notes=(), layouts=(), guard="AHV_MODEL_H",
            declarations=source.declarations, extra_declarations="", **common),
        "ahv_example.c": render(
            "ahv_example.c.j2", language="c", V0=repr(table.V0), h0=repr(table.h0),
            trim_guess=[repr(v) for v in TRIM_SETTINGS.guess],
            trim_max_iter=TRIM_SETTINGS.max_iter, trim_step_tol=repr(TRIM_SETTINGS.step_tol), **common),
        "Makefile": render("Makefile.j2", language="make", **common),
        f"{MODEL_BASENAME}_py.py": render(
            "ahv_model_py.py.j2", language="python", math_names=MATH_NAMES,
            functions=[python_function(f.function) for f in functions], **common),
    }
    files.update(closed_loop_files(derivation, DEFAULT_STRUCTURE, common))
    return files


def structure_files(structure: Structure, table: ModelTable = DEFAULT_TABLE) -> dict[str, str]:
    """The closed-loop and controller files of one (non-default) structure."""
    common = dict(source="derive/ (on demand, for this structure) and templates/",
                  table_digest=table.digest())
    return closed_loop_files(derive(table), structure, common)


def write(out_dir: Path, files: dict[str, str]) -> list[Path]:
    """Write files into out_dir, each through a temporary file renamed into place."""
    written = []
    for name, text in sorted(files.items()):
        path = out_dir / name
        path.parent.mkdir(parents=True, exist_ok=True)
        write_atomic(path, text.encode())
        written.append(path)
    return written


def differences(out_dir: Path, files: dict[str, str]) -> list[str]:
    """Unified diffs between what generation gives and what out_dir holds (empty: identical)."""
    diffs = []
    for name, text in sorted(files.items()):
        path = out_dir / name
        current = path.read_text() if path.exists() else ""
        if current != text:
            diff = difflib.unified_diff(current.splitlines(True), text.splitlines(True),
                                        f"{path} (committed)", f"{name} (regenerated)", n=2)
            diffs.append("".join(list(diff)[:60]))
    return diffs
