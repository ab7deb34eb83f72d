"""The command lines of the export and the PIL (`python -m ahv_codegen.export`, `.pil`)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .. import controllers
from .. import scenario as scenarios
from ..cli import OneLineParser
from ..errors import AhvError, report
from .targets import CROSS, TARGETS

EXPORT = "python -m ahv_codegen.export"
PIL = "python -m ahv_codegen.pil"


def _scenario_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", default="paper",
                   help=f"builtin name ({', '.join(scenarios.builtin_names())}) or a TOML file")
    p.add_argument("--controller", default=None,
                   help=f"one of {', '.join(controllers.NAMES)} (default: the scenario's)")


def _scenario(args: argparse.Namespace) -> dict:
    return scenarios.load(args.scenario, {"controller": args.controller} if args.controller else {})


def parser_export() -> argparse.ArgumentParser:
    p = OneLineParser(prog=EXPORT, description="Write a scenario's controller as a folder for a "
                      "flight computer: C, parameters, trim, Makefile, CMake, PIL drivers, README.")
    _scenario_arguments(p)
    p.add_argument("--out", type=Path, required=True, help="the folder to write (replaced whole)")
    p.add_argument("--seconds", type=float, default=20.0,
                   help="length of the PIL run the drivers fly (default 20 s)")
    p.add_argument("--resources", action="store_true",
                   help="measure sizes, stack and cost per target into the README (cross tools)")
    return p


def run_export(args: argparse.Namespace) -> int:
    from .export import check_seconds, export_files, prepare, write_folder

    e = prepare(_scenario(args))
    check_seconds(e.scenario, args.seconds)
    text = ""
    if args.resources:
        from .resources import measure, table

        text = table(measure(e))
    write_folder(args.out, export_files(e, args.seconds, text))
    print(f"wrote {args.out}: {e.scenario['controller']} for scenario {e.scenario['name']}, "
          f"{e.layout.size} parameters")
    return 0


def parser_pil() -> argparse.ArgumentParser:
    p = OneLineParser(prog=PIL, description="Processor in the loop: the exported controller "
                      "cross-compiled and run under QEMU against the host's plant, compared bit "
                      "for bit with the same loop compiled for this machine.")
    p.add_argument("--target", required=True, metavar="TARGET",
                   help=f"one of {', '.join(CROSS)}")
    _scenario_arguments(p)
    p.add_argument("--seconds", type=float, default=20.0, help="simulated time (default 20 s)")
    p.add_argument("--json", type=Path, default=None, help="also write the result as JSON")
    return p


def run_pil(args: argparse.Namespace) -> int:
    from .pil import run_pil as fly, summary

    result = fly(args.target, _scenario(args), args.seconds)
    print(summary(result))
    if args.json:
        from ..atomic import write_atomic
        import json

        write_atomic(args.json, (json.dumps(result.record(), indent=2) + "\n").encode())
    return 0 if result.identical else 1


def _main(parser: argparse.ArgumentParser, run, argv: list[str] | None) -> int:
    args = parser.parse_args(argv)
    try:
        return run(args)
    except (AhvError, OSError) as exc:  # bad input 2, the toolchain or the disk 1: one line
        return report(exc, parser.prog)


def main_export(argv: list[str] | None = None) -> int:
    return _main(parser_export(), run_export, argv)


def main_pil(argv: list[str] | None = None) -> int:
    return _main(parser_pil(), run_pil, argv)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main_export())
