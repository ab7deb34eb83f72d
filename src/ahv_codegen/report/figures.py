"""The report's figures: one plotting function per kind of figure, each reading a `ReportData`.

Step (2) of the report. Nothing here simulates: every function takes the computed
`ReportData` (data.py) and returns a matplotlib Figure, built without pyplot (no global
state; saving uses the Agg and PDF canvases). Every line drawn from a run carries a gid
"<run key>|<what>" (a log column, "theta_<net>[<k>]" for a weight component, "final_<net>" for
the final weights) so a test can read the data back and compare it with the run. Columns shown
in other units than the log's are listed in SCALE.

`FIGURES` lists the figures in the report's order, generated from their specs (RESPONSES: the
rows of Figures 1-4; PER_NET: one figure per net of Figures 5-17), each with its file stem, its
title and its caption (captions.py: written from the data and its scenario).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import partial
from typing import Callable

import numpy as np
from matplotlib import rc_context
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from ..core import controllers
from .captions import (caption_controllers, caption_lyapunov, caption_net, caption_rbf_error,
                       caption_response, caption_variants, caption_weights)
from .data import (CONTROLLERS, DELTAS, NET_NAMES, NET_TERMS, PEAK_COLUMNS, VARIANT_DELTA,
                   VARIANT_FACTORS, VELOCITY_NETS, ReportData, Run, approx_errors, run_key)
from .labels import (COMPONENTS, DELTA_COLOURS, NET_LABEL, REF_STYLE, SCALE, STYLE,
                     SWITCH_STYLE, T_LABEL, TRUE_STYLE, VARIANT_LABELS, pct)


def new_figure(width: float, height: float) -> Figure:
    return Figure(figsize=(width, height), layout="constrained")


def _line(ax: Axes, run: Run, column: str, *, t_from: float | None = None, **style) -> Line2D:
    """Draw a logged column of run against t (from t_from on), tagged with its gid."""
    t, y = run["t"], run[column] * SCALE.get(column, 1.0)
    if t_from is not None:
        keep = t >= t_from
        t, y = t[keep], y[keep]
    (line,) = ax.plot(t, y, **style)
    line.set_gid(f"{run.key}|{column}")
    return line


def peak_line(ax: Axes, run: Run, column: str, scale: float | None = None, **style) -> Line2D:
    """Draw column through its extremes over every step (Run.peaks), tagged "peaks_<column>",
    in the units of SCALE (or times scale)."""
    rows = run.peaks[column]
    factor = SCALE.get(column, 1.0) if scale is None else scale
    (line,) = ax.plot(rows[:, 0], rows[:, 1] * factor, **style)
    line.set_gid(f"{run.key}|peaks_{column}")
    return line


def mark_switch(ax: Axes, data: ReportData, label: bool = True) -> None:
    """Mark the time the parameter uncertainty switches on (a legend entry if label)."""
    ax.axvline(data.t_switch, **SWITCH_STYLE, zorder=0,
               label=f"Δ switched on (t = {data.t_switch:g} s)" if label else "_nolegend_")


def _legend(ax: Axes, **kwargs) -> None:
    """A legend with its entries sorted by label (Δ = 10 % before Δ = 20 %)."""
    handles, labels = ax.get_legend_handles_labels()
    order = sorted(range(len(labels)), key=lambda i: labels[i])
    ax.legend([handles[i] for i in order], [labels[i] for i in order], loc="best", **kwargs)


def finish(fig: Figure, title: str) -> Figure:
    fig.suptitle(title, fontsize=10.5)
    return fig


def styled(plot: Callable[..., Figure]) -> Callable[..., Figure]:
    """Build the figure under the report's one style."""
    def wrapped(*args, **kwargs) -> Figure:
        with rc_context(STYLE):
            return plot(*args, **kwargs)
    return wrapped


# ------------------------------------------------------------------ Figures 1-4: responses

