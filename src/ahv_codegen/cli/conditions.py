"""`ahv conditions`: what each controller does under the conditions of a flight-control test, one
at a time, as a table (the conditions: ahv_codegen.studies.conditions; exit codes:
ahv_codegen.cli; a run that diverges is a result)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from ..core import controllers
from ..core import scenario as scenarios
from ..core.atomic import write_atomic
from ..sim.outputs import check_writable
from ..studies import conditions
from . import entry
from .app import add_model_flag, command_parser

INTERRUPTED = "nothing written"


def parser() -> argparse.ArgumentParser:
    p = command_parser("conditions", "What each controller does under the conditions a "
                                     "flight-control engineer tries first (reference steps, "
                                     "sensor noise, an elevator lag, rate limits, a measurement "
                                     "delay, another flight condition), one at a time, as a "
                                     "markdown table.")
    p.add_argument("--scenario", default="paper", help="base scenario (builtin name or TOML file)")
    add_model_flag(p)
    p.add_argument("--delta", type=float, help="uncertainty Delta (default: the scenario's)")
    p.add_argument("--controller", nargs="+", default=list(conditions.CONTROLLERS),
                   help=f"controllers (default: {' '.join(conditions.CONTROLLERS)})")
    p.add_argument("--workers", type=int, default=None, help="processes (default: all cores)")
    p.add_argument("--out", type=Path, help="also write conditions.md and conditions.json here")
    p.add_argument("--oracle", action="store_true",
                   help="add the oracle's column over [t_switch, t_switch + 20 s] and each "
                        "controller's ratio to it (docs/oracle.md; minutes per condition)")
    return p


def run(args: argparse.Namespace) -> int:
    if args.workers is not None and args.workers < 1:
        raise scenarios.ScenarioError(f"--workers: got {args.workers}; expected >= 1")
    for c in args.controller:
        if c not in controllers.NAMES:
            raise scenarios.ScenarioError(f"--controller: got {c!r}; expected one of "
                                          + ", ".join(controllers.NAMES))
    overrides = {} if args.delta is None else {"uncertainty": {"delta": args.delta}}
    if args.model is not None:
        overrides["model"] = args.model
    todo = conditions.jobs(args.scenario, overrides, tuple(args.controller))
    if args.out:
        check_writable(args.out)
    records = conditions.run_all(todo, args.workers)
    oracle, windows = None, []
    if args.oracle:
        first = {condition: s for condition, _c, s in reversed(todo)}
        oracle = {r["condition"]: r for r in conditions.run_all(
            list(first.items()), args.workers, conditions.oracle_condition)}
        windows = conditions.run_all(todo, args.workers, conditions.window_run)
    table = conditions.markdown(records, tuple(args.controller), oracle, windows,
                                scenarios.model_of(todo[0][2]))
    print(table)
    if args.out:
        write_atomic(args.out / "conditions.md", (table + "\n").encode())
        write_atomic(args.out / "conditions.json", (json.dumps(records, indent=1) + "\n").encode())
        if oracle:
            write_atomic(args.out / "conditions_oracle.json", (json.dumps(
                {"oracle": list(oracle.values()), "window_runs": windows}, indent=1)
                + "\n").encode())
    return 0


main = entry("conditions")
