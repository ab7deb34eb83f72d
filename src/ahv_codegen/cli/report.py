"""`ahv report --out DIR`: the paper's figures and Table 5 as a report; `--scenario NAME`: Figures
1-4 of another scenario (the runs: ahv_codegen.report.data, cached in DIR/runs; the writing:
ahv_codegen.report.writer; exit codes: ahv_codegen.cli; 3: a run diverged, the report is
written and says which)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..core import scenario as scenarios
from ..report import writer
from ..report.data import PAPER
from ..sim.outputs import check_writable
from . import entry
from .app import command_parser

#: What an interrupted report leaves: a compile in flight ends with its temporary file; the runs
#: finished are cached.
INTERRUPTED = "finished runs are kept in OUT/runs"


def parser() -> argparse.ArgumentParser:
    p = command_parser("report", "Run (or reuse) the paper scenario's runs and write the figures "
                                 "(PNG, PDF) and report.md; for another scenario, its Figures "
                                 "1-4.")
    p.add_argument("--scenario", default=PAPER,
                   help=f"builtin name ({', '.join(scenarios.builtin_names())}) or a TOML file "
                        f"(default: {PAPER}, every figure; another: Figures 1-4 for the paper's "
                        "controllers)")
    p.add_argument("--out", type=Path,
                   help="output folder (default: results/report, for another scenario "
                        "results/report-<scenario name>); runs are cached in OUT/runs")
    p.add_argument("--fresh", action="store_true", help="simulate again, ignoring the cache")
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
    return p


def run(args: argparse.Namespace) -> int:
    say = (lambda text: None) if args.quiet else (lambda text: print(text, file=sys.stderr))
    name = scenarios.load(args.scenario)["name"]  # a scenario that does not load: before --out
    out = args.out or (Path("results/report") if args.scenario == PAPER
                       else Path("results") / f"report-{name}")
    check_writable(out)
    data = writer.compute(out / writer.RUNS, scenario=args.scenario, fresh=args.fresh,
                          progress=say)
    written = writer.write_report(out, data)
    if not args.quiet:
        figures = [p for p in written if p.name not in (writer.REPORT, writer.PAGE)]
        print(f"wrote {out / writer.REPORT}, {writer.PAGE} and {len(figures)} figure files")
    for diverged in data.diverged:
        print(f"diverged: {diverged.label}: {diverged.metrics['divergence']['reason']} at t = "
              f"{diverged.metrics['divergence']['time']:g} s", file=sys.stderr)
    return 3 if data.diverged else 0


main = entry("report")
