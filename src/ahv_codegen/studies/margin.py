"""A controller's robustness margin over the sign corners (the command: `ahv margin`).

The corners are the 2^n sign patterns of the scenario's model's n uncertain parameters (the
AHV: 64). The margin is the largest Delta at which all corners run with status "ok" (not
diverged, not lost, not oscillating). It is found by bisection over corner campaigns: each
Delta tried is an ordinary campaign in DIR/runs_delta_<Delta> (resumable: rerunning the command
skips finished runs), and the bracket [lo, hi] (lo holds, hi fails) halves until
hi - lo <= tol. Both ends of the given bracket are tried first: if hi holds the answer is
"margin >= hi", if lo fails it is "margin < lo"; nothing is extrapolated. Bisection assumes that failing is monotone in Delta;
the campaigns of every Delta tried stay on disk to check that.

Beside it, the trim ceiling: the largest Delta at which a level-flight trim exists at the
scenario's start point (the cruise point unless [initial] moves it) in all corners, by the
same bisection with trim() and no simulation. No controller holds a corner beyond it.

DIR/margin.png (margin_figure.py) draws the corners of each status at each Delta tried, the
bracket and the trim ceiling. DIR/margin.json (written once, atomically, at the end, after the
figure): delta_margin (the largest Delta seen to hold, null if none), upper_bound (the smallest seen to fail, null if none), statement, every
Delta tried with its status counts, the brackets, first_failure (at upper_bound: the corner,
its label, the corners identical to it, status, reason, time) and trim_ceiling alike
(delta_ceiling, upper_bound, the corners without a trim at upper_bound and why).
"""

from __future__ import annotations

import json
import math
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

from ..core.atomic import write_atomic
from .campaign import run_campaign
from ..core.scenario import model_of, plant_key
from ..core.statuses import STATUSES
from ..derive.model_def import ModelDefinition
from . import names
from .campaign_summary import model_key, shown, status
from .margin_figure import write_margin_figure
from .points import corner_signs, signs_label
from .pool import process_pool, stop_workers
from .spec import CampaignError, CampaignSpec

DEFAULT_BRACKET = (0.0, 0.45)
DEFAULT_TOL = 0.005
MIN_TOL = 1e-6  # finer is below what a corner's status can resolve (and the Delta rounding)
TRIM_BRACKET = (0.0, 0.5)  # the range of uncertainty.delta
MARGIN_FILE = "margin.json"


@dataclass(frozen=True)
class MarginConfig:
    """What to measure and where (validated by check())."""

    controller: str
    scenario: str = "paper"
    model: str | None = None  # a builtin name or a model file's path (default: the scenario's)
    tol: float = DEFAULT_TOL
    bracket: tuple[float, float] = DEFAULT_BRACKET
    workers: int | None = None
    out: Path | None = None
    oracle: bool = False  # also the flyable ceiling (studies/flyable.py)

    @property
    def folder(self) -> Path:
        return self.out or Path("results") / "margin" / self.controller

    def spec(self, delta: float) -> CampaignSpec:
        return CampaignSpec.create(scenario=self.scenario, model=self.model, corners=True,
                                   delta=delta, controller=self.controller, where=_flag)


def _flag(key: str) -> str:
    named = {"delta": "--bracket", "t_switch": "--scenario", "t_final": "--scenario"}
    return named.get(key, "--" + key.replace("_", "-"))


def check(config: MarginConfig) -> CampaignSpec:
    """Every argument, before anything is written; the campaign of the bracket's low end."""
    lo, hi = config.bracket
    if not (math.isfinite(config.tol) and config.tol >= MIN_TOL):
        raise CampaignError(f"--tol: got {config.tol!r}; expected a number >= {MIN_TOL:g}")
    if not (math.isfinite(lo) and math.isfinite(hi) and TRIM_BRACKET[0] <= lo < hi
            <= TRIM_BRACKET[1]):
        raise CampaignError(f"--bracket: got {lo!r} {hi!r}; expected LO < HI in "
                            f"[{TRIM_BRACKET[0]:g}, {TRIM_BRACKET[1]:g}]")
    if config.workers is not None and config.workers < 1:
        raise CampaignError(f"--workers: got {config.workers}; expected an integer >= 1")
    out = config.folder
    for parent in (out, *out.parents):
        if parent.exists():
            if not parent.is_dir():
                raise CampaignError(f"--out {out}: {parent} exists and is not a folder")
            break
    return config.spec(lo)


# --------------------------------------------------------------------------- bisection

