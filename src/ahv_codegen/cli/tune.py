"""`ahv tune`: CMA-ES over a controller's runtime keys on a declared campaign (the search:
ahv_codegen.tune, docs/tune.md; exit codes: ahv_codegen.cli; a run that raised is 1, the
generations done are kept)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..core import controllers
from ..core import scenario as scenarios
from ..tune.objective import load_objective
from ..tune.results import tune
from ..tune.search import TuneConfig
from ..tune.space import TuneError, load_space, merged
from . import entry
from .app import command_parser
from .campaign import failure_exit

#: What an interrupted tune leaves: every finished generation's state.
INTERRUPTED = "finished generations are kept; rerun the same command to resume"


def parser() -> argparse.ArgumentParser:
    p = command_parser("tune", "Tune a controller's runtime keys by CMA-ES, each candidate flown "
                               "on the campaign the objective declares (resumable).")
    p.add_argument("--controller", required=True, help=f"of {', '.join(controllers.NAMES)}")
    p.add_argument("--space", type=Path, required=True, metavar="SPACE.toml",
                   help="the keys to tune, their bounds and scales (docs/tune.md)")
    p.add_argument("--objective", type=Path, required=True, metavar="OBJ.toml",
                   help="the runs, metrics and aggregate of the score, and the held-out runs")
    p.add_argument("--budget", type=int, default=64,
                   help="candidate evaluations, the start point included (default 64)")
    p.add_argument("--popsize", type=int, default=8, help="candidates per generation (default 8)")
    p.add_argument("--seed", type=int, default=1, help="CMA-ES's seed (default 1)")
    p.add_argument("--workers", type=int, help="worker processes (default: os.cpu_count())")
    p.add_argument("--lanes", type=int, metavar="L",
                   help="runs per batched rollout call (default: the campaign's)")
    p.add_argument("--out", type=Path, help="output folder (default: results/tune/CONTROLLER)")
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
    return p


def run(args: argparse.Namespace) -> int:
    try:
        if args.controller not in controllers.NAMES:
            raise TuneError(f"--controller: got {args.controller!r}; expected one of "
                            f"{', '.join(controllers.NAMES)}")
        objective = load_objective(args.objective)
        base = scenarios.load("paper", merged(objective.base, {"controller": args.controller}))
        config = TuneConfig(controller=args.controller, space=load_space(args.space, base),
                            objective=objective,
                            out=args.out or Path("results") / "tune" / args.controller,
                            budget=args.budget, popsize=args.popsize, seed=args.seed,
                            workers=args.workers, lanes=args.lanes)
        state, verify = tune(config, progress=not args.quiet and sys.stderr.isatty())
    except Exception as exc:
        code = failure_exit(exc)
        if code is None:
            raise
        return code
    if not args.quiet:
        best, start = state.best, state.rows[0]
        print(f"{args.controller}: best score {best['score']:.6g} (start {start['score']:.6g}), "
              f"generation {best['generation']}; worst run {best['worst_run']}")
        print(f"held out: {verify['statement']}")
        print(f"wrote {config.out / 'best.toml'}")
    return 0


main = entry("tune")
