"""`python -m ahv_codegen.fmu --out DIR`: build the FMUs (and the SSP of both) into DIR.

Everything is built in memory first; only then is DIR created and each FMU written under a
temporary name and renamed into place. Bad arguments: one line on stderr, exit code 2, nothing
written. A failing toolchain (no compiler, no FMI headers): one line, exit code 1.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any, Callable

from ..build import BuildError
from ..derive.model_def import ModelDefinitionError
from ..derive.models import BUILTIN, DEFAULT
from ..derive.models import load as load_model_definition
from ..cli import OneLineParser
from .archive import write_archives
from ..scenario import ScenarioError, load
from .closed_loop_fmu import closed_loop_fmu
from .controller_fmu import controller_fmu
from .package import Fmu
from .plant_fmu import plant_fmu
from .ssp import NAME as SSP_NAME
from .ssp import ssp_files

FMI_VERSIONS = (2, 3)
PROG = "python -m ahv_codegen.fmu"


def _parser() -> OneLineParser:
    p = OneLineParser(prog=PROG, description="Export the AHV plant (Model Exchange and Co-Simulation "
                      "in one FMU), the RBF-DSC controller and the closed loop (Co-Simulation) as FMUs.")
    p.add_argument("--out", required=True, type=Path, help="directory to write the FMUs into")
    p.add_argument("--fmi", type=int, default=2, choices=FMI_VERSIONS, help="FMI version (default 2)")
    p.add_argument("--model", default=DEFAULT, help=f"model to export: a builtin one "
                   f"({', '.join(BUILTIN)}) or the path of a model file (default: {DEFAULT})")
    p.add_argument("--fmus", nargs="+", choices=list(BUILDERS), default=list(BUILDERS),
                   help="which FMUs to build (default: all; plant and controller in FMI 2 also give the SSP)")
    p.add_argument("--scenario", default="paper", help="scenario (builtin name or TOML file) whose "
                   "gains, widths and rates the controller's parameters start from (default: paper)")
    return p


def _fail(code: int, message: str) -> int:
    print(f"{PROG}: error: {message}", file=sys.stderr)
    return code


BUILDERS: dict[str, Callable[[int, dict[str, Any]], Fmu]] = {
    "plant": lambda fmi, s: plant_fmu(s["model"], fmi_version=fmi),
    "controller": lambda fmi, s: controller_fmu(s, fmi),
    "closed_loop": lambda fmi, s: closed_loop_fmu(s, fmi),
}


def build_all(fmi: int, scenario: dict[str, Any], which: list[str]) -> dict[str, Fmu]:
    """The chosen FMUs of one FMI version, in memory."""
    return {name: BUILDERS[name](fmi, scenario) for name in which}


def main(argv: list[str] | None = None) -> int:
    try:
        return _main(argv)
    except KeyboardInterrupt:  # the FMUs are written together at the end: nothing is half-written
        return _fail(130, "interrupted: nothing written")


def _main(argv: list[str] | None) -> int:
    args = _parser().parse_args(argv)
    try:
        load_model_definition(args.model)
    except ModelDefinitionError as e:
        return _fail(2, f"--model: {e}")
    if args.out.exists() and not args.out.is_dir():
        return _fail(2, f"--out: {args.out} exists and is not a directory")
    try:
        s = load(args.scenario)
    except ScenarioError as e:
        return _fail(2, str(e) if str(e).startswith("--scenario") else f"--scenario: {e}")
    s = {**s, "model": args.model}
    if args.model != DEFAULT and set(args.fmus) - {"plant"}:
        return _fail(2, f"--model {args.model}: the controller and closed-loop FMUs are built for "
                        f"the default model only; pass --fmus plant")
    try:
        fmus = build_all(args.fmi, s, args.fmus)
    except ScenarioError as e:
        return _fail(2, str(e))
    except ValueError as e:
        return _fail(2, f"--fmi {args.fmi}: {e}")
    except BuildError as e:
        return _fail(1, str(e).splitlines()[0])
    outputs = {f"{fmu.identifier}.fmu": fmu.files for fmu in fmus.values()}
    if "plant" in fmus and "controller" in fmus and args.fmi == 2:  # SSP of FMI 2 FMUs (libcosim)
        outputs[f"{SSP_NAME}.ssp"] = ssp_files(fmus["plant"], fmus["controller"], step=s["dt"], stop_time=s["t_final"])
    try:
        args.out.mkdir(parents=True, exist_ok=True)
        written = write_archives(args.out, outputs)
    except OSError as e:
        return _fail(2, f"--out: cannot write into {args.out}: {e.strerror or e}")
    for path in written:
        print(path)
    return 0
