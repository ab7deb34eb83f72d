"""`python -m ahv_codegen.fmu --out DIR`: build the FMUs and write them into DIR.

Everything is built in memory first; only then is DIR created and each FMU written under a
temporary name and renamed into place. Bad arguments: one line on stderr, exit code 2, nothing
written. A failing toolchain (no compiler, no FMI headers): one line, exit code 1.
"""

from __future__ import annotations

import sys
from pathlib import Path

from ..build import BuildError
from ..cli import OneLineParser
from .archive import write_fmu
from .plant_fmu import Fmu, plant_fmu

MODELS = ("default",)
FMI_VERSIONS = (2, 3)
PROG = "python -m ahv_codegen.fmu"


def _parser() -> OneLineParser:
    p = OneLineParser(prog=PROG, description="Export the AHV plant as an FMU (FMI 2.0: Model "
                      "Exchange and Co-Simulation in one FMU).")
    p.add_argument("--out", required=True, type=Path, help="directory to write the FMUs into")
    p.add_argument("--fmi", type=int, default=2, choices=FMI_VERSIONS, help="FMI version (default 2)")
    p.add_argument("--model", default="default", help="model to export (only 'default' exists)")
    return p


def _fail(code: int, message: str) -> int:
    print(f"{PROG}: error: {message}", file=sys.stderr)
    return code


def build_all(fmi: int) -> list[Fmu]:
    """Every FMU of one FMI version, in memory."""
    return [plant_fmu(fmi_version=fmi)]


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    if args.model not in MODELS:
        return _fail(2, f"--model: unknown model {args.model!r} (available: {', '.join(MODELS)})")
    if args.out.exists() and not args.out.is_dir():
        return _fail(2, f"--out: {args.out} exists and is not a directory")
    try:
        fmus = build_all(args.fmi)
    except ValueError as e:
        return _fail(2, f"--fmi {args.fmi}: {e}")
    except BuildError as e:
        return _fail(1, str(e).splitlines()[0])
    try:
        args.out.mkdir(parents=True, exist_ok=True)
        for fmu in fmus:
            write_fmu(args.out / f"{fmu.identifier}.fmu", fmu.files)
    except OSError as e:
        return _fail(2, f"--out: cannot write into {args.out}: {e.strerror or e}")
    for fmu in fmus:
        print(args.out / f"{fmu.identifier}.fmu")
    return 0
