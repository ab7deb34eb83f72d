"""The report's figures: one plotting function per figure, each reading a `ReportData`.

Step (2) of the report. Nothing here simulates: every function takes the computed
`ReportData` (report_data.py) and returns a matplotlib Figure, built without pyplot (no global
state; saving uses the Agg and PDF canvases). Every line drawn from a run carries a gid
"<run key>|<what>" (a log column, "theta_<net>[<k>]" for a weight component, "final_<net>" for
the final weights) so a test can read the data back and compare it with the run. Columns shown
in other units than the log's are listed in SCALE.

`FIGURES` lists the figures in the report's order, each with its file stem, its title and a
caption written from the data.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np
from matplotlib import rc_context
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from ..core import controllers
from ..derive.loop_layout import NET_NAMES
from .data import (CONTROLLERS, DELTAS, DENSE_S, NET_TERMS, SPARSE_ROWS, VARIANT_DELTA,
                          VARIANT_FACTORS, ApproxError, ReportData, Run, approx_errors, run_key)

DEG = 180.0 / math.pi
#: the traditional DSC (no RBF nets) whose steady errors the paper's controller removes
NO_RBF = next(c.name for c in controllers.CONTROLLERS if not c.use_rbf)
#: Log columns drawn in other units: column -> factor from the log's SI unit.
SCALE = {"alpha": DEG, "gamma": DEG, "delta_e": DEG}

STYLE = {
    "font.size": 9, "axes.titlesize": 9.5, "axes.labelsize": 9, "legend.fontsize": 8,
    "xtick.labelsize": 8, "ytick.labelsize": 8, "axes.grid": True, "grid.alpha": 0.3,
    "grid.linewidth": 0.6, "lines.linewidth": 1.2, "legend.framealpha": 0.85,
    "axes.spines.top": False, "axes.spines.right": False,
    "figure.dpi": 100, "axes.formatter.useoffset": False,
    "axes.formatter.limits": (-4, 6),
}
DELTA_COLOURS = {0.1: "tab:blue", 0.2: "tab:red"}
VARIANT_LABELS = {"narrow": "width −30 %, centres +30 %", "wide": "width +30 %, centres −30 %"}
TRUE_STYLE = {"color": "black", "linewidth": 1.6, "alpha": 0.8}
REF_STYLE = {"color": "black", "linestyle": "--", "linewidth": 1.0}
T_LABEL = "t [s]"
COMPONENTS = 4  # weight components drawn over time (the largest at the end)
NET_LABEL = {n: f"f_{n[0]}{n[1]}" for n in NET_NAMES}
ROW_TEXT = {"V": ("V [m/s]", "velocity V"), "h": ("h [m]", "altitude h")}


def pct(delta: float) -> str:
    """0.2 -> '20 %'."""
    return f"{delta:.0%}".replace("%", " %")


def _figure(width: float, height: float) -> Figure:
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


def _switch(ax: Axes, data: ReportData, label: bool = True) -> None:
    """Mark the time the parameter uncertainty switches on (a legend entry if label)."""
    ax.axvline(data.t_switch, color="0.45", linestyle=":", linewidth=1.0, zorder=0,
               label=f"Δ switched on (t = {data.t_switch:g} s)" if label else "_nolegend_")


def _legend(ax: Axes, **kwargs) -> None:
    """A legend with its entries sorted by label (Δ = 10 % before Δ = 20 %)."""
    handles, labels = ax.get_legend_handles_labels()
    order = sorted(range(len(labels)), key=lambda i: labels[i])
    ax.legend([handles[i] for i in order], [labels[i] for i in order], loc="best", **kwargs)


def _finish(fig: Figure, title: str) -> Figure:
    fig.suptitle(title, fontsize=10.5)
    return fig


def styled(plot: Callable[..., Figure]) -> Callable[..., Figure]:
    """Build the figure under the report's one style."""
    def wrapped(*args, **kwargs) -> Figure:
        with rc_context(STYLE):
            return plot(*args, **kwargs)
    wrapped.__name__ = plot.__name__
    wrapped.__doc__ = plot.__doc__
    return wrapped


# ------------------------------------------------------------------ Figures 1-4: responses

def _responses(data: ReportData, rows: list[tuple[str, str, str | None]], title: str) -> Figure:
    """Rows of (column, y label, reference column) for the rbf-dsc runs at both Deltas."""
    fig = _figure(7.5, 2.4 * len(rows))
    axes = fig.subplots(len(rows), 1, sharex=True)
    for ax, (column, ylabel, ref) in zip(axes, rows):
        for delta in reversed(DELTAS):  # the smaller Delta on top: before the switch they agree
            _line(ax, data.run(controllers.DEFAULT, delta), column, color=DELTA_COLOURS[delta],
                  label=f"Δ = {pct(delta)}")
        if ref:
            _line(ax, data.run(controllers.DEFAULT, DELTAS[-1]), ref, label="reference", **REF_STYLE)
        _switch(ax, data)
        ax.set_ylabel(ylabel)
        _legend(ax)
    axes[-1].set_xlabel(T_LABEL)
    return _finish(fig, title)


