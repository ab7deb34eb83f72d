"""The margin's figure (DIR/margin.png): how many sign corners fail at each Delta tried, by
status, with the margin's bracket and the trim ceiling, all read from the margin report (the
dictionary margin.json holds), so the figure says what the file says."""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any, Mapping

from ..core.atomic import write_atomic
from ..core.statuses import STATUSES

FIGURE_FILE = "margin.png"
COLOURS = {"ok": "tab:green", "oscillating": "tab:orange", "lost": "tab:purple",
           "diverged": "tab:red"}


def margin_figure(report: Mapping[str, Any]) -> Any:
    """A matplotlib Figure (no pyplot): corners per status against Delta, bracket and ceiling."""
    from matplotlib.figure import Figure

    tried = sorted(report["tried"], key=lambda t: t["delta"])
    deltas = [t["delta"] for t in tried]
    fig = Figure(figsize=(8.0, 4.2), layout="constrained")
    ax = fig.subplots()
    for kind in STATUSES:
        counts = [t["status_counts"][kind] for t in tried]
        (line,) = ax.plot(deltas, counts, marker="o", color=COLOURS[kind], label=kind)
        line.set_gid(f"status_{kind}")
    spans = [("delta_margin", "margin (largest Delta seen to hold)", "-"),
             ("upper_bound", "smallest Delta seen to fail", "--")]
    for key, text, style in spans:
        if report[key] is not None:
            ax.axvline(report[key], color="0.2", linestyle=style, linewidth=1.0,
                       label=f"{text}: {report[key]:g}").set_gid(key)
    ceiling = report["trim_ceiling"]
    if ceiling["delta_ceiling"] is not None:
        ax.axvline(ceiling["delta_ceiling"], color="tab:blue", linestyle=":", linewidth=1.2,
                   label=f"trim ceiling: {ceiling['statement']}").set_gid("trim_ceiling")
    ax.set_xlabel("Delta (relative uncertainty of every parameter) [–]")
    ax.set_ylabel("sign corners [–]")
    ax.set_title(f"{report['controller']} on {report['scenario']}: {report['statement']}",
                 loc="left", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    return fig


def write_margin_figure(folder: Path, report: Mapping[str, Any]) -> Path:
    """DIR/margin.png, renamed into place."""
    buffer = io.BytesIO()
    margin_figure(report).savefig(buffer, format="png", dpi=110, metadata={"Software": None})
    path = folder / FIGURE_FILE
    write_atomic(path, buffer.getvalue())
    return path