def _responses(data: ReportData, rows: list[tuple[str, str, str | None]], title: str) -> Figure:
    """Rows of (column, y label, reference column) for the rbf-dsc runs at both Deltas."""
    fig = new_figure(7.5, 2.4 * len(rows))
    axes = fig.subplots(len(rows), 1, sharex=True)
    for ax, (column, ylabel, ref) in zip(axes, rows):
        for delta in reversed(DELTAS):  # the smaller Delta on top: before the switch they agree
            run = data.run(controllers.DEFAULT, delta)
            style = {"color": DELTA_COLOURS[delta], "label": f"Δ = {pct(delta)}"}
            if column in PEAK_COLUMNS:
                peak_line(ax, run, column, **style)
            else:
                _line(ax, run, column, **style)
        if ref:
            _line(ax, data.run(controllers.DEFAULT, DELTAS[-1]), ref, label="reference", **REF_STYLE)
        mark_switch(ax, data)
        ax.set_ylabel(ylabel)
        _legend(ax)
    axes[-1].set_xlabel(T_LABEL)
    return finish(fig, title)


# ------------------------------------------------------------------ Figures 5-11: RBF nets

def _net_ylabel(net: str) -> str:
    term, unit = NET_TERMS[net]
    return f"{NET_LABEL[net]}: mismatch in {term} [{unit}]"


def _approximation(data: ReportData, net: str, number: int) -> Figure:
    """Left: the whole run; right: the settled window the approximation error is measured on."""
    fig = new_figure(10.0, 5.0)
    axes = fig.subplots(len(DELTAS), 2, sharex="col", width_ratios=(1.6, 1.0))
    unit = NET_TERMS[net][1]
    for row, delta in enumerate(DELTAS):
        run = data.run(controllers.DEFAULT, delta)
        for col, t_from in enumerate((None, data.window[0])):
            ax = axes[row, col]
            _line(ax, run, f"true_{net}", t_from=t_from, label="true term", **TRUE_STYLE)
            _line(ax, run, f"rbf_{net}", t_from=t_from, color=DELTA_COLOURS[delta],
                  linestyle="--", label="RBF net output")
            if col == 0:
                mark_switch(ax, data)
                ax.set_title(f"({'ab'[row]}) Δ = {pct(delta)}, whole run", loc="left")
                ax.set_ylabel(f"{NET_LABEL[net]} [{unit}]")
                ax.legend(loc="best")
            else:
                e = approx_errors(data, nets=(net,), keys=[run.key])[run.key, net]
                what = "normalised" if e.normalised else f"absolute [{unit}]"
                ax.set_title(f"t ≥ {data.window[0]:g} s: RMS error {e.value:.2g} ({what})",
                             loc="left")
    for ax in axes[-1]:
        ax.set_xlabel(T_LABEL)
    term = NET_TERMS[net][0]
    return finish(fig, f"Figure {number}: RBF approximation of {NET_LABEL[net]} "
                        f"(true minus nominal {term})")


# ------------------------------------------------------------------ Figures 12-14: weights

def largest_components(run: Run, net: str, count: int = COMPONENTS) -> list[int]:
    """Indices of the weights largest in magnitude at the end of run, largest first."""
    final = np.abs(run.final_weights(net))
    return [int(k) for k in np.argsort(-final, kind="stable")[:count]]


def _centre_text(run: Run, net: str, k: int) -> str:
    """θ[k] and its centre, the inputs in the order of panel (c)'s axes: x first (a 2-D net puts
    its second input on x), each named."""
    c, names = run.centre_coords(net)[k], _input_names(net)
    order = range(len(c)) if len(c) == 1 else (1, 0)
    return f"θ[{k}]: " + ", ".join(f"{names[i]} {c[i]:+.1f}" for i in order)


