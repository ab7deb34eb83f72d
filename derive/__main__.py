"""`python -m ahv_codegen.derive [--out DIR] [--check]`: regenerate, or check, generated/."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from .generate import differences, generated_files, write
from ..paths import GENERATED_DIR


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m ahv_codegen.derive",
                                     description="Derive the AHV model terms and emit C.")
    parser.add_argument("--out", type=Path, default=GENERATED_DIR,
                        help="output folder (default: generated/)")
    parser.add_argument("--check", action="store_true",
                        help="regenerate in memory and fail if --out differs")
    args = parser.parse_args(argv)
    start = time.perf_counter()
    files = generated_files()
    if args.check:
        diffs = differences(args.out, files)
        for diff in diffs:
            sys.stdout.write(diff)
        if diffs:
            print(f"generated/ is stale: {len(diffs)} file(s) differ; run `make generate`",
                  file=sys.stderr)
            return 1
        print(f"generated/ is up to date ({len(files)} files)")
        return 0
    write(args.out, files)
    print(f"wrote {len(files)} files to {args.out} in {time.perf_counter() - start:.2f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
