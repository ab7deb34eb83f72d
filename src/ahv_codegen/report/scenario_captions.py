"""The captions of Figures 1-4 of a scenario other than the paper's, written from the runs and
the scenario (as captions.py does for the paper's): how the loop is set up, and what each run
did, up to when and how it stopped if it diverged."""

from __future__ import annotations

from typing import Callable

import numpy as np

from ..core.scenario import model_of, plant_key
from ..derive.model_def import unit_suffix
from .data import DELTAS, SCENARIO_CONTROLLERS as CONTROLLERS, ReportData, Run
from .labels import pct
from .responses import NO_UNIT, Response, Row, responses


def stop_text(run: Run) -> str:
    """When and how a diverged run stopped: 'stopped at t = 0.575 s: |theta| above limit'."""
    d = run.metrics["divergence"]
    return f"stopped at t = {d['time']:.4g} s: {d['reason']}"


def _flown(run: Run) -> str:
    return (stop_text(run) if run.metrics["diverged"] else
            f"flew the {run.metrics['steps'] * run.metrics['dt']:g} s (status "
            f"{run.metrics['status']})")


def _each(data: ReportData, text: Callable[[Run], str]) -> str:
    """text(run) for every run: 'at Δ = 10 %: `dsc` ..., `rbf-dsc` ...; at Δ = 20 %: ...', or
    'at Δ = 10 % and 20 % alike: ...' when the Deltas read the same."""
    per = {d: ", ".join(f"`{c}` {text(data.run(c, d))}" for c in CONTROLLERS) for d in DELTAS}
    if len(set(per.values())) == 1:
        return f"at Δ = {' and '.join(pct(d) for d in DELTAS)} alike: {per[DELTAS[0]]}"
    return "; ".join(f"at Δ = {pct(d)}: {text}" for d, text in per.items())


def _value(value: float, row: Row) -> str:
    """A logged value of row's column as drawn, with its unit (none if dimensionless)."""
    return f"{value * row.scale:.3g}" + ("" if row.unit == NO_UNIT else f" {row.unit}")


def _duration(run: Run) -> float:
    return run.metrics["steps"] * run.metrics["dt"]


def setting(data: ReportData) -> str:
    """The scenario in a sentence or two: what flies what, from where, towards what."""
    s, model = data.base, model_of(data.base)
    plant = plant_key(s)
    flown = (f"the controllers derived from model `{s['model']}` fly the plant `{plant}`"
             if plant != s["model"] else f"the controllers fly model `{s['model']}`")
    start = ", ".join(f"{c} = {v:g}{unit_suffix(model, c)}" for c, v in s["initial"].items())
    ref = s["reference"]
    steps = " and ".join(f"{ref['d' + o.state]:g}{unit_suffix(model, o.state)} in {o.state}"
                         for o in model.outputs)
    runs = [data.run(c, d) for c in CONTROLLERS for d in DELTAS]
    switch = f"the uncertainty Δ switches on at t = {data.t_switch:g} s"
    if all(_duration(r) < data.t_switch for r in runs):
        switch += (", which no run reaches (each run at Δ = "
                   + " is the same as at ".join(pct(d) for d in DELTAS) + ")")
    return (f"Scenario `{s['name']}`: {flown}, from its trim at {start}, with steps of {steps} "
            f"through {ref['a0']:g} / (s² + {ref['a1']:g} s + {ref['a0']:g}); {switch}.")


def _drawn(data: ReportData) -> str:
    every = data.base["log_interval"]
    return ("Each curve passes through the smallest and the largest value of every log interval "
            f"({every:g} s; the runs are flown once more with a row per step), so no short "
            "swing is lost, and a run that diverged is drawn to the last step before it "
            "stopped, marked by a cross.")


def _errors(data: ReportData) -> str:
    model = model_of(data.base)

    def peak(run: Run) -> str:
        return " and ".join(f"{run.metrics[f'max_abs_{o.state}']:.3g}"
                            f"{unit_suffix(model, o.state)}" for o in model.outputs)

    return f"Peak |e| over the run (to its end or its stop), {_each(data, peak)}."


def _commands(data: ReportData) -> str:
    """Whether the commands reach the plant as they are, and how often an input is limited."""
    s, model = data.base, model_of(data.base)
    rows = {row.column: row for r in responses(model) for row in r.rows}
    gaps = {u: max((float(np.max(np.abs(run[u] - run[f"{u}_cmd"]))) for run in data.runs.values()
                    if len(run.log)), default=0.0) for u in model.input_names}
    ideal = all(v == 0 for v in (*s["actuators"].values(), *s["delay"].values()))
    if not any(gaps.values()):
        text = ("The commands (dashed) equal the inputs at every logged row"
                + (" (no actuator lag, rate limit or delay in this scenario). " if ideal else ". "))
    else:
        text = ("The commands (dashed) differ from the inputs over the logged rows by up to "
                + ", ".join(f"{_value(gap, rows[u])} in {u}" for u, gap in gaps.items()) + ". ")
    limits = ", ".join(f"{u} from {_value(lo, rows[u])} to {_value(hi, rows[u])}"
                       for u, (lo, hi) in s["limits"].items())

    def saturated(run: Run) -> str:
        return "(" + ", ".join(f"{u} {100 * run.metrics[f'sat_{u}']:.2g} %"
                               for u in model.input_names) + ")"

    return (text + f"Position limits: {limits}. Share of the steps at a limit, "
            f"{_each(data, saturated)}.")


def _stopped_states(data: ReportData, response: Response) -> str:
    """The rows' states at the step each diverged run stopped."""
    if not data.diverged:
        return ""
    names = model_of(data.base).state_names

    def at_stop(run: Run) -> str:
        if not run.metrics["diverged"]:
            return "did not stop"
        state = run.metrics["divergence"]["state"]
        return "(" + ", ".join(f"{row.column} {_value(state[names.index(row.column)], row)}"
                               for row in response.rows) + ")"

    return f" The states where each run stopped, {_each(data, at_stop)}."


def caption(data: ReportData, response: Response) -> str:
    """Figure response.number's caption."""
    what = [f"{row.what} [{row.unit}]" for row in response.rows]
    rows = " and ".join([", ".join(what[:-1]), what[-1]] if len(what) > 1 else what)
    head = (f"{rows[0].upper()}{rows[1:]} (top to bottom) of the paper's three controllers (`"
            + "`, `".join(CONTROLLERS) + f"`, by colour) at Δ = {pct(DELTAS[0])} (left) and "
            f"{pct(DELTAS[1])} (right)")
    outcome = f" What each run did, {_each(data, _flown)}."
    if response.number == 1:
        return head + ", with the filtered references (dashed black). " + setting(data) + \
            " " + _drawn(data) + outcome
    if response.number == 2:
        return head + ". " + _errors(data) + outcome
    if response.number == 3:
        return head + ", as the plant receives them (solid). " + _commands(data) + outcome
    return (head + ": the states the outputs do not show." + outcome
            + _stopped_states(data, response))
