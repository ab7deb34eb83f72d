"""`ahv export --out DIR [--scenario S] [--controller NAME]`: a scenario's controller as a folder
for a flight computer (exit codes: ahv_codegen.cli; 2 also: a scenario the controller cannot
export). The folder is rendered in memory and renamed into place whole (docs/embedded.md)."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..core import controllers
from ..core import scenario as scenarios
from . import entry
from .app import command_parser

INTERRUPTED = "nothing written"


def scenario_arguments(p: argparse.ArgumentParser) -> None:
    """--scenario and --controller, as export and pil read them."""
    p.add_argument("--scenario", default="paper",
                   help=f"builtin name ({', '.join(scenarios.builtin_names())}) or a TOML file")
    p.add_argument("--controller", default=None,
                   help=f"one of {', '.join(controllers.NAMES)} (default: the scenario's)")


def scenario(args: argparse.Namespace) -> dict:
    return scenarios.load(args.scenario, {"controller": args.controller} if args.controller else {})


def parser() -> argparse.ArgumentParser:
    p = command_parser("export", "Write a scenario's controller as a folder for a flight "
                                 "computer: C, parameters, trim, Makefile, CMake, PIL drivers, "
                                 "README.")
    scenario_arguments(p)
    p.add_argument("--out", type=Path, required=True, help="the folder to write (replaced whole)")
    p.add_argument("--seconds", type=float, default=20.0,
                   help="length of the PIL run the drivers fly (default 20 s)")
    p.add_argument("--resources", action="store_true",
                   help="measure sizes, stack and cost per target into the README (cross tools)")
    return p


def run(args: argparse.Namespace) -> int:
    from ..embedded.export import check_seconds, export_files, prepare, write_folder

    e = prepare(scenario(args))
    check_seconds(e.scenario, args.seconds)
    text = ""
    if args.resources:
        from ..embedded.resources import measure, table

        text = table(measure(e))
    write_folder(args.out, export_files(e, args.seconds, text))
    print(f"wrote {args.out}: {e.scenario['controller']} for scenario {e.scenario['name']}, "
          f"{e.layout.size} parameters")
    return 0


main = entry("export")
