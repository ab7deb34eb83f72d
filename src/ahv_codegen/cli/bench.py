"""`ahv bench`: the closed loop's speed, five ways, measured in one process (the measurements:
ahv_codegen.studies.bench; exit codes: ahv_codegen.cli)."""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

from ..core.atomic import write_atomic
from ..studies import bench
from . import entry
from .app import command_parser

INTERRUPTED = "nothing written"


def parser() -> argparse.ArgumentParser:
    p = command_parser("bench", "The closed loop's speed, five ways ((a) the compiled rollout, "
                                "(b) the compiled step per call, (c) numpy, (d) the CasADi VM, "
                                "(e) (a) with noise, lag, rate limits and a delay), and the "
                                "batched and campaign throughput.")
    p.add_argument("--json", type=Path, help="also write the numbers to this file")
    p.add_argument("--repeats", type=int, default=5,
                   help="rounds in which the five ways take turns (default 5)")
    p.add_argument("--short-steps", type=int, default=20_000, help="horizon of (b) (default 20000)")
    p.add_argument("--numpy-steps", type=int, default=2_000,
                   help="horizon of (c) and (d) (default 2000)")
    p.add_argument("--parallel-runs", type=int, default=16,
                   help="runs of W timed for the independent runs per second on 1 and 2 workers "
                        "(default 16)")
    p.add_argument("--long-seconds", type=float, default=4000.0,
                   help="length of the long run timed in slices and in one call [s] (default 4000)")
    return p


def _json_target_error(path: Path) -> str | None:
    """Why the JSON could not be written to path, checked before the minute of measuring."""
    if path.is_dir():
        return f"--json {path} is a directory"
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        return f"--json {path}: cannot create its folder ({exc.strerror})"
    if not os.access(path.parent, os.W_OK | os.X_OK):
        return f"--json {path}: its folder is not writable"
    return None


def run(args: argparse.Namespace) -> int:
    p = parser()
    if min(args.repeats, args.short_steps, args.numpy_steps, args.parallel_runs) < 1:
        p.error("--repeats, --short-steps, --numpy-steps and --parallel-runs must be >= 1")
    if not 1 <= args.long_seconds <= 1e5:
        p.error("--long-seconds must be in [1, 1e5]")
    problem = args.json and _json_target_error(args.json)
    if problem:
        p.error(problem)
    result = bench.measure(args.repeats, args.short_steps, args.numpy_steps, args.parallel_runs,
                           args.long_seconds)
    print(bench.table(result))
    if args.json:
        write_atomic(args.json, (json.dumps(result, indent=2) + "\n").encode())
    return 0


main = entry("bench")
