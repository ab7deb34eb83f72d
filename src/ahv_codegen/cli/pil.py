"""`ahv pil --target aarch64|armhf|cortex-m7 [--scenario S] [--controller NAME]`: processor in
the loop under QEMU (exit codes: ahv_codegen.cli; 1 also: the target's run differs from the
host's; 2 also: a scenario the PIL plant cannot fly). docs/embedded.md."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from ..embedded.targets import CROSS
from . import entry
from .app import command_parser
from .export import scenario, scenario_arguments


def parser() -> argparse.ArgumentParser:
    p = command_parser("pil", "Processor in the loop: the exported controller cross-compiled "
                              "and run under QEMU against the host's plant, compared bit for "
                              "bit with the same loop compiled for this machine.")
    p.add_argument("--target", required=True, metavar="TARGET", help=f"one of {', '.join(CROSS)}")
    scenario_arguments(p)
    p.add_argument("--seconds", type=float, default=20.0, help="simulated time (default 20 s)")
    p.add_argument("--json", type=Path, default=None, help="also write the result as JSON")
    return p


def run(args: argparse.Namespace) -> int:
    from ..core.atomic import write_atomic
    from ..embedded.pil import run_pil, summary

    result = run_pil(args.target, scenario(args), args.seconds)
    print(summary(result))
    if args.json:
        write_atomic(args.json, (json.dumps(result.record(), indent=2) + "\n").encode())
    return 0 if result.identical else 1


main = entry("pil")
