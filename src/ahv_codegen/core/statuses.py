"""A run's status, defined once: what metrics.json says, and what campaigns and margins count
and rank by."""

from __future__ import annotations

#: From best to worst.
STATUSES = ("ok", "oscillating", "lost", "diverged")


def run_status(diverged: bool, lost: bool, oscillating: bool) -> str:
    """The worst status that holds (diverged over lost over oscillating over ok)."""
    return "diverged" if diverged else "lost" if lost else "oscillating" if oscillating else "ok"
