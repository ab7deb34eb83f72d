"""`ahv margin`: a controller's robustness margin over the sign corners, and the trim ceiling
(the bisection: ahv_codegen.studies.margin; exit codes: ahv_codegen.cli; a run that raised is 1,
finished runs are kept)."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..studies import margin
from . import entry
from .app import add_model_flag, command_parser
from .campaign import INTERRUPTED, failure_exit  # noqa: F401 (INTERRUPTED: a margin is campaigns)


def parser() -> argparse.ArgumentParser:
    p = command_parser("margin", "The largest Delta at which all sign corners are bounded, not "
                                 "lost and not oscillating (bisection over campaigns), and the "
                                 "trim ceiling beside it.")
    p.add_argument("--controller", required=True, help="the controller to measure")
    p.add_argument("--scenario", default="paper", help="base scenario: name or TOML file")
    add_model_flag(p)
    p.add_argument("--tol", type=float, default=margin.DEFAULT_TOL,
                   help=f"bisection tolerance on Delta (default {margin.DEFAULT_TOL:g})")
    p.add_argument("--bracket", type=float, nargs=2, metavar=("LO", "HI"),
                   default=margin.DEFAULT_BRACKET, help="Delta bracket (default %(default)s)")
    p.add_argument("--workers", type=int, help="worker processes (default: os.cpu_count())")
    p.add_argument("--out", type=Path, help="output folder (default: results/margin/CONTROLLER)")
    p.add_argument("--oracle", action="store_true",
                   help="also the flyable ceiling: the largest Delta at which the oracle finds a "
                        "recovery in every corner (docs/oracle.md)")
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
    return p


def run(args: argparse.Namespace) -> int:
    config = margin.MarginConfig(controller=args.controller, scenario=args.scenario,
                                 model=args.model, tol=args.tol, bracket=tuple(args.bracket),
                                 workers=args.workers, out=args.out, oracle=args.oracle)
    try:
        found = margin.run(config, quiet=args.quiet)
    except Exception as exc:
        code = failure_exit(exc)
        if code is None:
            raise
        return code
    if not args.quiet:
        ff, trim = found["first_failure"], found["trim_ceiling"]
        print(f"{config.controller}: {found['statement']}; {trim['statement']}"
              + (f"; {found['oracle_ceiling']['statement']}" if config.oracle else ""))
        if ff:
            same = ", ".join(f"{c['corner']} ({c['label']})" for c in ff["identical_corners"][:4])
            if len(ff["identical_corners"]) > 4:
                same += f", ... ({len(ff['identical_corners'])} corners, {margin.MARGIN_FILE})"
            when = f" at t = {ff['time']:.6g} s" if ff["time"] is not None else ""
            print(f"first failure at Delta = {ff['delta']:g}: corner {ff['corner']} "
                  f"({ff['label']}) {ff['status']}: {ff['reason']}{when}; identical corners: "
                  f"{same}")
        print(f"wrote {config.folder / margin.MARGIN_FILE}")
    return 0


main = entry("margin")
