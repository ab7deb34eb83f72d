"""`ahv oracle`: the best any controller could do over a window (docs/oracle.md; exit codes:
ahv_codegen.cli, and 4: the oracle found the window infeasible, 1 also: IPOPT failed or its
answer did not hold)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..core.atomic import check_writable
from ..core.errors import InputError
from ..core.scenario import model_of
from ..core import scenario as scenarios
from ..oracle.request import DEFAULT_INTERVAL, RECOVERY, request, scenario_with, summary
from ..oracle.result import EXIT_CODES, Answer, write
from ..oracle.solve import solve
from ..sim.open_loop import drive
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
    p.add_argument("--window", type=float, nargs=2, metavar=("T0", "T1"),
                   help=f"time window [s] (default: [t_switch, t_switch + {RECOVERY:g}])")
    p.add_argument("--interval", type=float, default=DEFAULT_INTERVAL,
                   help="input interval [s], a whole number of steps (default 0.01)")
    p.add_argument("--weights", type=float, nargs="+", metavar="W",
                   help="cost weight per tracked output (the AHV: V in 1/(m/s)^2, h in 1/m^2; "
                        "default 1 1)")
    p.add_argument("--from", dest="from_run", type=Path, metavar="RUN_DIR",
                   help="start from the loop state a run logged at T0 (sim --state-at T0)")
    p.add_argument("--out", type=Path, help="output folder (default: results/oracle/<scenario>)")
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
    return p


def run(args: argparse.Namespace) -> int:
    """Solve the request of args and write its files; the exit code of its status."""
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


main = entry("oracle")
