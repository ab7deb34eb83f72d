"""The search space of a tune (SPACE.toml): which runtime keys of the controller CMA-ES moves,
within which bounds, on which scale.

    sigma = 0.25                        # optional: CMA-ES's first step, a share of the box
    design_rules = true                 # optional: every candidate keeps the paper's design
                                        #   rules (a box that lets one break them is refused)
    ["robust.estimator_rate"]           # a number key: its value is searched
    bounds = [2.0, 50.0]
    log = true                          # searched on a log scale (bounds > 0)
    ["robust.observer[1]"]              # one entry of a list key
    bounds = [0.05, 2.0]
    ["robust.c_h"]                      # a whole list key: one factor on the base list
    bounds = [0.5, 2.0]                 # (keeps its ratios: the design rules' shape)
    start = 1.0                         # optional: the start (default: the base scenario's)

Only the controller's runtime numbers can be tuned ([gains], [rbf], [robust] numbers, not
rbf.centres): what changes the compiled structure (centres, delays, noise on or off, the
controller, the model) or the flight condition is not a tuning, and is refused.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

from ..core import scenario as scenarios
from ..core.errors import InputError, cut, shown

#: The scenario sections that hold a controller's runtime numbers.
TUNABLE_SECTIONS = ("gains", "rbf", "robust")
KEY = re.compile(r"^([a-z_]+)\.([a-z_]+)(?:\[(\d+)\])?$")
DEFAULT_SIGMA = 0.25


class TuneError(InputError):
    """A bad space, objective, flag or output folder: the message names it (exit 2)."""


@dataclass(frozen=True)
class Dimension:
    """One searched number: a scenario key (an entry of a list key, or a factor on all of it)."""

    key: str  # as written in SPACE.toml
    section: str
    name: str
    index: int | None  # the list entry; None: a number key, or a factor on a list key
    factor: bool  # a whole list key scaled by the searched value
    lo: float
    hi: float
    log: bool
    start: float

    def to_unit(self, value: float) -> float:
        """value in [lo, hi] to [0, 1] (log scale or linear): CMA-ES's coordinates."""
        if self.log:
            return (math.log(value) - math.log(self.lo)) / (math.log(self.hi) - math.log(self.lo))
        return (value - self.lo) / (self.hi - self.lo)

    def from_unit(self, u: float) -> float:
        """[0, 1] to the value, within [lo, hi] to the last digit (a bound at a design rule's
        floor is a candidate that keeps it)."""
        u = min(1.0, max(0.0, float(u)))
        if self.log:
            value = math.exp(math.log(self.lo) + u * (math.log(self.hi) - math.log(self.lo)))
        else:
            value = self.lo + u * (self.hi - self.lo)
        return min(self.hi, max(self.lo, value))


@dataclass(frozen=True)
class Space:
    dimensions: tuple[Dimension, ...]
    sigma: float
    base: Mapping[str, Any]  # the resolved base scenario the values apply to
    design_rules: bool = False  # its box keeps the paper's design rules (tune/rules.py)

    def overlay(self, values: Sequence[float]) -> dict[str, dict[str, Any]]:
        """The scenario keys of one point (values: one per dimension, in their units)."""
        out: dict[str, dict[str, Any]] = {}
        for d, v in zip(self.dimensions, values):
            section = out.setdefault(d.section, {})
            current = section.get(d.name, self.base[d.section][d.name])
            if d.factor:
                section[d.name] = [float(x) * v for x in current]
            elif d.index is not None:
                section[d.name] = [*current[:d.index], float(v), *current[d.index + 1:]]
            else:
                section[d.name] = float(v)
        return out

    def start_unit(self) -> list[float]:
        return [d.to_unit(d.start) for d in self.dimensions]

    def values(self, unit: Sequence[float]) -> list[float]:
        return [d.from_unit(u) for d, u in zip(self.dimensions, unit)]


