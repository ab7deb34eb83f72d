"""Jinja2 rendering of the FMU templates (templates/fmu/), strict like the rest of the project.

The same environment as derive/render.py (StrictUndefined: a value nobody passed is an error)
with the filters the FMU files need; the templates live in a subfolder so the closed loop's
generation key, which hashes templates/*.j2, does not change with them.
"""

from __future__ import annotations

from typing import Any

import casadi as ca

from ..derive.render import environment
from .variables import c_double


def _xml_float(value: float) -> str:
    return repr(float(value))


def _indices(vrs: tuple[int, ...]) -> str:
    """ModelStructure dependencies: 1-based variable indices, space separated."""
    return " ".join(str(vr + 1) for vr in vrs)


def render(template: str, **values: Any) -> str:
    """templates/fmu/<template> rendered with values (plus the CasADi version)."""
    env = environment()
    env.filters.update(xml_float=_xml_float, indices=_indices, c_double=c_double)
    text = env.get_template(f"fmu/{template}").render(casadi_version=ca.__version__,
                                                       inf=float("inf"), **values)
    return text.rstrip("\n") + "\n"
