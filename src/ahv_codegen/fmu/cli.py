"""`python -m ahv_codegen.fmu --out DIR`: build the FMUs (and the SSP of both) into DIR.

Everything is built in memory first; only then is DIR created and each FMU written under a
temporary name and renamed into place. Bad arguments: one line on stderr, exit code 2, nothing
written. A failing toolchain (no compiler, no FMI headers): one line, exit code 1.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

from ..build import BuildError
from ..cli import OneLineParser
from .archive import write_fmu
from ..scenario import ScenarioError, load
from .controller_fmu import controller_fmu
from .package import Fmu
from .plant_fmu import plant_fmu
from .ssp import NAME as SSP_NAME
from .ssp import ssp_files

MODELS = ("default",)
FMI_VERSIONS = (2, 3)
PROG = "python -m ahv_codegen.fmu"


def _parser() -> OneLineParser:
    p = OneLineParser(prog=PROG, description="Export the AHV plant (FMI 2.0 Model Exchange and "
                      "Co-Simulation in one FMU) and the RBF-DSC controller (FMI 2.0 Co-Simulation) as FMUs.")
    p.add_argument("--out", required=True, type=Path, help="directory to write the FMUs into")
    p.add_argument("--fmi", type=int, default=2, choices=FMI_VERSIONS, help="FMI version (default 2)")
    p.add_argument("--model", default="default", help="model to export (only 'default' exists)")
    p.add_argument("--scenario", default="paper", help="scenario (builtin name or TOML file) whose "
                   "gains, widths and rates the controller's parameters start from (default: paper)")
    return p


def _fail(code: int, message: str) -> int:
    print(f"{PROG}: error: {message}", file=sys.stderr)
    return code


def build_all(fmi: int, scenario: dict[str, Any]) -> list[Fmu]:
    """Every FMU of one FMI version, in memory (the controller exists in FMI 2 only)."""
    fmus = [plant_fmu(fmi_version=fmi)]
    if fmi == 2:
        fmus.append(controller_fmu(scenario))
    return fmus


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    if args.model not in MODELS:
        return _fail(2, f"--model: unknown model {args.model!r} (available: {', '.join(MODELS)})")
    if args.out.exists() and not args.out.is_dir():
        return _fail(2, f"--out: {args.out} exists and is not a directory")
    try:
        s = load(args.scenario)
    except ScenarioError as e:
        return _fail(2, str(e) if str(e).startswith("--scenario") else f"--scenario: {e}")
    try:
        fmus = build_all(args.fmi, s)
    except ValueError as e:
        return _fail(2, f"--fmi {args.fmi}: {e}")
    except BuildError as e:
        return _fail(1, str(e).splitlines()[0])
    outputs = {f"{fmu.identifier}.fmu": fmu.files for fmu in fmus}
    if len(fmus) == 2:
        outputs[f"{SSP_NAME}.ssp"] = ssp_files(*fmus, step=s["dt"], stop_time=s["t_final"])
    try:
        args.out.mkdir(parents=True, exist_ok=True)
        for name, files in outputs.items():
            write_fmu(args.out / name, files)
    except OSError as e:
        return _fail(2, f"--out: cannot write into {args.out}: {e.strerror or e}")
    for name in outputs:
        print(args.out / name)
    return 0
