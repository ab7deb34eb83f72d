"""`python -m ahv_codegen.fmu --out DIR [--model NAME|FILE]`: build a model's FMUs (and the SSP
of plant and controller) into DIR.

--model sets the scenario's model (its lists and operating point); a model without a loop, or a
model file (the scenario's model key names builtin models only), has its plant FMU alone.

Everything is built in memory first; only then is DIR created and each FMU written under a
temporary name and renamed into place. Bad arguments: one line on stderr, exit code 2, nothing
written. A failing toolchain (no compiler, no FMI headers): one line, exit code 1.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any, Callable

from ..derive.model_def import ModelDefinition, ModelDefinitionError
from ..derive.models import BUILTIN, DEFAULT
from ..derive.models import load as load_model_definition
from .app import OneLineParser
from ..core.errors import AhvError, InputError, report
from ..fmu.archive import write_archives
from ..core.scenario import ScenarioError, load
from ..fmu.closed_loop_fmu import closed_loop_fmu
from ..fmu.controller_fmu import controller_fmu
from ..fmu.package import Fmu
from ..fmu.plant_fmu import plant_fmu
from ..fmu.ssp import ssp_files, ssp_name

FMI_VERSIONS = (2, 3)
PROG = "python -m ahv_codegen.fmu"


def _parser() -> OneLineParser:
    p = OneLineParser(prog=PROG, description="Export a model's plant (Model Exchange and Co-Simulation "
                      "in one FMU), its RBF-DSC controller and closed loop (Co-Simulation) as FMUs.")
    p.add_argument("--out", required=True, type=Path, help="directory to write the FMUs into")
    p.add_argument("--fmi", type=int, default=2, choices=FMI_VERSIONS, help="FMI version (default 2)")
    p.add_argument("--model", help=f"model to export: a builtin one ({', '.join(BUILTIN)}) or the "
                   f"path of a model file (default: the scenario's, {DEFAULT}); a model without a "
                   "loop, or a model file, has its plant FMU only")
    p.add_argument("--fmus", nargs="+", choices=list(BUILDERS),
                   help="which FMUs to build (default: all the model has; plant and controller in "
                        "FMI 2 also give the SSP)")
    p.add_argument("--scenario", default="paper", help="scenario (builtin name or TOML file) whose "
                   "gains, widths and rates the controller's parameters start from (default: paper)")
    return p


def _fail(code: int, message: str) -> int:
    print(f"{PROG}: error: {message}", file=sys.stderr)
    return code


#: Each FMU from (FMI version, resolved scenario, model name or file); the loop's FMUs fly the
#: scenario's model, which names the same builtin model.
BUILDERS: dict[str, Callable[[int, dict[str, Any], str], Fmu]] = {
    "plant": lambda fmi, s, model: plant_fmu(model, fmi_version=fmi),
    "controller": lambda fmi, s, model: controller_fmu(s, fmi),
    "closed_loop": lambda fmi, s, model: closed_loop_fmu(s, fmi),
}
#: The FMUs that need the closed loop (a builtin model with a LoopSpec).
LOOP_FMUS = ("controller", "closed_loop")


def build_all(fmi: int, scenario: dict[str, Any], which: list[str], model: str) -> dict[str, Fmu]:
    """The chosen FMUs of one FMI version, in memory."""
    return {name: BUILDERS[name](fmi, scenario, model) for name in which}


def main(argv: list[str] | None = None) -> int:
    try:
        return _main(argv)
    except KeyboardInterrupt:  # the FMUs are written together at the end: nothing is half-written
        return _fail(130, "interrupted: nothing written")


def _loop_refusal(model: ModelDefinition, name: str, asked: list[str]) -> str | None:
    """Why the asked FMUs cannot be built for model (None: they can)."""
    loop = [f for f in asked if f in LOOP_FMUS]
    if not loop:
        return None
    if model.loop is None:
        return (f"--fmus {' '.join(loop)}: model {model.name!r} has no closed loop (no LoopSpec); "
                "only its plant FMU exists")
    if name not in BUILTIN:
        return (f"--fmus {' '.join(loop)}: the closed loop flies builtin models only "
                f"({', '.join(BUILTIN)}); a model file gives its plant FMU")
    return None


def _chosen(args: Any) -> tuple[dict[str, Any], ModelDefinition, dict[str, Fmu]]:
    """The resolved scenario, the model's definition and the asked FMUs, built in memory."""
    try:
        if args.out.exists() and not args.out.is_dir():
            raise InputError(f"--out: {args.out} exists and is not a directory")
    except OSError as e:  # a path one may not look at, or too long a name
        raise InputError(f"--out: cannot use {args.out}: {e.strerror or e}") from None
    try:
        named = load_model_definition(args.model) if args.model else None
    except ModelDefinitionError as e:
        raise InputError(f"--model: {e}") from None
    try:  # a builtin --model is the scenario's model: its lists, its operating point
        s = load(args.scenario, {"model": args.model} if args.model in BUILTIN else None)
    except ScenarioError as e:
        raise InputError(str(e) if str(e).startswith("--scenario") else f"--scenario: {e}") from None
    name = args.model or s["model"]
    model = named or load_model_definition(name)
    which = args.fmus or (["plant"] if _loop_refusal(model, name, list(BUILDERS)) else list(BUILDERS))
    refusal = _loop_refusal(model, name, which)
    if refusal:
        raise InputError(refusal)
    return s, model, build_all(args.fmi, s, which, name)


def _main(argv: list[str] | None) -> int:
    args = _parser().parse_args(argv)
    try:
        s, model, fmus = _chosen(args)
    except AhvError as e:  # bad input (2), a failing toolchain (1): one line, nothing written
        return report(e, PROG)
    outputs = {f"{fmu.identifier}.fmu": fmu.files for fmu in fmus.values()}
    if "plant" in fmus and "controller" in fmus and args.fmi == 2:  # SSP of FMI 2 FMUs (libcosim)
        outputs[f"{ssp_name(model)}.ssp"] = ssp_files(ssp_name(model), fmus["plant"], fmus["controller"],
                                                      step=s["dt"], stop_time=s["t_final"])
    try:
        args.out.mkdir(parents=True, exist_ok=True)
        written = write_archives(args.out, outputs)
    except OSError as e:
        return _fail(2, f"--out: cannot write into {args.out}: {e.strerror or e}")
    for path in written:
        print(path)
    return 0
