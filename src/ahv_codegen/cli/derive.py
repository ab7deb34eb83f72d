"""`ahv derive [--model NAME|FILE] [--out DIR] [--check]`: regenerate a model's emitted C, or
check generated/ (exit codes: ahv_codegen.cli; --check: 1 if generated/ is stale).

Without --model: every builtin model, the default into generated/ and the others into
generated/<name>/. With --model: that model alone (a model file given by path needs --out).
The symbolic side (ahv_codegen.derive) is imported only when the command runs.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from ..derive.models import BUILTIN
from . import entry
from .app import command_parser


def parser() -> argparse.ArgumentParser:
    p = command_parser("derive", "Derive a model's exact terms and emit C.")
    p.add_argument("--model", help=f"a builtin model ({', '.join(BUILTIN)}) or the path of "
                                   "a model file; default: every builtin model")
    p.add_argument("--out", type=Path, default=None,
                   help="output folder (default: generated/, generated/<name>/ for a "
                        "non-default builtin model)")
    p.add_argument("--check", action="store_true",
                   help="regenerate in memory and fail if the output folder differs")
    return p


def run(args: argparse.Namespace) -> int:
    from ..derive.regenerate import generate_or_check  # the symbolic side, on demand

    return generate_or_check(args.model, args.out, check=args.check)


main = entry("derive")
