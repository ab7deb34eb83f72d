"""`python -m ahv_codegen.prebuild`: compile the committed generated/ C into the build cache.

`make generate` runs it after emission, so the first simulation does not pay for the compile.
"""

from __future__ import annotations

import sys
import time

from .build import ensure_library
from .model import model_library_spec


def main() -> int:
    start = time.perf_counter()
    for spec in (model_library_spec(),):
        print(f"{spec.stem}: {ensure_library(spec)}")
    print(f"compiled in {time.perf_counter() - start:.2f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
