"""`ahv fmu --out DIR [--model NAME|FILE]`: build a model's FMUs (and the SSP of plant and
controller) into DIR (exit codes: ahv_codegen.cli).

--model sets the scenario's model (its lists, operating point and base scenario), a builtin
name or a model file; a model without a loop has its plant FMU alone.
Everything is built in memory first; only then is DIR created and each FMU written under a
temporary name and renamed into place: an --out one cannot make or write is 2, a disk that
fills up while they are written 1.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from ..core.atomic import check_writable
from ..core.errors import InputError
from ..core.scenario import ScenarioError, load
from ..derive.model_def import ModelDefinition, ModelDefinitionError
from ..derive.models import BUILTIN, DEFAULT
from ..derive.models import load as load_model_definition
from ..fmu.archive import write_archives
from ..fmu.builders import BUILDERS, FMI_VERSIONS, build_all, loop_refusal
from ..fmu.package import Fmu
from ..fmu.ssp import ssp_files, ssp_name
from . import entry
from .app import command_parser

INTERRUPTED = "nothing written"


def parser() -> argparse.ArgumentParser:
    p = command_parser("fmu", "Export a model's plant (Model Exchange and Co-Simulation in one "
                              "FMU), its RBF-DSC controller and closed loop (Co-Simulation) as "
                              "FMUs.")
    p.add_argument("--out", required=True, type=Path, help="directory to write the FMUs into")
    p.add_argument("--fmi", type=int, default=2, choices=FMI_VERSIONS, help="FMI version (default 2)")
    p.add_argument("--model", help=f"model to export: a builtin one ({', '.join(BUILTIN)}) or the "
                   f"path of a model file (default: the scenario's, {DEFAULT}); a model without a "
                   "loop has its plant FMU only")
    p.add_argument("--fmus", nargs="+", choices=list(BUILDERS),
                   help="which FMUs to build (default: all the model has; plant and controller in "
                        "FMI 2 also give the SSP)")
    p.add_argument("--scenario", default="paper", help="scenario (builtin name or TOML file) whose "
                   "gains, widths and rates the controller's parameters start from (default: paper)")
    return p


def chosen(args: Any) -> tuple[dict[str, Any], ModelDefinition, dict[str, Fmu]]:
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
    flown = named is not None and named.loop is not None
    try:  # a --model with a loop is the scenario's model: its lists, its operating point
        s = load(args.scenario, {"model": args.model} if flown else None)
    except ScenarioError as e:
        raise InputError(str(e) if str(e).startswith("--scenario") else f"--scenario: {e}") from None
    name = args.model or s["model"]
    model = named or load_model_definition(name)
    which = args.fmus or (["plant"] if loop_refusal(model, list(BUILDERS)) else list(BUILDERS))
    refusal = loop_refusal(model, which)
    if refusal:
        raise InputError(refusal)
    return s, model, build_all(args.fmi, s, which, name)


def run(args: argparse.Namespace) -> int:
    s, model, fmus = chosen(args)
    outputs = {f"{fmu.identifier}.fmu": fmu.files for fmu in fmus.values()}
    if "plant" in fmus and "controller" in fmus and args.fmi == 2:  # SSP of FMI 2 FMUs (libcosim)
        outputs[f"{ssp_name(model)}.ssp"] = ssp_files(ssp_name(model), fmus["plant"], fmus["controller"],
                                                      step=s["dt"], stop_time=s["t_final"])
    check_writable(args.out)  # a folder one cannot make or write into: 2, nothing written
    written = write_archives(args.out, outputs)  # a full disk: a WriteError, 1 like every command
    for path in written:
        print(path)
    return 0


main = entry("fmu")
