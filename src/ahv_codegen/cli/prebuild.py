"""`ahv prebuild`: compile every builtin model's committed C (its model and its closed loop) into
the build cache, so the first simulation does not pay for the compile (`make generate` runs it;
exit codes: ahv_codegen.cli)."""

from __future__ import annotations

import argparse
import time

from ..compiled.build import ensure_library
from ..compiled.prebuild import library_specs
from . import entry
from .app import command_parser


def parser() -> argparse.ArgumentParser:
    return command_parser("prebuild", "Compile every builtin model's committed C (generated/ and "
                                      "generated/<name>/: its model and its closed loop) into the "
                                      "build cache ($AHV_CODEGEN_CACHE).")


def run(args: argparse.Namespace) -> int:
    start = time.perf_counter()
    for spec in library_specs():
        print(f"{spec.stem}: {ensure_library(spec)}")
    print(f"compiled in {time.perf_counter() - start:.2f} s")
    return 0


main = entry("prebuild")
