"""A space that keeps the paper's design rules (SPACE.toml's `design_rules = true`): its box
must not hold a candidate that breaks one (core/design_rules.py), checked before anything runs.

Each rule is monotone in each key it reads (a surface gain breaks it low, a filter high, a
leak and its net's adaptation gain low, the margin r high), so the box keeps a rule iff the
box's worst corner for that rule does: every dimension moving one of the rule's keys at the end
the rule breaks towards, the others anywhere. That corner is checked per rule, so the one rule
coupling two keys (eta_i >= 2 r / gamma_i) is checked with the leak and the gain both low,
which the two ends of each key alone never are. A low end of 0 is checked just above it:
a gain of 0 does not adapt (no rule), one just above it needs a leak above any bound.
"""

from __future__ import annotations

from typing import Any

from ..core import scenario as scenarios
from ..core.design_rules import rules
from .space import Dimension, Space, TuneError, merged

#: How far above a low end of 0 the check looks (a share of the bounds' width).
ABOVE_ZERO = 1e-9


def moves(d: Dimension, key: str) -> bool:
    """Whether dimension d sets the scenario key "section.name[i]" (an entry or its list)."""
    section_name, _, index = key.partition("[")
    return section_name == f"{d.section}.{d.name}" and (
        d.index is None or d.index == int(index.rstrip("]")))


def worst(d: Dimension, end: str) -> float:
    if end == "high":
        return d.hi
    return d.lo if d.lo != 0 else d.lo + ABOVE_ZERO * (d.hi - d.lo)


def check_rules(space: Space, where: str) -> None:
    """Refuse (one line, naming the key, its bound and the rule) a box that lets a candidate
    break a design rule."""
    dims = space.dimensions

    def scenario(values: list[float]) -> dict[str, Any]:
        return scenarios.load("paper", merged(space.base, space.overlay(values)))

    starts = [d.start for d in dims]
    for i, rule in enumerate(rules(scenario(starts))):
        ends = {k: next(end for key, end in rule.keys.items() if moves(d, key))
                for k, d in enumerate(dims) if any(moves(d, key) for key in rule.keys)}
        values = [worst(d, ends[k]) if k in ends else starts[k] for k, d in enumerate(dims)]
        at = rules(scenario(values))[i]
        if at.holds:
            continue
        if not ends:
            raise TuneError(f"{where}: design_rules: the base scenario breaks a design rule no "
                            f"key of the space moves: {at.broken}")
        bounds = [f"{dims[k].key}'s {end} bound {dims[k].lo if end == 'low' else dims[k].hi:g}"
                  + (" (just above it)" if values[k] != (dims[k].lo, dims[k].hi)[end == "high"]
                     else "") for k, end in ends.items()]
        raise TuneError(f"{where}: design_rules: {' with '.join(bounds)} lets a candidate "
                        f"break a design rule: {at.broken}")
