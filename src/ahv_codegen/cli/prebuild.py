"""`python -m ahv_codegen.prebuild`: compile every builtin model's committed C (its model and its
closed loop, generated/ and generated/<name>/) into the build cache.

`make generate` runs it after emission, so the first simulation does not pay for the compile.
"""

from __future__ import annotations

import sys
import time

from ..compiled.build import BuildError, LibrarySpec, ensure_library
from ..derive.loop_layout import DEFAULT_STRUCTURE
from ..derive.models import BUILTIN
from ..compiled.loop_library import loop_source
from ..compiled.model import model_library_spec


def library_specs() -> list[LibrarySpec]:
    """Each builtin model's library and, for a model the loop flies, its closed loop's."""
    from ..derive.models import load

    specs = []
    for name in BUILTIN:
        specs.append(model_library_spec(name))
        if load(name).loop is not None:
            source = loop_source(DEFAULT_STRUCTURE, name)
            specs.append(LibrarySpec(stem=source.stem, sources=(source,)))
    return specs


def main() -> int:
    start = time.perf_counter()
    try:
        for spec in library_specs():
            print(f"{spec.stem}: {ensure_library(spec)}")
    except (BuildError, OSError) as exc:  # no compiler, a full or foreign cache: one line
        print(f"error: {exc}", file=sys.stderr)
        return 1
    print(f"compiled in {time.perf_counter() - start:.2f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