@styled
def plot_fig01(data: ReportData) -> Figure:
    """Velocity and altitude with their filtered references."""
    return _responses(data, [("V", "V [m/s]", "V_ref"), ("h", "h [m]", "h_ref")],
                      "Figure 1: velocity and altitude responses (RBF-DSC)")


@styled
def plot_fig02(data: ReportData) -> Figure:
    """Tracking errors."""
    return _responses(data, [("e_V", "e_V = V − V_ref [m/s]", None),
                             ("e_h", "e_h = h − h_ref [m]", None)],
                      "Figure 2: tracking errors (RBF-DSC)")


@styled
def plot_fig03(data: ReportData) -> Figure:
    """Throttle and elevator commands."""
    return _responses(data, [("eta_c", "throttle η_c [–]", None),
                             ("delta_e", "elevator δ_e [deg]", None)],
                      "Figure 3: control inputs (RBF-DSC)")


@styled
def plot_fig04(data: ReportData) -> Figure:
    """Angle of attack and flight-path angle."""
    return _responses(data, [("alpha", "angle of attack α [deg]", None),
                             ("gamma", "flight-path angle γ [deg]", None)],
                      "Figure 4: angle of attack and flight-path angle (RBF-DSC)")


# ------------------------------------------------------------------ Figures 5-11: RBF nets

def _net_ylabel(net: str) -> str:
    term, unit = NET_TERMS[net]
    return f"{NET_LABEL[net]}: mismatch in {term} [{unit}]"


def _approximation(data: ReportData, net: str, number: int) -> Figure:
    """Left: the whole run; right: the settled window the approximation error is measured on."""
    fig = _figure(10.0, 5.0)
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
                _switch(ax, data)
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
    return _finish(fig, f"Figure {number}: RBF approximation of {NET_LABEL[net]} "
                        f"(true minus nominal {term})")


@styled
def plot_fig05(data: ReportData) -> Figure:
    """Net v1 against its true term."""
    return _approximation(data, "v1", 5)


@styled
def plot_fig06(data: ReportData) -> Figure:
    """Net v2 against its true term."""
    return _approximation(data, "v2", 6)


@styled
def plot_fig07(data: ReportData) -> Figure:
    """Net v3 against its true term."""
    return _approximation(data, "v3", 7)


@styled
def plot_fig08(data: ReportData) -> Figure:
    """Net h1 against its true term."""
    return _approximation(data, "h1", 8)


@styled
def plot_fig09(data: ReportData) -> Figure:
    """Net h2 against its true term."""
    return _approximation(data, "h2", 9)


@styled
def plot_fig10(data: ReportData) -> Figure:
    """Net h3 against its true term."""
    return _approximation(data, "h3", 10)


@styled
def plot_fig11(data: ReportData) -> Figure:
    """Net h4 against its true term."""
    return _approximation(data, "h4", 11)


# ------------------------------------------------------------------ Figures 12-14: weights

def largest_components(run: Run, net: str, count: int = COMPONENTS) -> list[int]:
    """Indices of the weights largest in magnitude at the end of run, largest first."""
    final = np.abs(run.final_weights(net))
    return [int(k) for k in np.argsort(-final, kind="stable")[:count]]


def _centre_text(run: Run, net: str, k: int) -> str:
    c = run.centre_coords(net)[k]
    return f"θ[{k}] at ({', '.join(f'{v:+.1f}' for v in c)})"


