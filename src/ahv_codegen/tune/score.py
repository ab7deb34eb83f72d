"""A candidate's score from its runs' records: each run's score, then the objective's aggregate.

A finished run scores the weighted sum of its metrics (capped at FAIL / 2), plus the oscillation
penalty when it is oscillating (weight x osc_delta_e / the scenario's bound); a lost run scores
FAIL x (1 + 1/4), a diverged one FAIL x (1.5 + the share of the run it did not fly): every failed
run ranks below every finished one, and an early divergence below a late one. The candidate's
score is the aggregate (the worst run, or the mean of the worst fraction) plus FAIL x the share
of failed runs, so that with failures on every side CMA-ES still sees fewer failures as better.
A finished run without data for a declared metric (null: e.g. an after-switch metric of a run
that ends before the switch) is an error of the objective, never a 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

from ..core.scenario import model_of
from ..studies.campaign_summary import status
from .objective import Objective
from .space import TuneError

FAIL = 1e6


@dataclass(frozen=True)
class Score:
    value: float
    failed: int  # diverged or lost runs
    oscillating: int
    worst: Mapping[str, Any]  # the record of the worst run


def run_score(record: Mapping[str, Any], objective: Objective, spec: Any,
              weights: Mapping[str, float]) -> float:
    m, kind = record["metrics"], status(record)
    if kind == "diverged":
        flown = (record["divergence"] or {}).get("time", 0.0) / m["t_final"]
        return FAIL * (1.5 + (1.0 - min(1.0, max(0.0, flown))))
    if kind == "lost":
        return FAIL * 1.25
    total = 0.0
    for name, weight in weights.items():
        value = m.get(name)
        if value is None:
            raise TuneError(f"--objective: metric {name} has no data in a finished run "
                            f"({_where(record)}); choose a metric the runs measure")
        total += weight * float(value)
    if kind == "oscillating":
        osc = f"osc_{model_of(spec.base).loop.lagged_input}"  # the AHV: osc_delta_e
        total += objective.oscillation * m[osc] / spec.base["track"][osc]
    return min(total, FAIL / 2)


def _where(record: Mapping[str, Any]) -> str:
    d = record["definition"]
    return f"Delta {d['delta']:g}, {d['kind']} {d['point']}"


def aggregate(scores: Sequence[float], objective: Objective) -> float:
    ordered = sorted(scores, reverse=True)
    if objective.aggregate == "worst":
        return ordered[0]
    n = max(1, math.ceil(objective.fraction * len(ordered)))
    return sum(ordered[:n]) / n


def score(records: Sequence[Mapping[str, Any]], specs: Sequence[Any], objective: Objective,
          weights: Sequence[Mapping[str, float]]) -> Score:
    """The candidate's Score from its records (in the order of specs, weights per run)."""
    scores = [run_score(r, objective, s, w) for r, s, w in zip(records, specs, weights)]
    kinds = [status(r) for r in records]
    failed = sum(k in ("diverged", "lost") for k in kinds)
    worst = records[max(range(len(scores)), key=lambda i: (scores[i], -i))]
    value = aggregate(scores, objective) + FAIL * failed / len(scores)
    return Score(value, failed, kinds.count("oscillating"), worst)