def _weights(data: ReportData, net: str, number: int) -> Figure:
    fig = new_figure(10.0, 5.6)
    grid = fig.add_gridspec(2, 2, width_ratios=(1.55, 1.0))
    ax_norm = fig.add_subplot(grid[0, 0])
    ax_comp = fig.add_subplot(grid[1, 0], sharex=ax_norm)
    ax_final = fig.add_subplot(grid[:, 1])
    for delta in reversed(DELTAS):
        run = data.run(controllers.DEFAULT, delta)
        _line(ax_norm, run, f"wnorm_{net}", color=DELTA_COLOURS[delta], label=f"Δ = {pct(delta)}")
    ax_norm.set_ylabel(f"|θ_{net}| [–]")
    ax_norm.set_title("(a) weight norm |θ| (from the log)", loc="left")
    mark_switch(ax_norm, data)
    _legend(ax_norm)

    big = data.run(controllers.DEFAULT, DELTAS[-1])
    palette = ["tab:purple", "tab:brown", "tab:cyan", "tab:olive", "tab:pink", "tab:gray"]
    # each component wider than the next, drawn under it, and marked at its own staggered
    # places: two components with about the same values (v2's θ[1] and θ[7]) both show
    widths = np.linspace(3.0, 1.0, COMPONENTS)
    for rank, (colour, k) in enumerate(zip(palette, largest_components(big, net))):
        for delta, dash in zip(DELTAS, (":", "-")):
            run = data.run(controllers.DEFAULT, delta)
            every = max(1, len(run.weight_t) // 10)
            marks = ({"marker": "osD^v"[rank % 5], "markersize": 4.5,
                      "markevery": (rank * every // COMPONENTS, every)} if dash == "-" else {})
            (line,) = ax_comp.plot(run.weight_t, run.weights(net)[:, k], color=colour,
                                   linestyle=dash, linewidth=widths[rank], zorder=2 + rank,
                                   label=_centre_text(run, net, k) if delta == DELTAS[-1] else None,
                                   **marks)
            line.set_gid(f"{run.key}|theta_{net}[{k}]")
    ax_comp.plot([], [], color="0.3", linestyle="-", label=f"solid: Δ = {pct(DELTAS[-1])}")
    ax_comp.plot([], [], color="0.3", linestyle=":", label=f"dotted: Δ = {pct(DELTAS[0])}")
    ax_comp.set_ylabel("θ component [–]")
    ax_comp.set_xlabel(T_LABEL)
    ax_comp.set_title(f"(b) the {COMPONENTS} largest components (centre in normalised inputs)",
                      loc="left")
    ax_comp.legend(loc="best", ncols=2, fontsize=7)
    mark_switch(ax_comp, data, label=False)

    _final_weights(ax_final, fig, data, net)
    return finish(fig, f"Figure {number}: adaptive weights θ of net {NET_LABEL[net]} "
                        "(velocity channel, RBF-DSC)")


def _final_weights(ax: Axes, fig: Figure, data: ReportData, net: str) -> None:
    """Final weight per centre: against the centre (1-D net) or as a grid image (2-D net)."""
    run = data.run(controllers.DEFAULT, DELTAS[-1])
    coords = run.centre_coords(net)
    zname = _input_names(net)
    if coords.shape[1] == 1:
        for delta, marker in zip(DELTAS, ("s", "o")):
            r = data.run(controllers.DEFAULT, delta)
            (line,) = ax.plot(r.centre_coords(net)[:, 0], r.final_weights(net), marker=marker,
                              color=DELTA_COLOURS[delta], label=f"Δ = {pct(delta)}")
            line.set_gid(f"{r.key}|final_{net}")
        ax.axhline(0.0, color="0.5", linewidth=0.6)
        ax.set_xlabel(f"centre position in normalised {zname[0]} [–]")
        ax.set_ylabel("final weight [–]")
        ax.legend(loc="best")
        ax.set_title("(c) weights at the end of the run", loc="left")
        return
    n = math.isqrt(len(coords))
    grid = run.final_weights(net).reshape(n, n)  # row a: axis 1, column b: axis 2
    lim = float(np.max(np.abs(grid))) or 1.0
    axis1, axis2 = coords[::n, 0], coords[:n, 1]
    step = axis1[1] - axis1[0] if n > 1 else 1.0
    image = ax.imshow(grid, origin="lower", cmap="RdBu_r", vmin=-lim, vmax=lim, aspect="equal",
                      extent=(axis2[0] - step / 2, axis2[-1] + step / 2,
                              axis1[0] - step / 2, axis1[-1] + step / 2))
    image.set_gid(f"{run.key}|final_{net}")
    for a in range(n):
        for b in range(n):
            ax.text(axis2[b], axis1[a], f"{grid[a, b]:.2g}", ha="center", va="center",
                    fontsize=6.5, color="black")
    ax.grid(False)
    ax.set_xlabel(f"centre: normalised {zname[1]} [–]")
    ax.set_ylabel(f"centre: normalised {zname[0]} [–]")
    ax.set_title(f"(c) weights at the end, Δ = {pct(DELTAS[-1])}", loc="left")
    fig.colorbar(image, ax=ax, shrink=0.75, label="final weight [–]")


def _input_names(net: str) -> tuple[str, ...]:
    names = {"v1": ("V",), "v2": ("V", "V'"), "v3": ("V'", "V''"), "h1": ("h",),
             "h2": ("h", "h'"), "h3": ("h'", "h''"), "h4": ("h''", "h'''")}
    return names[net]


# ------------------------------------------------------------------ Figures 15-17: variants

def _variants(data: ReportData, net: str, number: int) -> Figure:
    fig = new_figure(10.0, 5.2)
    axes = fig.subplots(2, len(VARIANT_FACTORS), sharey="row")
    default = data.run(controllers.DEFAULT, VARIANT_DELTA)
    for col, name in enumerate(VARIANT_FACTORS):
        variant = data.run(controllers.DEFAULT, VARIANT_DELTA, name)
        top, bottom = axes[0, col], axes[1, col]
        _line(top, variant, f"true_{net}", label="true term", **TRUE_STYLE)
        _line(top, default, f"rbf_{net}", color="tab:blue", linestyle="--",
              label="RBF, default net")
        _line(top, variant, f"rbf_{net}", color="tab:orange", linestyle=":", linewidth=1.5,
              label=f"RBF, {VARIANT_LABELS[name]}")
        top.set_title(f"({'ab'[col]}) {VARIANT_LABELS[name]}", loc="left")
        mark_switch(top, data)
        top.legend(loc="best")
        for run, colour, label in ((default, "tab:blue", "default net"),
                                   (variant, "tab:orange", VARIANT_LABELS[name])):
            keep = run["t"] >= data.window[0]
            (line,) = bottom.plot(run["t"][keep], (run[f"rbf_{net}"] - run[f"true_{net}"])[keep],
                                  color=colour, linewidth=1.2, label=label)
            line.set_gid(f"{run.key}|rbf_{net}-true_{net}")
        bottom.legend(loc="best")
        bottom.set_xlabel(T_LABEL)
        bottom.set_title(f"approximation error after convergence, t ≥ {data.window[0]:g} s",
                         loc="left")
        top.set_xlabel(T_LABEL)
    unit = NET_TERMS[net][1]
    axes[0, 0].set_ylabel(f"{NET_LABEL[net]} [{unit}]")
    axes[1, 0].set_ylabel(f"RBF − true [{unit}]")
    return finish(fig, f"Figure {number}: RBF approximation of {NET_LABEL[net]} with other "
                        f"widths and centre counts (Δ = {pct(VARIANT_DELTA)})")


# ------------------------------------------------------------------ beyond the paper

@styled
def plot_lyapunov(data: ReportData) -> Figure:
    """The computable Lyapunov parts L_v, L_h on a log scale."""
    fig = new_figure(7.5, 4.8)
    axes = fig.subplots(2, 1, sharex=True)
    for ax, column, text in zip(axes, ("L_v", "L_h"), ("velocity", "altitude")):
        for delta in reversed(DELTAS):
            _line(ax, data.run(controllers.DEFAULT, delta), column, color=DELTA_COLOURS[delta],
                  label=f"Δ = {pct(delta)}")
        ax.set_yscale("log", nonpositive="mask")
        ax.set_ylim(bottom=_log_floor(data, column))
        ax.set_ylabel(f"{column} [SI, mixed]")
        ax.set_title(f"{text} channel: ½ Σ (surface² + filter error²)", loc="left")
        mark_switch(ax, data)
        _legend(ax)
    axes[-1].set_xlabel(T_LABEL)
    return finish(fig, "Figure 18: Lyapunov function of each channel (seed eq. 30, L1 + L2)")


def _log_floor(data: ReportData, column: str) -> float:
    """A decade below the smallest value after the first logged row (L starts at ~0)."""
    values = np.concatenate([data.run(controllers.DEFAULT, d)[column][1:] for d in DELTAS])
    positive = values[values > 0]
    return float(positive.min()) / 10 if positive.size else 1e-12


def _controllers(data: ReportData, title: str, t_from: float | None) -> Figure:
    fig = new_figure(10.0, 5.2)
    axes = fig.subplots(2, len(DELTAS), sharex=True, sharey="row")
    for col, delta in enumerate(DELTAS):
        for row, (column, ylabel) in enumerate((("e_V", "e_V [m/s]"), ("e_h", "e_h [m]"))):
            ax = axes[row, col]
            for controller in CONTROLLERS:
                _line(ax, data.run(controller, delta), column, t_from=t_from,
                      color=controllers.spec(controller).colour, label=controllers.spec(controller).label,
                      linewidth=1.4 if controller == controllers.DEFAULT else 1.1)
            mark_switch(ax, data, label=row == 0)
            if row == 0:
                ax.set_title(f"Δ = {pct(delta)}", loc="left")
            if col == 0:
                ax.set_ylabel(ylabel)
            if row == 1:
                ax.set_xlabel(T_LABEL)
    axes[0, 0].legend(loc="best")
    if t_from is not None:
        axes[0, 0].set_xlim(t_from, data.t_final)
    return finish(fig, title)


@styled
def plot_controllers(data: ReportData) -> Figure:
    """Tracking errors of the three controllers."""
    return _controllers(data, "Figure 19: tracking errors of the three controllers", None)


@styled
def plot_after_switch(data: ReportData) -> Figure:
    """Tracking errors of the three controllers after the switch."""
    lead = data.t_switch - data.zoom_from
    return _controllers(data, f"Figure 20: tracking errors from t = {data.zoom_from:g} s "
                              f"({lead:g} s before the parameter switch)", data.zoom_from)


@styled
def plot_rbf_error(data: ReportData) -> Figure:
    """Normalised RMS approximation error per net after convergence."""
    errors = approx_errors(data)
    fig = new_figure(7.5, 3.4)
    ax = fig.subplots()
    nets = [n for n in NET_NAMES if all(errors[run_key(controllers.DEFAULT, d), n].normalised
                                        for d in DELTAS)]
    x = np.arange(len(nets))
    width = 0.38
    for i, delta in enumerate(DELTAS):
        key = run_key(controllers.DEFAULT, delta)
        values = [errors[key, n].value for n in nets]
        bars = ax.bar(x + (i - 0.5) * width, values, width * 0.92, color=DELTA_COLOURS[delta],
                      label=f"Δ = {pct(delta)}")
        for bar, net in zip(bars, nets):
            bar.set_gid(f"{key}|normalised_error_{net}")
        # upright labels: side by side they overlap where two bars are close in height
        ax.bar_label(bars, fmt="%.2g", fontsize=7, padding=2, rotation=90)
    ax.set_yscale("log")
    ax.set_xticks(x, [NET_LABEL[n] for n in nets])
    ax.axhline(1.0, color="0.3", linestyle="--", linewidth=0.8)
    ax.annotate("1: error as large as the term", (x[0] - 0.5, 1.0), ha="left", va="bottom",
                xytext=(2, 2), textcoords="offset points", fontsize=7.5, color="0.3")
    ax.set_ylabel("RMS(RBF − true) / RMS(true) [–]")
    ax.set_title(f"t in [{data.window[0]:g}, {data.window[1]:g}] s", loc="left")
    skipped = [n for n in NET_NAMES if n not in nets]
    xlabel = "RBF net"
    if skipped:
        xlabel += "\n(not shown: " + "; ".join(
            f"{NET_LABEL[n]}, whose true term is ≡ 0: absolute RMS output "
            + " / ".join(f"{errors[run_key(controllers.DEFAULT, d), n].value:.2g}" for d in DELTAS)
            + f" {NET_TERMS[n][1]} at Δ = " + " / ".join(pct(d) for d in DELTAS)
            for n in skipped) + ")"
    ax.set_xlabel(xlabel)
    heights = [errors[run_key(controllers.DEFAULT, d), n].value for d in DELTAS for n in nets]
    ax.set_ylim(min(heights) / 3, max(max(heights), 1.0) * 30)  # room for the upright labels
    ax.legend(loc="upper center", ncols=2)
    return finish(fig, "Figure 21: RBF approximation error after convergence (RBF-DSC)")


# ------------------------------------------------------------------ the figures, from their specs

@dataclass(frozen=True)
class FigureSpec:
    """One figure of the report: its number, file stem, title, plot and caption."""

    number: int
    stem: str
    title: str
    plot: Callable[[ReportData], Figure]
    caption: Callable[[ReportData], str]
    paper: bool = True  # one of the paper's Figures 1-17


#: Figures 1-4: (number, stem, title, rows of (column, y label, reference column), heading).
RESPONSES = (
    (1, "velocity_altitude", "Velocity and altitude",
     [("V", "V [m/s]", "V_ref"), ("h", "h [m]", "h_ref")], "velocity and altitude responses"),
    (2, "tracking_errors", "Tracking errors",
     [("e_V", "e_V = V − V_ref [m/s]", None), ("e_h", "e_h = h − h_ref [m]", None)],
     "tracking errors"),
    (3, "controls", "Throttle and elevator",
     [("eta_c", "throttle η_c [–]", None), ("delta_e", "elevator δ_e [deg]", None)],
     "control inputs"),
    (4, "alpha_gamma", "Angle of attack and flight-path angle",
     [("alpha", "angle of attack α [deg]", None), ("gamma", "flight-path angle γ [deg]", None)],
     "angle of attack and flight-path angle"),
)
#: Figures 5-17, one per net: (first number, stem part, title, plot, caption, nets).
PER_NET = (
    (5, "rbf", "RBF approximation of {}", _approximation, caption_net, NET_NAMES),
    (12, "weights", "Adaptive weights of {}", _weights, caption_weights, VELOCITY_NETS),
    (15, "variants", "Width and centre variants, {}", _variants, caption_variants, VELOCITY_NETS),
)

FIGURES: tuple[FigureSpec, ...] = (
    *(FigureSpec(n, f"fig{n:02d}_{stem}", title,
                 styled(partial(_responses, rows=rows,
                                title=f"Figure {n}: {heading} (RBF-DSC)")),
                 partial(caption_response, what=f"fig{n:02d}"))
      for n, stem, title, rows, heading in RESPONSES),
    *(FigureSpec(first + i, f"fig{first + i:02d}_{stem}_{net}", title.format(NET_LABEL[net]),
                 styled(partial(plot, net=net, number=first + i)), partial(caption, net=net))
      for first, stem, title, plot, caption, nets in PER_NET for i, net in enumerate(nets)),
    FigureSpec(18, "fig18_lyapunov", "Lyapunov function per channel", plot_lyapunov,
               caption_lyapunov, paper=False),
    FigureSpec(19, "fig19_controllers", "Three controllers: tracking errors", plot_controllers,
               partial(caption_controllers, zoom=False), paper=False),
    FigureSpec(20, "fig20_after_switch", "Three controllers after the switch", plot_after_switch,
               partial(caption_controllers, zoom=True), paper=False),
    FigureSpec(21, "fig21_rbf_error", "RBF approximation error per net", plot_rbf_error,
               caption_rbf_error, paper=False),
)