@dataclass
class Bisection:
    """The outcome: lo holds (None: no Delta held), hi fails (None: every Delta held)."""

    lo: float | None
    hi: float | None
    brackets: list[list[float]] = field(default_factory=list)

    def statement(self, what: str = "margin") -> str:
        if self.hi is None:
            return f"{what} >= {self.lo:g} (the upper end of the bracket holds)"
        if self.lo is None:
            return f"{what} < {self.hi:g} (the lower end of the bracket fails)"
        return f"{self.lo:g} <= {what} < {self.hi:g}"


def bisect(holds: Callable[[float], bool], lo: float, hi: float, tol: float,
           on_bracket: Callable[[float, float], None] = lambda lo, hi: None) -> Bisection:
    """Largest Delta in [lo, hi] for which holds(Delta), to tol; the ends are tried first.
    on_bracket(lo, hi) is called with each bracket as it shrinks."""
    if holds(hi):
        return Bisection(hi, None)
    if not holds(lo):
        return Bisection(None, lo)
    result = Bisection(lo, hi, [[lo, hi]])
    on_bracket(lo, hi)
    while hi - lo > tol:
        mid = round((lo + hi) / 2, 12)  # no 0.18281250000000002: clean folder names
        if holds(mid):
            lo = mid
        else:
            hi = mid
        result.brackets.append([lo, hi])
        on_bracket(lo, hi)
    result.lo, result.hi = lo, hi
    return result


# --------------------------------------------------------------------------- failures

_SEVERITY = {s: i for i, s in enumerate(STATUSES)}


def _failure(record: Mapping[str, Any], model: ModelDefinition) -> dict[str, Any]:
    """How one corner failed: status, reason and time (null where the status has none)."""
    osc, lag = f"osc_{names.lagged(model)}", names.lagged(model)
    m, stop, kind = record["metrics"], record["divergence"], status(record)
    if kind == "diverged":
        reason, time = (stop or {}).get("reason"), (stop or {}).get("time")
    elif kind == "lost":
        reason, time = ("tracking error above the bound: " + ", ".join(
            f"{k} {shown(m.get(k))}" for k in names.lost_metrics(model) if k in m)), None
    else:
        reason, time = (f"{osc} = {shown(m.get(osc))} {model.unit_of(lag)}/s above the bound",
                        None)
    d = record["definition"]
    return {"corner": d["point"], "label": d["label"], "status": kind, "reason": reason,
            "time": time}


def _worst_first(records: Sequence[Mapping[str, Any]]) -> list[Mapping[str, Any]]:
    """Failed corners, the worst first: diverged > lost > oscillating, then earliest, lowest."""
    failed = [r for r in records if status(r) != "ok"]

    def key(r: Mapping[str, Any]) -> tuple:
        stop = r["divergence"] or {}
        return (-_SEVERITY[status(r)], stop.get("time", math.inf), r["definition"]["point"])

    return sorted(failed, key=key)


def identical_to(corner: int, delta: float, model: ModelDefinition) -> list[dict[str, Any]]:
    """Every corner of model's parameters whose model equals this one's at Delta (itself
    included)."""
    n = model.n_params
    key = model_key([delta * s for s in corner_signs(corner, n)], model)
    return [{"corner": c, "label": signs_label(corner_signs(c, n))} for c in range(2 ** n)
            if model_key([delta * s for s in corner_signs(c, n)], model) == key]


def first_failure(delta: float, failures: Sequence[Mapping[str, Any]],
                  model: ModelDefinition) -> dict[str, Any] | None:
    """The worst failure at delta, naming its whole class of identical corners."""
    if not failures:
        return None
    first = dict(failures[0])
    return {"delta": delta, **first,
            "identical_corners": identical_to(first["corner"], delta, model)}


# --------------------------------------------------------------------------- the two measures

def _counts(statuses: Sequence[str]) -> dict[str, int]:
    return {s: list(statuses).count(s) for s in STATUSES}


def _say(text: str, quiet: bool) -> None:
    if not quiet:
        print(text, flush=True)


