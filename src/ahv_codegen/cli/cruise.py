"""`ahv cruise [--model NAME]`: trim a builtin model at its operating point and print the exact
Lie terms there (exit codes: ahv_codegen.cli; 2 also: no trim there)."""

from __future__ import annotations

import argparse

from ..derive.models import BUILTIN, DEFAULT
from ..studies.cruise import cruise_text
from . import entry
from .app import command_parser


def parser() -> argparse.ArgumentParser:
    p = command_parser("cruise", "Trim a builtin model at its operating point (nominal model) "
                                 "and print the trim and the exact feedback-linearisation terms "
                                 "there.")
    p.add_argument("name", nargs="?", metavar="MODEL", choices=BUILTIN,
                   help=f"the model, as --model (default {DEFAULT})")
    p.add_argument("--model", choices=BUILTIN, help=f"one of {', '.join(BUILTIN)} "
                                                    f"(default {DEFAULT})")
    return p


def run(args: argparse.Namespace) -> int:
    if args.name and args.model and args.name != args.model:
        parser().error(f"--model {args.model}: and MODEL {args.name}: give one")
    print(cruise_text(args.model or args.name or DEFAULT))
    return 0


main = entry("cruise")
