"""Jinja2 rendering of everything CasADi does not print itself (headers, drivers, examples, make).

StrictUndefined: a template that names a value nobody passed is an error, never an empty string.
"""

from __future__ import annotations

from typing import Any

import casadi as ca
import jinja2

from ..core.paths import TEMPLATE_DIR

_COMMENTS = {
    "c": ("/*", " *", " */"),
    "make": ("#", "#", ""),
    "python": ("#", "#", ""),
}


def environment() -> jinja2.Environment:
    return jinja2.Environment(
        loader=jinja2.FileSystemLoader(str(TEMPLATE_DIR)),
        undefined=jinja2.StrictUndefined,
        keep_trailing_newline=True,
        trim_blocks=True,
        lstrip_blocks=True,
        autoescape=False,
    )


def render(template: str, *, language: str, source: str, table_digest: str,
           regenerate: str = "`make generate`", **values: Any) -> str:
    """Render one template with the shared "generated, do not edit" preamble values
    (regenerate: the command that writes the file again, for a builtin model make's)."""
    opening, continuation, closing = _COMMENTS[language]
    text = environment().get_template(template).render(
        comment_open=opening, comment_cont=continuation, comment_close=closing,
        source=source, table_digest=table_digest, regenerate=regenerate,
        casadi_version=ca.__version__, **values)
    return text.rstrip("\n") + "\n"


def render_plain(template: str, **values: Any) -> str:
    """A template without preamble values (fragments included verbatim in another file)."""
    return environment().get_template(template).render(**values).rstrip("\n")
