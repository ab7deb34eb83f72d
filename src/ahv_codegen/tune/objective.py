"""What a tune optimises (OBJ.toml): the runs a candidate is flown on, the metrics of each run's
score and their aggregate, and the held-out runs the winner is verified on.

    scenario = "paper"          # base scenario: builtin name or a .toml file (relative to OBJ)
    aggregate = "worst"         # over the runs: "worst", or "mean_worst" (the mean of the worst
    fraction = 0.25             #   fraction of the runs)
    oscillation = 1.0           # an oscillating run's score gains this x osc_delta_e / its bound
    [metrics]                   # a finished run's score: the sum of weight x metric (a case may
    rms_h_after = 1.0           #   give its own [campaign.metrics])
    max_abs_h = 0.5
    [[campaign]]                # one table per case; every case is runs of the lane-batched
    name = "noise, 3 corners"   #   rollout: delta x corners x seeds
    delta = [0.2]               # default: the scenario's
    corners = [0, 27, 59]       # sign corners, or true for all; default: the scenario's signs
    condition = "sensor noise"  # a row of the conditions table (its [robust] keys are not
                                #   applied: the tune looks for one tuning for all rows)
    seeds = [1, 2]              # noise seeds, one run each (default: the scenario's)
    scenario = { t_final = 120.0 }  # more scenario keys of this case
    [[holdout]]                 # the same keys: the runs best.toml is verified on, not tuned on

A case's scenario is checked when the objective is read: a bad key is one line, exit 2.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

from ..core import scenario as scenarios
from ..core.errors import cut, shown
from ..derive.models import load as load_definition
from ..studies.campaign_summary import METRICS
from ..studies.conditions import CONDITIONS
from ..studies.points import RunSpec, corner_signs
from .space import TuneError, merged

AGGREGATES = ("worst", "mean_worst")
TOP_KEYS = ("scenario", "aggregate", "fraction", "oscillation", "metrics", "campaign", "holdout")
CASE_KEYS = ("name", "delta", "corners", "condition", "seeds", "scenario", "metrics")


@dataclass(frozen=True)
class Case:
    """One [[campaign]] or [[holdout]] table, resolved: its scenario keys and points."""

    name: str
    keys: Mapping[str, Any]  # scenario keys over the objective's base (condition, scenario)
    deltas: tuple[float, ...]
    points: tuple[tuple[int | None, tuple[float, ...]], ...]  # (corner or None, signs)
    seeds: tuple[int | None, ...]  # None: the scenario's own noise seed
    metrics: Mapping[str, float] | None = None  # this case's weights (None: the objective's)

    def __len__(self) -> int:
        return len(self.deltas) * len(self.points) * len(self.seeds)


@dataclass(frozen=True)
class Objective:
    base: Mapping[str, Any]  # the resolved base scenario
    metrics: Mapping[str, float]
    aggregate: str
    fraction: float
    oscillation: float
    campaign: tuple[Case, ...]
    holdout: tuple[Case, ...]

    def definition(self) -> dict[str, Any]:
        """JSON-ready: what a resumed tune must find unchanged."""
        return {"base": copy.deepcopy(dict(self.base)), "metrics": dict(self.metrics),
                "aggregate": self.aggregate, "fraction": self.fraction,
                "oscillation": self.oscillation,
                **{part: [{"name": c.name, "keys": copy.deepcopy(dict(c.keys)),
                           "deltas": list(c.deltas), "points": [[k, list(s)] for k, s in c.points],
                           "seeds": list(c.seeds), "metrics": c.metrics}
                          for c in getattr(self, part)]
                   for part in ("campaign", "holdout")}}

    def weights(self, cases: Sequence[Case]) -> list[Mapping[str, float]]:
        """The metric weights of each run of cases, in the order of runs()."""
        return [case.metrics or self.metrics for case in cases for _ in range(len(case))]

    def describe(self) -> str:
        def text(metrics: Mapping[str, float]) -> str:
            return " + ".join(f"{w:g} {m}" for m, w in metrics.items())

        weights = text(self.metrics)
        own = [f"{c.name}: {text(c.metrics)}" for c in self.campaign if c.metrics]
        if own:
            weights = f"{weights}; {'; '.join(own)}"
        how = "worst run" if self.aggregate == "worst" else \
            f"mean of the worst {self.fraction:g} of the runs"
        return (f"{how} of ({weights}) over {sum(map(len, self.campaign))} runs in "
                f"{len(self.campaign)} cases; a diverged or lost run ranks below every finished "
                f"one; oscillation x {self.oscillation:g}")


def runs(cases: Sequence[Case], controller: str, overlay: Mapping[str, Any], base: Mapping[str, Any],
         first: int = 0) -> list[RunSpec]:
    """The runs of cases flown by controller with the tuned keys overlay, indexed from first."""
    specs: list[RunSpec] = []
    for case in cases:
        for seed in case.seeds:
            noise = {} if seed is None else {"noise": {"seed": seed}}
            scenario = scenarios.load("paper", merged(base, case.keys, noise, overlay,
                                                      {"controller": controller}))
            for delta in case.deltas:
                for corner, signs in case.points:
                    specs.append(RunSpec(first + len(specs), "corner" if corner is not None
                                         else "sample", corner if corner is not None else 0,
                                         delta, controller,
                                         scenario["uncertainty"]["t_switch"], signs, scenario))
    return specs


# --------------------------------------------------------------------------- reading OBJ.toml

def _number(value: Any, what: str, lo: float, hi: float) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not lo <= value <= hi:
        raise TuneError(f"{what}: got {shown(value)}; expected a number in [{lo:g}, {hi:g}]")
    return float(value)


def _case(table: Any, where: str, base: Mapping[str, Any], source: Path) -> Case:
    if not isinstance(table, dict):
        raise TuneError(f"{where}: expected a table, got {type(table).__name__}")
    for key in table:
        if key not in CASE_KEYS:
            raise TuneError(f"{where}: {cut(key)}: unknown key; allowed: {', '.join(CASE_KEYS)}")
    keys: dict[str, Any] = {}
    condition = table.get("condition")
    if condition is not None:
        if condition not in CONDITIONS:
            raise TuneError(f"{where}: condition: {shown(condition)} is not a row of the "
                            f"conditions table; one of: {', '.join(CONDITIONS)}")
        keys = {k: v for k, v in CONDITIONS[condition].items() if k != "robust"}
    extra = table.get("scenario", {})
    if not isinstance(extra, dict):
        raise TuneError(f"{where}: scenario: expected a table of scenario keys")
    keys = merged(keys, extra)
    try:
        resolved = scenarios.load("paper", merged(base, keys))
    except scenarios.ScenarioError as exc:
        raise TuneError(f"{where}: {exc}") from None
    n = load_definition(resolved["model"]).n_params

    def listed(key: str, default: list[Any]) -> list[Any]:
        value = table.get(key, default)
        value = value if isinstance(value, list) else [value]
        if not value:
            raise TuneError(f"{where}: {key}: an empty list; give at least one value "
                            "(or leave the key out)")
        return value

    deltas = tuple(_number(d, f"{where}: delta", 0.0, 0.5)
                   for d in listed("delta", [resolved["uncertainty"]["delta"]]))
    corners = table.get("corners")
    if corners is True:
        points = tuple((c, corner_signs(c, n)) for c in range(2 ** n))
    elif corners is None:
        points = ((None, tuple(resolved["uncertainty"]["signs"])),)
    else:
        picked = listed("corners", [])
        for c in picked:
            if isinstance(c, bool) or not isinstance(c, int) or not 0 <= c < 2 ** n:
                raise TuneError(f"{where}: corners: got {shown(c)}; expected true or corner "
                                f"numbers in 0..{2 ** n - 1}")
        points = tuple((c, corner_signs(c, n)) for c in picked)
    seeds: tuple[int | None, ...] = (None,)
    if "seeds" in table:
        seeds = tuple(listed("seeds", []))
        for s in seeds:
            if isinstance(s, bool) or not isinstance(s, int) or not 0 <= s <= 2**53:
                raise TuneError(f"{where}: seeds: got {shown(s)}; expected integers >= 0")
    weights = _weights(table["metrics"], f"{where}: metrics") if "metrics" in table else None
    name = table.get("name", condition or f"case {where.rsplit('[', 1)[-1].rstrip(']')}")
    if not isinstance(name, str) or not name.strip():
        raise TuneError(f"{where}: name: expected a non-empty string")
    return Case(name, keys, deltas, points, seeds, weights)


def _weights(metrics: Any, where: str) -> dict[str, float]:
    """A metrics table: metric = weight, each a metric of metrics.json."""
    if not isinstance(metrics, dict) or not metrics:
        raise TuneError(f"{where}: expected a table of metric = weight; metrics: "
                        f"{', '.join(METRICS)}")
    for name, weight in metrics.items():
        if name not in METRICS:
            raise TuneError(f"{where}.{cut(name)}: unknown metric; one of: {', '.join(METRICS)}")
        _number(weight, f"{where}.{name}", 0.0, 1e9)
    return {k: float(v) for k, v in metrics.items()}


def load_objective(path: Path, flag: str = "--objective") -> Objective:
    """The objective of an OBJ.toml file, every case's scenario checked."""
    where = f"{flag} {cut(str(path))}"
    data = scenarios.read_toml(path, flag, TuneError, where=where)
    for key in data:
        if key not in TOP_KEYS:
            raise TuneError(f"{where}: {cut(key)}: unknown key; allowed: {', '.join(TOP_KEYS)}")
    source = data.get("scenario", "paper")
    if not isinstance(source, str):
        raise TuneError(f"{where}: scenario: expected a builtin name or a .toml file")
    if source not in scenarios.builtin_names() and not Path(source).is_absolute():
        source = str(path.parent / source)
    try:
        base = scenarios.load(source)
    except scenarios.ScenarioError as exc:
        raise TuneError(f"{where}: scenario: {exc}") from None
    metrics = _weights(data.get("metrics"), f"{where}: metrics")
    aggregate = data.get("aggregate", "worst")
    if aggregate not in AGGREGATES:
        raise TuneError(f"{where}: aggregate: got {shown(aggregate)}; expected one of "
                        f"{', '.join(AGGREGATES)}")
    fraction = _number(data.get("fraction", 0.25), f"{where}: fraction", 1e-9, 1.0)
    oscillation = _number(data.get("oscillation", 1.0), f"{where}: oscillation", 0.0, 1e9)
    parts = {}
    for part in ("campaign", "holdout"):
        tables = data.get(part, [])
        if not isinstance(tables, list):
            raise TuneError(f"{where}: {part}: expected [[{part}]] tables")
        parts[part] = tuple(_case(t, f"{where}: {part}[{i}]", base, path)
                            for i, t in enumerate(tables))
    if not parts["campaign"]:
        raise TuneError(f"{where}: campaign: empty; give at least one [[campaign]] case to fly "
                        "the candidates on")
    return Objective(base, metrics, aggregate, fraction,
                     oscillation, parts["campaign"], parts["holdout"])
