"""`python -m ahv_codegen.prebuild`: compile the committed generated/ C into the build cache.

`make generate` runs it after emission, so the first simulation does not pay for the compile.
"""

from __future__ import annotations

import sys
import time

from .build import BuildError, ensure_library
from .model import model_library_spec


def main() -> int:
    start = time.perf_counter()
    try:
        for spec in (model_library_spec(),):
            print(f"{spec.stem}: {ensure_library(spec)}")
    except (BuildError, OSError) as exc:  # no compiler, a full or foreign cache: one line
        print(f"error: {exc}", file=sys.stderr)
        return 1
    print(f"compiled in {time.perf_counter() - start:.2f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
