"""`ahv oracle`: the best any controller could do over a window (docs/oracle.md; exit codes:
ahv_codegen.cli, and 4: the oracle found the window infeasible, 1 also: IPOPT failed or its
answer did not hold)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from ..core import controllers
from ..core.atomic import check_writable, write_atomic
from ..core.errors import InputError
from ..core.scenario import model_of
from ..core import scenario as scenarios
from ..oracle.request import DEFAULT_INTERVAL, RECOVERY, request, scenario_with, summary
from ..oracle.result import EXIT_CODES, Answer, write
from ..oracle.solve import solve
from ..sim.open_loop import drive
from ..studies import oracle_corners
from ..studies.points import corner_signs
from . import entry
from .app import command_parser


def parser() -> argparse.ArgumentParser:
    p = command_parser("oracle", "Solve the optimal-control problem on the scenario's true plant "
                                 "over a window: a lower bound on any controller's tracking cost.")
    p.add_argument("--scenario", default="paper", help="builtin name or a TOML file")
    p.add_argument("--delta", type=float, help="parameter uncertainty (default: the scenario's)")
    which = p.add_mutually_exclusive_group()
    which.add_argument("--signs", type=float, nargs="+", metavar="S",
                       help="one sign (or value in [-1, 1]) per uncertain parameter")
    which.add_argument("--corner", type=int, help="sign corner K (as campaign --corners)")
    which.add_argument("--corners", nargs="+", metavar="K",
                       help="sign corners K ... or all: each distinct plant's bound over the "
                            "recovery window and each controller's ratio to it (writes "
                            "corners.json, corners.md; the solves kept in corners/)")
    p.add_argument("--window", type=float, nargs=2, metavar=("T0", "T1"),
                   help=f"time window [s] (default: [t_switch, t_switch + {RECOVERY:g}])")
    p.add_argument("--interval", type=float, default=DEFAULT_INTERVAL,
                   help="input interval [s], a whole number of steps (default 0.01)")
    p.add_argument("--weights", type=float, nargs="+", metavar="W",
                   help="cost weight per tracked output (the AHV: V in 1/(m/s)^2, h in 1/m^2; "
                        "default 1 1)")
    p.add_argument("--from", dest="from_run", type=Path, metavar="RUN_DIR",
                   help="start from the loop state a run logged at T0 (sim --state-at T0)")
    p.add_argument("--controller", nargs="+", default=list(controllers.NAMES),
                   help="with --corners: the controllers flown (default: all)")
    p.add_argument("--workers", type=int, help="with --corners: solves at once (default: all "
                                                "cores)")
    p.add_argument("--out", type=Path, help="output folder (default: results/oracle/<scenario>, "
                                            "with --corners <scenario>-corners)")
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
    return p


def run(args: argparse.Namespace) -> int:
    """Solve the request of args and write its files; the exit code of its status."""
    if args.corners is not None:
        return run_corners(args)
    for flag, given in (("--controller", args.controller != list(controllers.NAMES)),
                        ("--workers", args.workers is not None)):
        if given:
            raise InputError(f"{flag}: only with --corners")
    signs = args.signs
    if args.corner is not None:
        n = model_of(scenarios.load(args.scenario)).n_params
        if not 0 <= args.corner < 2 ** n:
            raise InputError(f"--corner: {args.corner} is not a corner (0..{2 ** n - 1})")
        signs = corner_signs(args.corner, n)
    req = request(scenario_with(args.scenario, args.delta, signs), args.window, args.interval,
                  args.weights, args.from_run)
    out = args.out or Path("results") / "oracle" / req.scenario["name"]
    check_writable(out)
    dr = drive(req.scenario, req.window.start, req.window.n_steps)
    answer = Answer(req.scenario, req.window, solve(req.scenario, req.window, dr), req.signs,
                    req.start_label)
    write(out, answer)
    if not args.quiet:
        print(summary(answer))
        print(f"wrote {out}/oracle.json, scenario.toml"
              + (", timeseries.csv, timeseries.npz, inputs.csv"
                 if answer.solution.status == "optimal" else ""))
    if answer.solution.status == "failed":
        print(f"oracle: failed: {answer.solution.reason}", file=sys.stderr)
    return EXIT_CODES[answer.solution.status]


def corner_list(given: list[str], n: int) -> list[int]:
    """The corners --corners names: all, or each an integer in 0..2^n - 1, once."""
    if given == ["all"]:
        return list(range(2 ** n))
    out = []
    for g in given:
        try:
            k = int(g)
        except ValueError:
            raise InputError(f"--corners: {g!r} is not a corner (0..{2 ** n - 1}, or all)") \
                from None
        if not 0 <= k < 2 ** n or k in out:
            raise InputError(f"--corners: {k} is not a corner (0..{2 ** n - 1}) or is given "
                             "twice")
        out.append(k)
    return out


def run_corners(args: argparse.Namespace) -> int:
    """--corners: the bound at each corner and each controller's ratio (studies/oracle_corners);
    the window is the recovery window, the only one all corners share."""
    for flag, given in (("--window", args.window is not None), ("--from", args.from_run),
                        ("--weights", args.weights is not None),
                        ("--interval", args.interval != DEFAULT_INTERVAL)):
        if given:
            raise InputError(f"{flag}: not with --corners (the recovery window, its defaults)")
    if args.workers is not None and args.workers < 1:
        raise InputError(f"--workers: got {args.workers}; expected >= 1")
    for c in args.controller:
        if c not in controllers.NAMES:
            raise InputError(f"--controller: got {c!r}; expected one of "
                             + ", ".join(controllers.NAMES))
    base = scenario_with(args.scenario, args.delta, None)
    corners = corner_list(args.corners, model_of(base).n_params)
    delta = float(base["uncertainty"]["delta"])
    out = args.out or Path("results") / "oracle" / f"{base['name']}-corners"
    check_writable(out)
    table = oracle_corners.corner_table(args.scenario, delta, corners, args.controller,
                                        out / "corners", args.workers)
    text = oracle_corners.markdown(table)
    write_atomic(out / "corners.md", (text + "\n").encode())
    write_atomic(out / "corners.json", (json.dumps(table, indent=1) + "\n").encode())
    if not args.quiet:
        print(text.split("\n\n")[0])
        print(f"wrote {out}/corners.json, corners.md")
    return 0


main = entry("oracle")
