"""What the report's figures and captions share: units, the style, colours and labels."""

from __future__ import annotations

import math

from ..core import controllers
from .data import NET_NAMES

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
#: the line at the time the uncertainty switches on
SWITCH_STYLE = {"color": "0.45", "linestyle": ":", "linewidth": 1.0}
T_LABEL = "t [s]"
COMPONENTS = 4  # weight components drawn over time (the largest at the end)
NET_LABEL = {n: f"f_{n[0]}{n[1]}" for n in NET_NAMES}
ROW_TEXT = {"V": ("V [m/s]", "velocity V"), "h": ("h [m]", "altitude h")}


def paper_row_text(name: str) -> str:
    """The paper's Table 5 row a controller stands beside, saying so where it is another
    scheme (rbf-dsc-nodamp: ref. [22]'s design is not available, only its numbers)."""
    row = controllers.spec(name).paper
    if row is None:
        return "not in the paper"
    if row.same_scheme:
        return row.name
    return f"the paper's row \"{row.name}\", another scheme, not reproduced here"


def pct(delta: float) -> str:
    """0.2 -> '20 %'."""
    return f"{delta:.0%}".replace("%", " %")
