"""What `ahv derive [--model NAME|FILE] [--out DIR] [--check]` does: regenerate, or check.

Without --model: every builtin model, the default into generated/ and the others into
generated/<name>/. With --model: that model alone (a model file given by path needs --out).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

from ..core.atomic import check_writable
from ..core.paths import GENERATED_DIR, output_folder
from .generate import differences, generated_files, write
from .model_def import ModelDefinitionError
from .models import BUILTIN, is_builtin, load, regenerate_command


def _targets(model: str | None, out: Path | None) -> list[tuple[Path, dict[str, str]]]:
    """(folder, files) of every model asked for, derived in memory (nothing is written yet)."""
    folders = []
    for definition in [load(name) for name in (BUILTIN if model is None else (model,))]:
        if out is not None and model is not None:
            folder = out
        elif is_builtin(definition):
            folder = output_folder(out or GENERATED_DIR, definition)
        else:
            raise ModelDefinitionError(f"model file {model}: give --out DIR (generated/ holds "
                                       "the builtin models only)")
        folders.append((folder, definition))
    return [(folder, generated_files(definition)) for folder, definition in folders]


def generate_or_check(model: str | None, out: Path | None, check: bool = False) -> int:
    """Write every asked model's files (0), or with check compare them with the folder (0 up
    to date, 1 stale: the differences on stdout)."""
    start = time.perf_counter()
    targets = _targets(model, out)
    if check:
        stale = 0
        for folder, files in targets:
            diffs = differences(folder, files)
            for diff in diffs:
                sys.stdout.write(diff)
            stale += len(diffs)
        n = sum(len(files) for _, files in targets)
        elsewhere = out is not None and model is not None  # the folder _targets compared
        where = str(out) if elsewhere else "generated/"
        if stale:
            command = "`make generate`"
            if elsewhere:
                definition = load(model)
                command = (f"`python -m ahv_codegen.derive --model {definition.name} --out {out}`"
                           if is_builtin(definition) else regenerate_command(definition, out))
            print(f"{where} is stale: {stale} file(s) differ; run {command}", file=sys.stderr)
            return 1
        print(f"{where} is up to date ({n} files)")
        return 0
    for folder, _ in targets:  # every folder usable before the first file is written
        check_writable(folder)
    for folder, files in targets:
        write(folder, files)
        print(f"wrote {len(files)} files to {folder}")
    print(f"done in {time.perf_counter() - start:.2f} s")
    return 0