def _dimension(key: str, table: Any, base: Mapping[str, Any], where: str) -> Dimension:
    def bad(detail: str) -> TuneError:
        return TuneError(f"{where}: {cut(key)}: {detail}")

    match = KEY.match(key)
    rules = scenarios.schema(scenarios.model_of(dict(base)))
    section, name, index = (match.group(1), match.group(2), match.group(3)) if match \
        else (None, None, None)
    rule = rules.get(section, {}).get(name) if isinstance(rules.get(section), dict) else None
    if rule is None:
        raise bad("unknown key; expected SECTION.KEY or SECTION.KEY[i] of a scenario "
                  f"([{'], ['.join(TUNABLE_SECTIONS)}] numbers)")
    if section not in TUNABLE_SECTIONS or rule.kind != "float":
        raise bad("structural or a flight condition, not a runtime number of the controller "
                  f"(tunable: the numbers of [{'], ['.join(TUNABLE_SECTIONS)}], not rbf.centres)")
    if not isinstance(table, dict):
        raise bad(f"expected a table with bounds, got {type(table).__name__}")
    unknown = set(table) - {"bounds", "log", "start"}
    if unknown:
        raise bad(f"unknown option {cut(sorted(unknown)[0])}; allowed: bounds, log, start")
    bounds = table.get("bounds")
    if not (isinstance(bounds, list) and len(bounds) == 2
            and all(isinstance(b, (int, float)) and not isinstance(b, bool)
                    and math.isfinite(b) for b in bounds)):
        raise bad(f"bounds: got {shown(bounds)}; expected [low, high], two numbers")
    lo, hi = float(bounds[0]), float(bounds[1])
    if not lo < hi:
        raise bad(f"bounds: low {lo!r} must be below high {hi!r}")
    log = table.get("log", False)
    if not isinstance(log, bool):
        raise bad(f"log: got {shown(log)}; expected true or false")
    if log and lo <= 0:
        raise bad(f"log: a log scale needs bounds above 0, got low {lo!r}")
    if index is not None:
        index = int(index)
        if not rule.length or index >= rule.length:
            raise bad(f"index {index}: {section}.{name} is "
                      + (f"a list of {rule.length}" if rule.length else "not a list"))
    factor = bool(rule.length) and index is None
    current = base[section][name]
    default = 1.0 if factor else float(current[index] if index is not None else current)
    start = table.get("start", default)
    if isinstance(start, bool) or not isinstance(start, (int, float)) or not lo <= start <= hi:
        raise bad(f"start: {shown(start)} is not within bounds [{lo!r}, {hi!r}]"
                  + ("" if "start" in table else " (the base scenario's value: give start)"))
    return Dimension(key, section, name, index, factor, lo, hi, log, float(start))


def load_space(path: Path, base: Mapping[str, Any], flag: str = "--space") -> Space:
    """The space of a SPACE.toml file over the resolved base scenario; every bound checked as
    the scenario key it sets (both ends must be scenarios that load)."""
    where = f"{flag} {cut(str(path))}"
    data = scenarios.read_toml(path, flag, TuneError, where=where)
    sigma = data.pop("sigma", DEFAULT_SIGMA)
    if isinstance(sigma, bool) or not isinstance(sigma, (int, float)) or not 0 < sigma <= 1:
        raise TuneError(f"{where}: sigma: got {shown(sigma)}; expected a number in (0, 1]")
    design_rules = data.pop("design_rules", False)
    if not isinstance(design_rules, bool):
        raise TuneError(f"{where}: design_rules: got {shown(design_rules)}; expected true or "
                        "false")
    dims = tuple(_dimension(k, v, base, where) for k, v in data.items())
    if not dims:
        raise TuneError(f"{where}: no key to tune; list at least one [\"SECTION.KEY\"] table")
    seen = [(d.section, d.name) for d in dims]
    for i, d in enumerate(dims):
        if d.factor and seen.count((d.section, d.name)) > 1:
            raise TuneError(f"{where}: {d.key}: a factor on the whole list and its entries "
                            "cannot both be tuned")
        if d.key in [e.key for e in dims[:i]]:
            raise TuneError(f"{where}: {d.key}: given twice")
    space = Space(dims, float(sigma), base, design_rules)
    for end in ("lo", "hi"):
        values = [getattr(d, end) for d in dims]
        try:
            scenarios.load("paper", merged(base, space.overlay(values)))
        except scenarios.ScenarioError as exc:
            raise TuneError(f"{where}: the bounds' {'low' if end == 'lo' else 'high'} ends "
                            f"are not a valid scenario: {exc}") from None
    if design_rules:
        from .rules import check_rules  # it reads the space's dimensions

        check_rules(space, where)
    return space


def merged(*layers: Mapping[str, Any]) -> dict[str, Any]:
    """Scenario keys layered: a later layer's table keys replace an earlier's one by one."""
    out: dict[str, Any] = {}
    for layer in layers:
        for key, value in layer.items():
            out[key] = {**out.get(key, {}), **value} if isinstance(value, Mapping) else value
    return out
