"""What Figures 1-4 draw for a scenario other than the paper's, derived from its model's
definition: its outputs with their filtered references, their tracking errors, its inputs with
the controller's commands, and its other states, each named and labelled as the definition
names it (an output's channel label, a state's or an input's doc) in the definition's unit.

The paper's Figures 1-4 (figures.RESPONSES) pick the AHV's columns by hand; these rows are made
of what any model's loop logs (loop_layout.log_columns), so a new vehicle needs nothing typed
here. Angles are drawn in degrees (a unit starting with rad, as the paper's figures draw them);
every other quantity in its model's unit. No matplotlib and nothing of the report here: data.py
reads `columns` to know what to keep of every step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..derive.model_def import ModelDefinition

#: A unit the definition gives as "-" (dimensionless), as the axes print it.
NO_UNIT = "–"


@dataclass(frozen=True)
class Row:
    """One row of panels: a logged column, in words, its unit as drawn and the factor from the
    log's unit; reference: a column drawn once beside it (an output's filtered reference);
    command: a column drawn with it for every run (an input's command)."""

    column: str
    what: str
    unit: str
    scale: float
    reference: str = ""
    command: str = ""

    @property
    def label(self) -> str:
        return f"{self.column} [{self.unit}]"


@dataclass(frozen=True)
class Response:
    """One of Figures 1-4: its number, file stem, heading and rows."""

    number: int
    stem: str
    title: str
    rows: tuple[Row, ...]


def display(unit: str) -> tuple[str, float]:
    """How a quantity of unit is drawn: (unit, factor from unit)."""
    if unit == "-":
        return NO_UNIT, 1.0
    if unit.startswith("rad"):
        return "deg" + unit.removeprefix("rad"), math.degrees(1.0)
    return unit, 1.0


def responses(model: ModelDefinition) -> tuple[Response, ...]:
    """Figures 1-4 of model (Figure 4 only if some state is not an output)."""
    doc = {q.name: q.doc or q.name for q in model.states + model.inputs}

    def row(name: str, column: str, what: str, **drawn_with: str) -> Row:
        return Row(column, what, *display(model.unit_of(name)), **drawn_with)

    ys = model.outputs
    outputs = {o.state for o in ys}
    figures = (
        Response(1, "fig01_outputs", "Outputs and their references",
                 tuple(row(o.state, o.state, f"{o.label} {o.state}", reference=f"{o.state}_ref")
                       for o in ys)),
        Response(2, "fig02_tracking_errors", "Tracking errors",
                 tuple(row(o.state, f"e_{o.state}",
                           f"{o.label} error e_{o.state} = {o.state} − {o.state}_ref")
                       for o in ys)),
        Response(3, "fig03_inputs", "Inputs and commands",
                 tuple(row(u, u, f"{doc[u]} {u}", command=f"{u}_cmd")
                       for u in model.input_names)),
        Response(4, "fig04_states", "The other states",
                 tuple(row(x, x, f"{doc[x]} {x}") for x in model.state_names
                       if x not in outputs)),
    )
    return tuple(f for f in figures if f.rows)


def columns(model: ModelDefinition) -> tuple[str, ...]:
    """Every logged column the responses of model draw, once, in order."""
    names = [name for f in responses(model) for r in f.rows
             for name in (r.column, r.reference, r.command) if name]
    return tuple(dict.fromkeys(names))
