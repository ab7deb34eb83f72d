"""`python -m ahv_codegen.derive [--model NAME|FILE] [--out DIR] [--check]`: regenerate, or check.

Without --model: every builtin model, the default into generated/ and the others into
generated/<name>/. With --model: that model alone (a model file given by path needs --out).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from ..core.atomic import check_writable
from ..core.errors import AhvError, report
from ..core.paths import GENERATED_DIR, output_folder
from .generate import differences, generated_files, write
from .model_def import ModelDefinitionError
from .models import BUILTIN, is_builtin, load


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


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m ahv_codegen.derive",
                                     description="Derive a model's exact terms and emit C.")
    parser.add_argument("--model", help=f"a builtin model ({', '.join(BUILTIN)}) or the path of "
                                        "a model file; default: every builtin model")
    parser.add_argument("--out", type=Path, default=None,
                        help="output folder (default: generated/, generated/<name>/ for a "
                             "non-default builtin model)")
    parser.add_argument("--check", action="store_true",
                        help="regenerate in memory and fail if the output folder differs")
    args = parser.parse_args(argv)
    try:
        return _run(args)
    except AhvError as exc:  # a wrong model file, an unusable --out, a failed write
        return report(exc, parser.prog)
    except OSError as exc:  # e.g. a file of the folder compared that cannot be read: one line
        print(f"{parser.prog}: error: {exc}", file=sys.stderr)
        return 1


def _run(args: argparse.Namespace) -> int:
    start = time.perf_counter()
    targets = _targets(args.model, args.out)
    if args.check:
        stale = 0
        for folder, files in targets:
            diffs = differences(folder, files)
            for diff in diffs:
                sys.stdout.write(diff)
            stale += len(diffs)
        n = sum(len(files) for _, files in targets)
        if stale:
            print(f"generated/ is stale: {stale} file(s) differ; run `make generate`",
                  file=sys.stderr)
            return 1
        print(f"generated/ is up to date ({n} files)")
        return 0
    for folder, _ in targets:  # every folder usable before the first file is written
        check_writable(folder)
    for folder, files in targets:
        write(folder, files)
        print(f"wrote {len(files)} files to {folder}")
    print(f"done in {time.perf_counter() - start:.2f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
