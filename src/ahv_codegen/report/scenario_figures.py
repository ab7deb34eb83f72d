"""Figures 1-4 of a scenario other than the paper's: each response (responses.py) for the paper's
controllers, a column per Delta, a row per quantity, drawn through the per-step extremes of every
run (Run.peaks) so that a run that stops is drawn to its last step, with a cross where it stopped.

Every line carries a gid "<run key>|peaks_<column>" like the paper's figures (figures.py), and
the captions (scenario_captions.py) are written from the runs and the scenario.
"""

from __future__ import annotations

from functools import partial

from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from ..core import controllers
from ..core.scenario import model_of
from .data import DELTAS, SCENARIO_CONTROLLERS as CONTROLLERS, ReportData, Run
from .figures import FigureSpec, finish, mark_switch, new_figure, peak_line, styled
from .labels import REF_STYLE, SWITCH_STYLE, T_LABEL, pct
from .responses import Response, Row, responses
from .scenario_captions import caption


#: How the last point of a run that diverged is marked.
STOP = {"marker": "x", "markersize": 7, "markeredgewidth": 1.6}
#: How a command is drawn over its input (in the run's colour).
COMMAND = {"linestyle": "--", "linewidth": 0.9}


def reached(run: Run, column: str) -> float:
    """The last time column is drawn to in run."""
    return float(run.peaks[column][-1, 0])


def _style(controller: str) -> dict[str, object]:
    return {"color": controllers.spec(controller).colour,
            "linewidth": 1.4 if controller == controllers.DEFAULT else 1.1}


def _run_lines(ax: Axes, run: Run, row: Row) -> None:
    """The row's column of run (a cross at its end if the run stopped) and its command."""
    stop = ({**STOP, "markevery": [len(run.peaks[row.column]) - 1]}
            if run.metrics["diverged"] else {})
    peak_line(ax, run, row.column, row.scale, **_style(run.controller), **stop)
    if row.command:
        peak_line(ax, run, row.command, row.scale, **{**_style(run.controller), **COMMAND})


def _legend(fig: Figure, data: ReportData, response: Response, switch: bool) -> None:
    """One legend for the figure, under it: the controllers and what else is drawn."""
    entries = [(Line2D([], [], **_style(c)), controllers.spec(c).label) for c in CONTROLLERS]
    if any(row.reference for row in response.rows):
        entries.append((Line2D([], [], **REF_STYLE), "reference"))
    if any(row.command for row in response.rows):
        entries.append((Line2D([], [], color="0.3", **COMMAND), "dashed: the command"))
    if data.diverged:
        entries.append((Line2D([], [], color="0.3", linestyle="none", **STOP),
                        "where a run diverged"))
    if switch:
        entries.append((Line2D([], [], **SWITCH_STYLE),
                        f"Δ switched on (t = {data.t_switch:g} s)"))
    fig.legend(*zip(*entries), loc="outside lower center", ncols=3, fontsize=8)


def plot_response(data: ReportData, response: Response) -> Figure:
    """The response's rows (top to bottom) at each Delta (left to right)."""
    rows = response.rows
    fig = new_figure(10.0, 1.4 + 2.0 * len(rows))
    axes = fig.subplots(len(rows), len(DELTAS), sharex=True, squeeze=False)
    switch = False
    for col, delta in enumerate(DELTAS):
        runs = [data.run(c, delta) for c in CONTROLLERS]
        longest = max(runs, key=lambda r: reached(r, rows[0].column))
        for i, row in enumerate(rows):
            ax = axes[i, col]
            for run in runs:
                _run_lines(ax, run, row)
            if row.reference:
                peak_line(ax, longest, row.reference, row.scale, **REF_STYLE)
            if reached(longest, row.column) >= data.t_switch:
                mark_switch(ax, data, label=False)
                switch = True
            ax.set_title(f"{row.what}, Δ = {pct(delta)}", loc="left")
            if col == 0:
                ax.set_ylabel(row.label)
    for ax in axes[-1]:
        ax.set_xlabel(T_LABEL)
    _legend(fig, data, response, switch)
    return finish(fig, f"Figure {response.number}: {response.title.lower()}, scenario "
                        f"{data.base['name']} (every controller)")


def specs(data: ReportData) -> tuple[FigureSpec, ...]:
    """The figures of the report of data's scenario, in order."""
    return tuple(FigureSpec(r.number, r.stem, r.title,
                            styled(partial(plot_response, response=r)),
                            partial(caption, response=r))
                 for r in responses(model_of(data.base)))
