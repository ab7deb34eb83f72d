"""CasADi's C printer, captured as text: one self-contained C99 translation unit per file.

Default CasADi int and real types are kept (casadi.external expects them). The CasADi header
is not written as is: its declarations go into the documented header the templates render.
"""

from __future__ import annotations

import re
import tempfile
from dataclasses import dataclass
from pathlib import Path

import casadi as ca

from .terms import EmittedFunction


@dataclass(frozen=True)
class CasadiSource:
    """CasADi's generated C body and the declarations of its header."""

    body: str
    declarations: str


def casadi_source(basename: str, functions: tuple[EmittedFunction, ...] | list[ca.Function]) -> CasadiSource:
    """Generate `basename.c` with CasADi and return its text and its header's declarations."""
    generator = ca.CodeGenerator(f"{basename}.c", {"with_header": True})
    for fn in functions:
        generator.add(fn.function if isinstance(fn, EmittedFunction) else fn)
    with tempfile.TemporaryDirectory() as tmp:
        generator.generate(tmp + "/")
        body = Path(tmp, f"{basename}.c").read_text()
        header = Path(tmp, f"{basename}.h").read_text()
    return CasadiSource(body=body.rstrip("\n"), declarations=_strip_leading_comment(header))


def _strip_leading_comment(text: str) -> str:
    """CasADi's header without its opening comment block (the licence note stays in the .c)."""
    return re.sub(r"\A/\*.*?\*/\s*", "", text, count=1, flags=re.S)
