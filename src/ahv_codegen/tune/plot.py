"""The convergence plot of a tune, drawn from its history rows (nothing computed here)."""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any, Mapping, Sequence


def convergence_png(rows: Sequence[Mapping[str, Any]], path: Path) -> Path:
    """Every candidate's score by generation and the best so far, log scale (failed runs rank
    above 1e6: the band where a candidate still loses a run)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..core.atomic import write_atomic

    gens = [r["generation"] for r in rows]
    scores = [r["score"] for r in rows]
    best, low = [], float("inf")
    for s in scores:
        low = min(low, s)
        best.append(low)
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    ax.scatter(gens, scores, s=10, alpha=0.5, label="candidates")
    ax.step(gens, best, where="post", color="C3", label="best so far")
    ax.set_yscale("log")
    ax.set_xlabel("generation (0: the start point)")
    ax.set_ylabel("score (>= 1e6: a run failed)")
    ax.legend()
    ax.grid(True, which="both", alpha=0.3)
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=120, bbox_inches="tight")
    plt.close(fig)
    write_atomic(path, buffer.getvalue())
    return path
