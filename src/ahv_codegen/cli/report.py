"""`ahv report --out DIR`: the paper's figures and Table 5 as a report (the runs:
ahv_codegen.report.data, cached in DIR/runs; the writing: ahv_codegen.report.writer; exit codes:
ahv_codegen.cli; 3: a run diverged, the report is written and says which)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..report import writer
from ..sim.outputs import check_writable
from . import entry
from .app import command_parser

#: What an interrupted report leaves: a compile in flight ends with its temporary file; the runs
#: finished are cached.
INTERRUPTED = "finished runs are kept in OUT/runs"


def parser() -> argparse.ArgumentParser:
    p = command_parser("report", "Run (or reuse) the paper scenario's runs and write the figures "
                                 "(PNG, PDF) and report.md.")
    p.add_argument("--out", type=Path, default=Path("results/report"),
                   help="output folder (default: results/report); runs are cached in OUT/runs")
    p.add_argument("--fresh", action="store_true", help="simulate again, ignoring the cache")
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
    return p


def run(args: argparse.Namespace) -> int:
    say = (lambda text: None) if args.quiet else (lambda text: print(text, file=sys.stderr))
    check_writable(args.out)
    data = writer.compute(args.out / writer.RUNS, fresh=args.fresh, progress=say)
    written = writer.write_report(args.out, data)
    if not args.quiet:
        figures = [p for p in written if p.name not in (writer.REPORT, writer.PAGE)]
        print(f"wrote {args.out / writer.REPORT}, {writer.PAGE} and {len(figures)} figure files")
    for diverged in data.diverged:
        print(f"diverged: {diverged.label}: {diverged.metrics['divergence']['reason']} at t = "
              f"{diverged.metrics['divergence']['time']:g} s", file=sys.stderr)
    return 3 if data.diverged else 0


main = entry("report")
