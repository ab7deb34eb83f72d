"""The names a study reads from its model: the metrics a campaign summarises, the columns its
plots draw and the units they print, from the model's outputs and inputs (the AHV: rms_V, rms_h,
tv_eta_c, osc_delta_e), so a campaign, a margin and the conditions table fly any model with a
loop and keep the AHV's names."""

from __future__ import annotations

import math

from ..derive.model_def import ModelDefinition


def outputs(model: ModelDefinition) -> tuple[str, ...]:
    """The tracked outputs' states (the AHV: V, h)."""
    return tuple(o.state for o in model.outputs)


def lagged(model: ModelDefinition) -> str:
    """The input whose oscillation a run is judged by (the AHV: delta_e)."""
    return model.loop.lagged_input


def metrics(model: ModelDefinition) -> tuple[str, ...]:
    """summary.csv's metric columns and what summary.json aggregates, in this order."""
    ys, us = outputs(model), model.input_names
    return (*(f"rms_{y}" for y in ys), *(f"rms_{y}_after" for y in ys),
            *(f"max_abs_{y}" for y in ys), *(f"max_abs_{y}_after" for y in ys),
            *(f"tv_{u}" for u in us), "guard_steps", *(f"max_abs_{y}_final" for y in ys),
            *(f"sat_{u}" for u in us), f"osc_{lagged(model)}", "osc_line", "rbf_off_grid")


def lost_metrics(model: ModelDefinition) -> tuple[str, ...]:
    """The errors a lost-track bound is set on ([track] peak_*, final_*)."""
    ys = outputs(model)
    return (*(f"max_abs_{y}" for y in ys), *(f"max_abs_{y}_final" for y in ys),
            *(f"rms_{y}_after" for y in ys))


def series_columns(model: ModelDefinition) -> tuple[str, ...]:
    """The log columns a trajectory plot draws."""
    ys = outputs(model)
    return ("t", *ys, *(f"{y}_ref" for y in ys), *(f"e_{y}" for y in ys), *model.input_names)


def plotted(model: ModelDefinition, name: str) -> tuple[float, str]:
    """(scale, unit) a plot draws a state or input in: an angle in degrees."""
    u = model.unit_of(name)
    return (180 / math.pi, "deg") if u == "rad" else (1.0, u)