def margin(config: MarginConfig, executor: Any, model: ModelDefinition, *, quiet: bool = False,
           progress: bool = False) -> dict[str, Any]:
    """Bisection over corner campaigns of the scenario's model; every Delta tried with its
    counts and failures."""
    tried: dict[float, dict[str, Any]] = {}

    def holds(delta: float) -> bool:
        folder = config.folder / f"runs_delta_{delta!r}"
        result = run_campaign(config.spec(delta), folder, executor, plots=False,
                              progress=progress)
        failures = [_failure(r, model) for r in _worst_first(result.records)]
        tried[delta] = {"delta": delta, "holds": not failures, "campaign": folder.name,
                        "status_counts": _counts([status(r) for r in result.records]),
                        "failures": failures}
        worst = (f"; worst: corner {failures[0]['corner']} ({failures[0]['label']}) "
                 f"{failures[0]['status']}" if failures else "")
        _say(f"margin: Delta = {delta:g} {'holds' if not failures else 'fails'} "
             f"({_line(tried[delta]['status_counts'])}{worst})", quiet)
        return not failures

    result = _bisect_and_say(holds, *config.bracket, config.tol, "margin", quiet)
    at = tried[result.hi]["failures"] if result.hi is not None else []
    return {**_outcome(result, "margin"), "tried": [tried[d] for d in sorted(tried)],
            "first_failure": first_failure(result.hi, at, model) if at else None}


def trim_ceiling(base: Mapping[str, Any], tol: float, *, quiet: bool = False) -> dict[str, Any]:
    """The largest Delta with a trim of the vehicle flown at the start point (the AHV: level
    flight at V, h) in every corner: of the scenario's plant where it has one (Parker et al.'s:
    `parker`, not the controller's design model), else of its model."""
    import numpy as np

    from ..compiled.model import load_model
    from ..sim.simulate import start_conditions
    from ..sim.trim import TrimError, trim

    model = load_model(plant_key(base))
    conditions = start_conditions(base)
    n = model.definition.n_params
    tried: dict[float, list[dict[str, Any]]] = {}

    def holds(delta: float) -> bool:
        failures = []
        for c in range(2 ** n):
            try:
                trim(*conditions, p=np.array(corner_signs(c, n)) * delta, model=model)
            except TrimError as exc:
                failures.append({"corner": c, "label": signs_label(corner_signs(c, n)),
                                 "status": "no trim", "reason": str(exc), "time": None})
        tried[delta] = failures
        _say(f"trim: Delta = {delta:g} {'holds' if not failures else 'fails'}"
             f" ({len(failures)} of {2 ** n} corners without a trim)", quiet)
        return not failures

    result = _bisect_and_say(holds, *TRIM_BRACKET, tol, "trim", quiet, "trim ceiling")
    at = tried.get(result.hi, []) if result.hi is not None else []
    return {**_outcome(result, "trim ceiling", "delta_ceiling"),
            **dict(zip(model.definition.trim.conditions, conditions)),
            "failures_at_upper_bound": at,
            "first_failure": first_failure(result.hi, at, model.definition) if at else None}


def _bisect_and_say(holds: Callable[[float], bool], lo: float, hi: float, tol: float,
                    what: str, quiet: bool, name: str = "margin") -> Bisection:
    result = bisect(holds, lo, hi, tol,
                    lambda a, b: _say(f"{what}: bracket [{a:g}, {b:g}]", quiet))
    _say(f"{what}: {result.statement(name)}", quiet)
    return result


def _outcome(result: Bisection, what: str, key: str = "delta_margin") -> dict[str, Any]:
    return {key: result.lo, "upper_bound": result.hi,
            "statement": result.statement(what),
            "brackets": result.brackets}


def _line(counts: Mapping[str, int]) -> str:
    return ", ".join(f"{n} {s}" for s, n in counts.items() if n)


def run(config: MarginConfig, *, quiet: bool = False) -> dict[str, Any]:
    """Trim ceiling, then the margin; DIR/margin.json written at the end."""
    base = check(config)
    ceiling = trim_ceiling(base.scenario, config.tol, quiet=quiet)
    with process_pool(config.workers) as pool:
        try:
            found = margin(config, pool, model_of(base.scenario), quiet=quiet,
                           progress=not quiet and sys.stderr.isatty())
            if config.oracle:
                from .flyable import oracle_ceiling

                found["oracle_ceiling"] = oracle_ceiling(
                    base.scenario, config.tol, config.bracket, pool,
                    config.workers or os.cpu_count() or 1, quiet=quiet)
        except KeyboardInterrupt:
            stop_workers(pool)
            raise
    report = {"controller": config.controller, "scenario": base.scenario["name"],
              "tol": config.tol, "bracket": list(config.bracket),
              "criterion": f"all {2 ** base.n_params} corners status ok (not diverged, not "
                           "lost, not oscillating)",
              **found, "trim_ceiling": ceiling,
              "note": ("delta_margin is the largest Delta seen to hold, upper_bound the smallest "
                       "seen to fail; bisection assumes failing is monotone in Delta")}
    write_margin_figure(config.folder, report)
    write_atomic(config.folder / MARGIN_FILE, (json.dumps(report, indent=2) + "\n").encode())
    return report
