"""A campaign's uncertainty points and runs: the sign corners and random samples of the model's
n uncertain parameters, one RunSpec per run, and running one (or a batch) into a sealed record."""

from __future__ import annotations

import copy
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

from . import names
from .records import sealed


def corner_signs(corner: int, n: int) -> tuple[float, ...]:
    """Signs of corner c of n parameters: -1 on parameter j when bit (n - 1 - j) of c is set,
    else +1."""
    if not 0 <= corner < 2 ** n:
        raise ValueError(f"corner {corner} is not in 0..{2 ** n - 1}")
    return tuple(-1.0 if corner >> (n - 1 - j) & 1 else 1.0 for j in range(n))


def sample_signs(seed: int, sample: int, n: int) -> tuple[float, ...]:
    """Sample j of seed s: u ~ U[-1, 1]^n from child j of SeedSequence(s) (p = Delta * u)."""
    import numpy as np

    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(sample,)))
    return tuple(float(v) for v in rng.uniform(-1.0, 1.0, n))


def signs_label(signs: Sequence[float]) -> str:
    """'+-++-+' for a corner."""
    return "".join("+" if s > 0 else "-" for s in signs)



@dataclass(frozen=True)
class RunSpec:
    """One closed-loop run: its index, its point in the campaign and the base scenario."""

    index: int
    kind: str  # "corner" or "sample"
    point: int  # corner number 0..63, or sample number
    delta: float
    controller: str
    t_switch: float
    signs: tuple[float, ...]  # p = delta * signs
    base: Mapping[str, Any] = field(compare=False, repr=False)

    @property
    def p(self) -> list[float]:
        return [self.delta * s for s in self.signs]

    @property
    def overrides(self) -> dict[str, Any]:
        """The scenario keys this run sets over the campaign's base scenario."""
        return {"controller": self.controller,
                "uncertainty": {"delta": self.delta, "t_switch": self.t_switch,
                                "signs": list(self.signs)}}

    def scenario(self) -> dict[str, Any]:
        """The resolved scenario of this run."""
        s = copy.deepcopy(dict(self.base))
        for key, value in self.overrides.items():
            s[key] = {**s[key], **value} if isinstance(value, dict) else value
        return s

    def definition(self) -> dict[str, Any]:
        """What identifies the run (JSON-ready): stored in its run file, checked on resume."""
        return {"run": self.index, "kind": self.kind, "point": self.point,
                "label": signs_label(self.signs) if self.kind == "corner" else "",
                "delta": self.delta, "controller": self.controller, "t_switch": self.t_switch,
                "signs": list(self.signs), "p": self.p}

    def describe(self) -> str:
        what = (f"corner {self.point} ({signs_label(self.signs)})" if self.kind == "corner"
                else f"sample {self.point}")
        return (f"run {self.index}: {what}, Delta = {self.delta:g}, {self.controller}, "
                f"t_switch = {self.t_switch:g} s")


def run_one(spec: RunSpec) -> dict[str, Any]:
    """Simulate one run; a plain, JSON-ready dict (runs on processes and Dask workers alike)."""
    from ..sim.simulate import simulate

    return record_of(spec, simulate(spec.scenario()))


def run_batch(specs: Sequence[RunSpec], lanes: int) -> list[dict[str, Any]]:
    """Simulate runs `lanes` at a time in the lane-batched rollout (ahv_codegen.sim.batch),
    without their logs (a record holds metrics only); the records of run_one, in the order of
    specs."""
    from ..sim.batch import simulate_batch

    results = simulate_batch([s.scenario() for s in specs], lanes=lanes, log=False)
    return [record_of(spec, result) for spec, result in zip(specs, results)]


def record_of(spec: RunSpec, result: Any) -> dict[str, Any]:
    from ..sim.outputs import metrics_record

    record = metrics_record(result)
    divergence = record.pop("divergence")
    return sealed({"run": spec.index, "definition": spec.definition(), "metrics": record,
                   "divergence": divergence})



def run_series(spec: RunSpec) -> dict[str, Any]:
    """Simulate one run again and return the time series the plots need (numpy arrays)."""
    from ..sim.simulate import simulate

    from ..core.scenario import model_of

    s = spec.scenario()
    result = simulate(s)
    return {"run": spec.index,
            "series": {c: result[c].copy() for c in names.series_columns(model_of(s))}}

