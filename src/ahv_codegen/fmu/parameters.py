"""One FMI parameter per entry of a parameter vector laid out by derive/loop_layout.py.

Names follow the layout's fields (`dt`, `c_v[2]`), units come from each field's documentation,
start values from the packed vector: the layout is the only place a size or an offset is written.
"""

from __future__ import annotations

import re
from typing import Callable

import numpy as np

from ..derive.loop_layout import Layout
from ..core.scenario import SCHEMA
from .units import parse_unit


def _field_units(doc: str, size: int) -> list[str | None]:
    """Per entry of a parameter field, the unit its documentation gives (one for all, or one each)."""
    units = []
    for text in re.findall(r"\[([^\[\]]+)\]", doc):
        try:
            units.append(parse_unit(text).name)
        except ValueError:
            units.append("-" if text.strip() == "-" else None)
    if len(units) == 1:
        return units * size
    return units if len(units) == size else [None] * size


def _entry_name(field: str, size: int, i: int) -> str:
    return field if size == 1 else f"{field}[{i + 1}]"


def parameter_entries(layout: Layout, values: np.ndarray, inputs: dict[str, Callable[[int], dict]] | None = None) -> list[dict]:
    """One variable per entry of a parameter vector, named after its layout field (`c_v[2]`),
    started at values; the sample time dt is fixed (within the scenario schema's bounds), the rest
    tunable. Fields in inputs become what inputs[field](entry) gives (an input variable) instead."""
    dt_rule, items = SCHEMA["dt"], []
    for f in layout.fields:
        for i, unit in enumerate(_field_units(f.doc, f.size)):
            start = float(values[layout.offsets[f.name] + i])
            if inputs and f.name in inputs:
                items.append(inputs[f.name](i) | dict(start=start))
                continue
            fixed = f.name == "dt"
            items.append(dict(
                name=_entry_name(f.name, f.size, i), causality="parameter",
                variability="fixed" if fixed else "tunable", initial="exact", unit=unit, start=start,
                kind="fixed" if fixed else "tunable", min=dt_rule.lo if fixed else None,
                max=dt_rule.hi if fixed else None,
                description=f.doc if f.size == 1 else f"{f.doc} ({i + 1} of {f.size})"))
    return items