def _weights(data: ReportData, net: str, number: int) -> Figure:
    fig = _figure(10.0, 5.6)
    grid = fig.add_gridspec(2, 2, width_ratios=(1.55, 1.0))
    ax_norm = fig.add_subplot(grid[0, 0])
    ax_comp = fig.add_subplot(grid[1, 0], sharex=ax_norm)
    ax_final = fig.add_subplot(grid[:, 1])
    for delta in reversed(DELTAS):
        run = data.run(controllers.DEFAULT, delta)
        _line(ax_norm, run, f"wnorm_{net}", color=DELTA_COLOURS[delta], label=f"Δ = {pct(delta)}")
    ax_norm.set_ylabel(f"|θ_{net}| [–]")
    ax_norm.set_title("(a) weight norm |θ| (from the log)", loc="left")
    _switch(ax_norm, data)
    _legend(ax_norm)

    big = data.run(controllers.DEFAULT, DELTAS[-1])
    palette = ["tab:purple", "tab:brown", "tab:cyan", "tab:olive", "tab:pink", "tab:gray"]
    for colour, k in zip(palette, largest_components(big, net)):
        for delta, dash in zip(DELTAS, (":", "-")):
            run = data.run(controllers.DEFAULT, delta)
            (line,) = ax_comp.plot(run.weight_t, run.weights(net)[:, k], color=colour,
                                   linestyle=dash, linewidth=1.0 if dash == ":" else 1.2,
                                   label=_centre_text(run, net, k) if delta == DELTAS[-1] else None)
            line.set_gid(f"{run.key}|theta_{net}[{k}]")
    ax_comp.plot([], [], color="0.3", linestyle="-", label=f"solid: Δ = {pct(DELTAS[-1])}")
    ax_comp.plot([], [], color="0.3", linestyle=":", label=f"dotted: Δ = {pct(DELTAS[0])}")
    ax_comp.set_ylabel("θ component [–]")
    ax_comp.set_xlabel(T_LABEL)
    ax_comp.set_title(f"(b) the {COMPONENTS} largest components (centre in normalised inputs)",
                      loc="left")
    ax_comp.legend(loc="best", ncols=2, fontsize=7)
    _switch(ax_comp, data, label=False)

    _final_weights(ax_final, fig, data, net)
    return _finish(fig, f"Figure {number}: adaptive weights θ of net {NET_LABEL[net]} "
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


@styled
def plot_fig12(data: ReportData) -> Figure:
    """Weights of net v1 over time."""
    return _weights(data, "v1", 12)


@styled
def plot_fig13(data: ReportData) -> Figure:
    """Weights of net v2 over time."""
    return _weights(data, "v2", 13)


@styled
def plot_fig14(data: ReportData) -> Figure:
    """Weights of net v3 over time."""
    return _weights(data, "v3", 14)


# ------------------------------------------------------------------ Figures 15-17: variants

def _variants(data: ReportData, net: str, number: int) -> Figure:
    fig = _figure(10.0, 5.2)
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
        _switch(top, data)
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
    return _finish(fig, f"Figure {number}: RBF approximation of {NET_LABEL[net]} with other "
                        f"widths and centre counts (Δ = {pct(VARIANT_DELTA)})")


@styled
def plot_fig15(data: ReportData) -> Figure:
    """Net v1 with the structural variants."""
    return _variants(data, "v1", 15)


@styled
def plot_fig16(data: ReportData) -> Figure:
    """Net v2 with the structural variants."""
    return _variants(data, "v2", 16)


@styled
def plot_fig17(data: ReportData) -> Figure:
    """Net v3 with the structural variants."""
    return _variants(data, "v3", 17)


# ------------------------------------------------------------------ beyond the paper

@styled
def plot_lyapunov(data: ReportData) -> Figure:
    """The computable Lyapunov parts L_v, L_h on a log scale."""
    fig = _figure(7.5, 4.8)
    axes = fig.subplots(2, 1, sharex=True)
    for ax, column, text in zip(axes, ("L_v", "L_h"), ("velocity", "altitude")):
        for delta in reversed(DELTAS):
            _line(ax, data.run(controllers.DEFAULT, delta), column, color=DELTA_COLOURS[delta],
                  label=f"Δ = {pct(delta)}")
        ax.set_yscale("log", nonpositive="mask")
        ax.set_ylim(bottom=_log_floor(data, column))
        ax.set_ylabel(f"{column} [SI, mixed]")
        ax.set_title(f"{text} channel: ½ Σ (surface² + filter error²)", loc="left")
        _switch(ax, data)
        _legend(ax)
    axes[-1].set_xlabel(T_LABEL)
    return _finish(fig, "Figure 18: Lyapunov function of each channel (seed eq. 30, L1 + L2)")


def _log_floor(data: ReportData, column: str) -> float:
    """A decade below the smallest value after the first logged row (L starts at ~0)."""
    values = np.concatenate([data.run(controllers.DEFAULT, d)[column][1:] for d in DELTAS])
    positive = values[values > 0]
    return float(positive.min()) / 10 if positive.size else 1e-12


def _controllers(data: ReportData, title: str, t_from: float | None) -> Figure:
    fig = _figure(10.0, 5.2)
    axes = fig.subplots(2, len(DELTAS), sharex=True, sharey="row")
    for col, delta in enumerate(DELTAS):
        for row, (column, ylabel) in enumerate((("e_V", "e_V [m/s]"), ("e_h", "e_h [m]"))):
            ax = axes[row, col]
            for controller in CONTROLLERS:
                _line(ax, data.run(controller, delta), column, t_from=t_from,
                      color=controllers.spec(controller).colour, label=controllers.spec(controller).label,
                      linewidth=1.4 if controller == controllers.DEFAULT else 1.1)
            _switch(ax, data, label=row == 0)
            if row == 0:
                ax.set_title(f"Δ = {pct(delta)}", loc="left")
            if col == 0:
                ax.set_ylabel(ylabel)
            if row == 1:
                ax.set_xlabel(T_LABEL)
    axes[0, 0].legend(loc="best")
    if t_from is not None:
        axes[0, 0].set_xlim(t_from, data.t_final)
    return _finish(fig, title)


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
    fig = _figure(7.5, 3.4)
    ax = fig.subplots()
    nets = [n for n in NET_NAMES if all(errors[run_key(controllers.DEFAULT, d), n].normalised
                                        for d in DELTAS)]
    x = np.arange(len(nets))
    width = 0.38
    for i, delta in enumerate(DELTAS):
        key = run_key(controllers.DEFAULT, delta)
        values = [errors[key, n].value for n in nets]
        bars = ax.bar(x + (i - 0.5) * width, values, width, color=DELTA_COLOURS[delta],
                      label=f"Δ = {pct(delta)}")
        for bar, net in zip(bars, nets):
            bar.set_gid(f"{key}|normalised_error_{net}")
        ax.bar_label(bars, fmt="%.2g", fontsize=7, padding=1)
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
    ax.margins(y=0.15)
    ax.legend(loc="upper center", ncols=2)
    return _finish(fig, "Figure 21: RBF approximation error after convergence (RBF-DSC)")


# ------------------------------------------------------------------ captions

def _verdict(e: ApproxError) -> str:
    if not e.normalised:
        return "has nothing to follow but zero; what it outputs is its error"
    if e.value <= 0.1:
        return "follows its term closely"
    if e.value <= 0.5:
        return "follows the trend of its term with a visible error"
    return "does not follow its term"


def _err_text(data: ReportData, net: str, end: bool = False) -> str:
    errors = approx_errors(data, nets=(net,), end=end)
    parts = []
    for d in DELTAS:
        e = errors[run_key(controllers.DEFAULT, d), net]
        parts.append(f"{e.value:.3g} at Δ = {pct(d)}" if e.normalised else
                     f"{e.value:.3g} {NET_TERMS[net][1]} (absolute) at Δ = {pct(d)}")
    return ", ".join(parts)


_NET_NOTES = {
    "h1": "For this model the true term is exactly zero: h' = V sin γ holds no uncertain "
          "parameter, so the nominal and the true h' agree and the error cannot be normalised "
          "(the absolute RMS of the output is given instead). What the net outputs it learns "
          "from its tracking surface alone (the net absorbs the DSC filter lag and the "
          "couplings of the channel), and a slow adaptation gain with a strong leakage keeps it "
          "small and pulls it back towards zero. ",
    "h3": "The altitude nets learn slowly by design in this tuning (adaptation gains 0.1-0.5 "
          "against 10 for the velocity nets: fast h3/h4 nets chase the short-period motion and "
          "set up an elevator limit cycle in some sign corners). The h3 net is the slowest to "
          "settle: after the switch it overshoots to {overshoot} times the true term (Δ = "
          "{deltas}) and then approaches it over tens of seconds, so over the measuring window "
          "it does not follow its term, and at the end of the run it still differs from it. ",
}


def _overshoot(data: ReportData, net: str) -> str:
    """Peak |RBF output| after the switch over |true term| at the end, per Delta."""
    ratios = []
    for d in DELTAS:
        run = data.run(controllers.DEFAULT, d)
        after = run["t"] >= data.t_switch
        final = abs(float(np.mean(run[f"true_{net}"][run["t"] >= data.end_window[0]])))
        peak = float(np.max(np.abs(run[f"rbf_{net}"][after])))
        ratios.append(f"{peak / final:.1f}" if final > 0 else "inf")
    return " / ".join(ratios)


def _caption_net(data: ReportData, net: str) -> str:
    errors = approx_errors(data, nets=(net,))
    worst = max((errors[run_key(controllers.DEFAULT, d), net] for d in DELTAS), key=lambda e: e.value)
    term, unit = NET_TERMS[net]
    return (f"Output of the RBF net {NET_LABEL[net]} (dashed) against the exact term it "
            f"approximates (black): the true minus the nominal {term} along the trajectory, in "
            f"{unit}, zero until the uncertainty switches on at t = {data.t_switch:g} s. "
            f"Top Δ = {pct(DELTAS[0])}, bottom Δ = {pct(DELTAS[1])}; left the whole run, "
            f"right the window after convergence (t ≥ {data.window[0]:g} s) with its own y "
            "scale, so that even a small offset is visible. Before the switch the net already "
            "outputs something: during the initial transient it learns whatever reduces its "
            "tracking surface, which includes the DSC filter lag. "
            + _NET_NOTES.get(net, "").format(overshoot=_overshoot(data, net),
                                             deltas=" / ".join(pct(d) for d in DELTAS))
            + f"After convergence the net {_verdict(worst)}: "
            + (f"RMS(RBF − true) / RMS(true) over t in [{data.window[0]:g}, {data.window[1]:g}] "
               f"s is {_err_text(data, net)}; over the last "
               f"{data.end_window[1] - data.end_window[0]:g} s (same denominator) "
               if worst.normalised else
               f"RMS(RBF − true) over t in [{data.window[0]:g}, {data.window[1]:g}] s is "
               f"{_err_text(data, net)}; over the last "
               f"{data.end_window[1] - data.end_window[0]:g} s ")
            + f"{_err_text(data, net, end=True)}.")


def _caption_weights(data: ReportData, net: str) -> str:
    big = data.run(controllers.DEFAULT, DELTAS[-1])
    n = len(big.final_weights(net))
    shape = ("a line of centres over the normalised input" if big.centre_coords(net).shape[1] == 1
             else f"a {math.isqrt(n)} x {math.isqrt(n)} grid over its two normalised inputs "
                  "(colour and number: the weight)")
    t = big["t"]
    start = np.searchsorted(t, data.window[0])
    norm = big[f"wnorm_{net}"]
    i = NET_NAMES.index(net)
    gamma, leak = big.scenario["rbf"]["gamma"][i], big.scenario["rbf"]["leak"][i]
    every = big.scenario["log_interval"]
    drift = (f"Over t in [{data.window[0]:g}, {data.window[1]:g}] s the norm goes from "
             f"{norm[start]:.3g} to {norm[-1]:.3g} at Δ = {pct(DELTAS[-1])}: the weights are "
             "not constant there but drift slowly under the σ-modification leakage (time "
             f"constant 1 / (γ · leak) = {1 / (gamma * leak):.0f} s), while the net's output "
             "stays on the true term (Figures 5-7): the trajectory visits a small part of the "
             "input space, so many weight vectors give the same output along it.")
    return (f"The {n} adaptive weights θ of the velocity net {NET_LABEL[net]} (dimensionless) "
            "in the RBF-DSC runs. (a) Their norm |θ|, logged with the run. (b) The "
            f"{COMPONENTS} components largest at the end of the Δ = {pct(DELTAS[-1])} run, "
            f"over time, solid Δ = {pct(DELTAS[-1])} and dotted Δ = {pct(DELTAS[0])} (the "
            "two runs are identical before the switch); the legend gives each component's "
            "centre in normalised input units. The log holds only the norm, so the components "
            "come from a replay of the same run in short chunks: the compiled driver carries "
            "its whole state across calls, so the trajectory is the same, and the weights are "
            f"read between chunks (every {every:g} s for {DENSE_S:g} s after the start and "
            f"after the switch, every {every * SPARSE_ROWS:g} s elsewhere). (c) The weights at "
            f"the end of the run per centre, {shape}. Notice the fast transient in the first "
            f"seconds and right after the switch at t = {data.t_switch:g} s, which settles "
            "within a few seconds. " + drift)


def _caption_variants(data: ReportData, net: str) -> str:
    v = data.variants
    i = NET_NAMES.index(net)
    errors = approx_errors(data, nets=(net,),
                           keys=[run_key(controllers.DEFAULT, VARIANT_DELTA, name) for name in v]
                           + [run_key(controllers.DEFAULT, VARIANT_DELTA)])
    default = errors[run_key(controllers.DEFAULT, VARIANT_DELTA), net]
    text = "; ".join(
        f"{VARIANT_LABELS[name]} ({v[name]['centres'][i]} centres, "
        f"width {v[name]['width'][i]:.3g}): "
        f"{errors[run_key(controllers.DEFAULT, VARIANT_DELTA, name), net].value:.3g}" for name in v)
    base_run = data.run(controllers.DEFAULT, VARIANT_DELTA)
    return (f"The velocity net {NET_LABEL[net]} at Δ = {pct(VARIANT_DELTA)} with the paper's "
            "structural perturbations, applied to the three velocity nets (the altitude nets "
            "keep their default): (a) Gaussian width −30 % with 30 % more centres, (b) width "
            "+30 % with 30 % fewer centres. Centre counts are rounded to what a net admits: "
            "1-D nets round(factor · N), 2-D nets the nearest square grid round(sqrt(factor · "
            "N))² (9 → 12 / 6 centres, 25 = 5 x 5 → 36 = 6 x 6 / 16 = 4 x 4); the centres "
            "always span the same range. Top: true term (black), default net (dashed) and the "
            f"variant (dotted), whole run, in {NET_TERMS[net][1]}; bottom: each net's "
            f"approximation error after convergence (t ≥ {data.window[0]:g} s). Normalised RMS "
            f"error there: default ({base_run.scenario['rbf']['centres'][i]} centres, width "
            f"{base_run.scenario['rbf']['width'][i]:g}) {default.value:.3g}; {text}. Unlike the "
            "paper, which reports distortion (a) and oscillation (b), both variants stay close "
            "to the default here: since the spacing of the centres changes roughly as the "
            "width does, the overlap of neighbouring Gaussians barely changes.")


def _caption_lyapunov(data: ReportData) -> str:
    parts = []
    for column in ("L_v", "L_h"):
        values = []
        for d in DELTAS:
            run = data.run(controllers.DEFAULT, d)
            values.append(float(np.max(run[column][run["t"] >= data.window[0]])))
        parts.append(f"max {column} = " + " / ".join(f"{x:.2g}" for x in values))
    return ("The computable part of the Lyapunov function of seed eq. 30 for each channel of "
            "the RBF-DSC runs, on a log scale: L_v = ½ (s1² + s2² + s3² + y2² + y3²) with the "
            "tracking surfaces s_i and the DSC filter errors y_i, and L_h likewise with the four "
            "altitude surfaces and three filter errors; mixed SI units (s1 in m/s, s2 in m/s², "
            "...). The weight term of eq. 30 needs the unknown ideal weights and is left out. L "
            "starts at zero (up to rounding; the y axis starts a decade below its smallest later "
            "value), jumps with the reference steps, decays by orders of magnitude, jumps again "
            f"at the switch (t = {data.t_switch:g} s, dotted) and settles into a small bounded "
            "set, as the theorem states. It does not decay to zero after the switch: the nets "
            f"leave a small residual. Over t in [{data.window[0]:g}, {data.window[1]:g}] s, at "
            f"Δ = {' / '.join(pct(d) for d in DELTAS)}: " + "; ".join(parts) + ".")


def _steady(run: Run, column: str, data: ReportData) -> float:
    t = run["t"]
    return float(np.mean(run[column][t >= data.end_window[0]]))


def _caption_controllers(data: ReportData, zoom: bool) -> str:
    last = data.end_window[1] - data.end_window[0]
    steady = "; ".join(
        f"Δ = {pct(d)}: " + ", ".join(
            f"{c} {_steady(data.run(c, d), 'e_V', data):.2g} m/s / "
            f"{_steady(data.run(c, d), 'e_h', data):.2g} m" for c in (NO_RBF, controllers.DEFAULT))
        for d in DELTAS)
    m = {c: data.run(c, DELTAS[-1]).metrics for c in CONTROLLERS}
    after = ", ".join(f"{c} {m[c]['rms_V_after']:.2g} m/s / {m[c]['rms_h_after']:.2g} m"
                      for c in CONTROLLERS)
    start = (f"The tracking errors of Figure 19 from t = {data.zoom_from:g} s, just before the "
             "parameter switch, to the end, with the y axes scaled to this window."
             if zoom else
             "The tracking errors e_V [m/s] (top) and e_h [m] (bottom) of the three "
             "controllers: traditional DSC (`dsc`, no RBF nets), RBF-DSC without the nonlinear "
             "damping terms (`rbf-dsc-nodamp`, the scheme of the paper's reference [22] in "
             "Table 5) and the paper's RBF-DSC (`rbf-dsc`); left Δ = "
             f"{pct(DELTAS[0])}, right Δ = {pct(DELTAS[1])}.")
    return (start + " After the switch DSC keeps steady errors (the means below), which the "
            "RBF nets remove, and the damping terms shrink the oscillating transients of the "
            f"undamped RBF-DSC. Mean error over the last {last:g} s (V / h): {steady}. RMS "
            f"error after the switch at Δ = {pct(DELTAS[-1])} (V / h): {after}.")


def _caption_rbf_error(data: ReportData) -> str:
    return ("For each net of the RBF-DSC runs, the RMS of (RBF output − true term) over t in "
            f"[{data.window[0]:g}, {data.window[1]:g}] s (after convergence), divided by the RMS "
            "of the true term there, on a log scale (value on each bar); 1 (dashed) means an "
            "error as large as the term. A net whose true term is identically zero (h1 for "
            "this model) cannot be normalised: it is left out of the bars and its absolute RMS "
            "output is given under the axis. " + _groups(data)
            + " The numbers are also in the table at the top.")


def _groups(data: ReportData) -> str:
    """Which nets follow their terms, in words, from the errors at the larger Delta."""
    errors = approx_errors(data)
    key = run_key(controllers.DEFAULT, DELTAS[-1])
    groups: dict[str, list[str]] = {}
    for net in NET_NAMES:
        e = errors[key, net]
        if e.normalised:
            groups.setdefault(_verdict(e), []).append(NET_LABEL[net])
    def plural(verdict: str, count: int) -> str:
        if count == 1:
            return verdict
        return (verdict.replace("follows", "follow").replace("does not follow", "do not follow")
                .replace("its term", "their terms"))

    return (f"At Δ = {pct(DELTAS[-1])}: "
            + "; ".join(f"{', '.join(nets)} {plural(verdict, len(nets))}"
                        for verdict, nets in groups.items()) + ".")


def _settled(run: Run, column: str, t0: float, t1: float) -> float:
    t = run["t"]
    return float(np.mean(run[column][(t >= t0) & (t < t1)]))


def _limits(data: ReportData) -> str:
    low, high = data.run(controllers.DEFAULT, DELTAS[-1]).scenario["limits"]["delta_e"]
    return f"[{low * DEG:.3g}, {high * DEG:.3g}]"


def _all_up(data: ReportData) -> bool:
    """Whether every parameter moves by +Delta (the paper scenario's default signs)."""
    return all(x == 1.0 for x in data.run(controllers.DEFAULT, DELTAS[-1]).scenario["uncertainty"]["signs"])


def _caption_response(data: ReportData, what: str) -> str:
    m = {d: data.run(controllers.DEFAULT, d).metrics for d in DELTAS}
    before = (max(0.0, data.t_switch - 5.0), data.t_switch)
    end = data.end_window

    def moved(column: str, scale: float = 1.0, unit: str = "") -> str:
        first = _settled(data.run(controllers.DEFAULT, DELTAS[0]), column, *before) * scale
        lasts = [_settled(data.run(controllers.DEFAULT, d), column, *end) * scale for d in DELTAS]
        return (f"from {first:.3g}{unit} before the switch to "
                + " / ".join(f"{x:.3g}" for x in lasts) + f"{unit} at the end")

    def swing(column: str) -> str:
        values = []
        for d in DELTAS:
            run = data.run(controllers.DEFAULT, d)
            t = run["t"]
            values.append(float(np.max(np.abs(run[column][(t >= data.t_switch)
                                                          & (t <= data.t_switch + 1)]))) * DEG)
        return " / ".join(f"{v:.2g}" for v in values)

    deltas = " / ".join(pct(d) for d in DELTAS)
    texts = {
        "fig01": ("Velocity V [m/s] (top) and altitude h [m] (bottom) of the RBF-DSC closed loop "
                  f"at Δ = {pct(DELTAS[0])} and {pct(DELTAS[1])}, with the filtered references "
                  "(dashed): 50 m/s and 50 m steps through 0.02 / (s² + 0.3 s + 0.02), from trim "
                  f"at Mach 15. The uncertainty switches on at t = {data.t_switch:g} s (dotted "
                  "line). At this scale the responses lie on the reference, without overshoot; "
                  "Figure 2 shows the differences."),
        "fig02": ("Tracking errors e_V = V − V_ref [m/s] (top) and e_h = h − h_ref [m] (bottom) "
                  "of RBF-DSC; the runs are identical before the switch (the curves coincide). "
                  "Peak |e| over the whole run: "
                  + "; ".join(f"Δ = {pct(d)}: {m[d]['max_abs_V']:.2g} m/s and "
                              f"{m[d]['max_abs_h']:.2g} m" for d in DELTAS)
                  + "; after the switch: "
                  + "; ".join(f"{m[d]['max_abs_V_after']:.2g} m/s and "
                              f"{m[d]['max_abs_h_after']:.2g} m" for d in DELTAS)
                  + " (the paper: V below 0.05 / 0.08, h below 0.02 / 0.05 at 10 / 20 %). "
                  "The velocity error is largest with the start of the reference step and "
                  "after the switch; the altitude error is largest right after the switch and "
                  "decays over some 40 s as the slow altitude nets learn."),
        "fig03": ("Throttle command η_c [–] (top) and elevator δ_e [deg] (bottom) of RBF-DSC. "
                  "The switch is a step in all six parameters at once; the elevator answers "
                  f"with a swing of up to {swing('delta_e')} deg (Δ = {deltas}) lasting a few "
                  "tenths of a second (the log samples it every "
                  f"{data.run(controllers.DEFAULT, DELTAS[-1]).scenario['log_interval']:g} s), within the "
                  f"limits of {_limits(data)} deg; otherwise both commands move smoothly, "
                  "without high-frequency oscillation. The loop settles at a new trim: η_c "
                  f"{moved('eta_c')} (Δ = {deltas}), δ_e {moved('delta_e', DEG, ' deg')}. "
                  "Total variation per second: "
                  + "; ".join(f"Δ = {pct(d)}: {m[d]['tv_eta_c']:.3g} /s (η_c), "
                              f"{m[d]['tv_delta_e'] * DEG:.3g} deg/s (δ_e)" for d in DELTAS)
                  + "."),
        "fig04": ("Angle of attack α [deg] (top) and flight-path angle γ [deg] (bottom) of "
                  "RBF-DSC. γ rises with the climb of the altitude step and returns to zero. "
                  f"After the switch α moves to a new trim, {moved('alpha', DEG, ' deg')} (Δ = "
                  f"{deltas})" + (": with the wing area and the air density both +Δ and the "
                                  "mass +Δ, the lift per unit mass grows by the factor (1 + Δ), "
                                  "so less α holds level flight." if _all_up(data) else ".")),
    }
    return texts[what]


@dataclass(frozen=True)
class FigureSpec:
    """One figure of the report: its number, file stem, title, plot and caption."""

    number: int
    stem: str
    title: str
    plot: Callable[[ReportData], Figure]
    caption: Callable[[ReportData], str]
    paper: bool = True  # one of the paper's Figures 1-17


def _net_spec(number: int, net: str, plot: Callable) -> FigureSpec:
    return FigureSpec(number, f"fig{number:02d}_rbf_{net}",
                      f"RBF approximation of {NET_LABEL[net]}", plot,
                      lambda d: _caption_net(d, net))


FIGURES: tuple[FigureSpec, ...] = (
    FigureSpec(1, "fig01_velocity_altitude", "Velocity and altitude", plot_fig01,
               lambda d: _caption_response(d, "fig01")),
    FigureSpec(2, "fig02_tracking_errors", "Tracking errors", plot_fig02,
               lambda d: _caption_response(d, "fig02")),
    FigureSpec(3, "fig03_controls", "Throttle and elevator", plot_fig03,
               lambda d: _caption_response(d, "fig03")),
    FigureSpec(4, "fig04_alpha_gamma", "Angle of attack and flight-path angle", plot_fig04,
               lambda d: _caption_response(d, "fig04")),
    _net_spec(5, "v1", plot_fig05), _net_spec(6, "v2", plot_fig06),
    _net_spec(7, "v3", plot_fig07), _net_spec(8, "h1", plot_fig08),
    _net_spec(9, "h2", plot_fig09), _net_spec(10, "h3", plot_fig10),
    _net_spec(11, "h4", plot_fig11),
    FigureSpec(12, "fig12_weights_v1", "Adaptive weights of f_v1", plot_fig12,
               lambda d: _caption_weights(d, "v1")),
    FigureSpec(13, "fig13_weights_v2", "Adaptive weights of f_v2", plot_fig13,
               lambda d: _caption_weights(d, "v2")),
    FigureSpec(14, "fig14_weights_v3", "Adaptive weights of f_v3", plot_fig14,
               lambda d: _caption_weights(d, "v3")),
    FigureSpec(15, "fig15_variants_v1", "Width and centre variants, f_v1", plot_fig15,
               lambda d: _caption_variants(d, "v1")),
    FigureSpec(16, "fig16_variants_v2", "Width and centre variants, f_v2", plot_fig16,
               lambda d: _caption_variants(d, "v2")),
    FigureSpec(17, "fig17_variants_v3", "Width and centre variants, f_v3", plot_fig17,
               lambda d: _caption_variants(d, "v3")),
    FigureSpec(18, "fig18_lyapunov", "Lyapunov function per channel", plot_lyapunov,
               _caption_lyapunov, paper=False),
    FigureSpec(19, "fig19_controllers", "Three controllers: tracking errors", plot_controllers,
               lambda d: _caption_controllers(d, False), paper=False),
    FigureSpec(20, "fig20_after_switch", "Three controllers after the switch", plot_after_switch,
               lambda d: _caption_controllers(d, True), paper=False),
    FigureSpec(21, "fig21_rbf_error", "RBF approximation error per net", plot_rbf_error,
               _caption_rbf_error, paper=False),
)
