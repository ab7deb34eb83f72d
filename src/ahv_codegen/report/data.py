"""The report's numbers: every run the figures need, computed once (or read back from a cache).

This is step (1) of the report: simulate into a `ReportData`, which the plotting functions of
`figures.py` only read. Runs are cached in a folder as one .npz per run, named by the sha256 of
the resolved scenario, what is kept beyond the log and the closed loop's generation key, so a
second report reuses them and a change of scenario or of the controller's derivation
re-simulates.

The log holds only the norms of the RBF weights. The components over time come from the loop
state at snapshot steps of the same run: the compiled driver carries its whole state (and its
metric accumulators) across calls, so a run cut into calls at those steps is the very same run,
and the loop state between two calls holds every weight. The snapshots are taken at every logged
row during the first `DENSE_S` seconds after the start and after the parameter switch (the
transients), and at every `SPARSE_ROWS`-th logged row elsewhere.

The log samples every `log_interval`; the elevator's swing at the switch lasts a few steps, so a
figure drawn from the log alone misses its extremes. The RBF-DSC runs are therefore also run once
with a row per step, kept only as the smallest and largest value of each of `PEAK_COLUMNS` in
every log interval, in time order (`Run.peaks`): a line through them passes every extreme.

Another scenario than the paper's (`plan_scenario`) gets the paper's controllers at `DELTAS`
only, every run with the peaks of every column its Figures 1-4 draw (responses.py), so a run
that diverges is drawn up to the step it stopped at.
"""

from __future__ import annotations

import hashlib
import io
import json
import math
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from ..core import controllers
from ..core import scenario as scenarios
from ..core.atomic import WriteError, describe, write_atomic
from ..derive.loop_layout import Structure, axis_points, loop_state_layout, net_inputs, net_names
from ..compiled.sources import generation_key
from ..sim.outputs import metrics_record
from ..compiled.params import grid_axes, step_counts, steps, structure_of
from ..core.scenario import model_of
from ..sim.simulate import simulate
from . import responses

CACHE_VERSION = 3
#: The scenario whose report is the paper's (every figure); any other gets Figures 1-4.
PAPER = "paper"
DELTAS = (0.1, 0.2)
CONTROLLERS = controllers.PAPER
#: Another scenario's Figures 1-4 fly every controller: on another vehicle the paper's may be
#: lost where this project's robust one flies (Parker et al.'s).
SCENARIO_CONTROLLERS = controllers.NAMES
#: The model the report's runs fly (the paper scenario's) and its nets.
MODEL = scenarios.model_of(scenarios.load(PAPER))
NET_NAMES = net_names(MODEL)
NET_INPUTS = net_inputs(MODEL)
VELOCITY_NETS = NET_NAMES[:3]
#: Seconds of dense weight snapshots (every logged row) after the start and after the switch.
DENSE_S = 10.0
#: Elsewhere, one weight snapshot every this many logged rows.
SPARSE_ROWS = 10
#: Columns whose extremes over every step the figures draw (the controls of Figure 3).
PEAK_COLUMNS = ("eta_c", "delta_e")
#: The RBF approximation error is measured from this long after the switch to the end.
SETTLE_S = 20.0
#: The end-of-run approximation error is measured over the last this many seconds.
END_S = 10.0
#: The after-switch zoom starts this long before the switch.
ZOOM_LEAD_S = 2.0
#: The structural variants of seed Figures 15-17, applied to the velocity nets only:
#: name -> (width factor, centre-count factor).
VARIANT_FACTORS = {"narrow": (0.7, 1.3), "wide": (1.3, 0.7)}
VARIANT_DELTA = 0.2
#: A true term whose RMS over the window is at most this is treated as identically zero.
ZERO_RMS = 1e-12

#: What each net approximates: the mismatch (true minus nominal) in the derivative of its
#: channel state, with units.
NET_TERMS = {
    "v1": ("V'", "m/s²"), "v2": ("V''", "m/s³"), "v3": ("V'''", "m/s⁴"),
    "h1": ("h'", "m/s"), "h2": ("h''", "m/s²"), "h3": ("h'''", "m/s³"), "h4": ("h''''", "m/s⁴"),
}


def scaled_count(count: int, n_inputs: int, factor: float) -> int:
    """A centre count scaled by factor, rounded to what the net admits.

    1-D nets: round(factor * count). 2-D nets (a square grid): the nearest perfect square to
    factor * count, i.e. round(sqrt(factor * count))^2; 25 -> 36 (6 x 6) for +30 %, 16 (4 x 4)
    for -30 %. At least one centre (per axis).
    """
    if n_inputs == 1:
        return max(1, round(factor * count))
    return max(1, round(math.sqrt(factor * count))) ** 2


def variant_overrides(base: dict[str, Any], name: str) -> dict[str, Any]:
    """The rbf section of a structural variant: velocity nets rescaled, altitude nets kept."""
    width_factor, count_factor = VARIANT_FACTORS[name]
    rbf = base["rbf"]
    centres, widths = list(rbf["centres"]), list(rbf["width"])
    for i, net in enumerate(NET_NAMES):
        if net in VELOCITY_NETS:
            centres[i] = scaled_count(centres[i], len(NET_INPUTS[i]), count_factor)
            widths[i] = widths[i] * width_factor
    return {"rbf": {"centres": centres, "width": widths}}


def merge(*overrides: dict[str, Any]) -> dict[str, Any]:
    """Scenario overrides combined left to right (tables merged key by key)."""
    out: dict[str, Any] = {}
    for over in overrides:
        for key, value in over.items():
            out[key] = {**out.get(key, {}), **value} if isinstance(value, dict) else value
    return out


@dataclass(frozen=True)
class Run:
    """One run as the report needs it: the log, the metrics and (if replayed) the weights."""

    key: str  # e.g. "rbf-dsc@0.2", "rbf-dsc@0.2+narrow"
    controller: str
    delta: float
    variant: str | None
    scenario: dict[str, Any]
    columns: tuple[str, ...]
    log: np.ndarray
    metrics: dict[str, Any]
    final_state: np.ndarray
    weight_t: np.ndarray | None = None  # snapshot times [s]
    weight_xi: np.ndarray | None = None  # loop state at each snapshot (rows)
    #: column -> (t, value) rows: the min and max over every step of each log interval
    peaks: dict[str, np.ndarray] | None = None

    def __getitem__(self, column: str) -> np.ndarray:
        return self.log[:, self.columns.index(column)]

    @property
    def label(self) -> str:
        text = f"{self.controller}, Δ = {self.delta:.0%}".replace("%", " %")
        return f"{text}, {self.variant}" if self.variant else text

    @property
    def structure(self) -> Structure:
        return Structure(centres=tuple(self.scenario["rbf"]["centres"]))

    def _theta(self, state: np.ndarray, net: str) -> np.ndarray:
        return state[..., loop_state_layout(self.structure).slice(f"theta_{net}")]

    def weights(self, net: str) -> np.ndarray:
        """The weights of net at every snapshot: (snapshots, centres)."""
        if self.weight_xi is None:
            raise ValueError(f"run {self.key} was not replayed for its weights")
        return self._theta(self.weight_xi, net)

    def final_weights(self, net: str) -> np.ndarray:
        return self._theta(self.final_state, net)

    def centre_coords(self, net: str) -> np.ndarray:
        """Centres of net in normalised input units: (centres, inputs).

        A tensor grid (docs/closed-loop.md, step 2): centre (a, b) = (axis1[a], axis2[b]) is
        number a n + b.
        """
        i = NET_NAMES.index(net)
        count, n_in = self.scenario["rbf"]["centres"][i], len(NET_INPUTS[i])
        n = axis_points(count, n_in)
        axes = grid_axes(count, n_in, self.scenario["rbf"]["span"]).reshape(n_in, n)
        mesh = np.meshgrid(*axes, indexing="ij")
        return np.stack([m.ravel() for m in mesh], axis=1)


@dataclass(frozen=True)
class ApproxError:
    """RMS of (rbf_i - true_i) over a window, normalised by RMS(true_i) over the settled window
    if that is not zero (else absolute: normalised is False)."""

    value: float
    normalised: bool
    rms_error: float
    rms_true: float


@dataclass(frozen=True)
class ReportData:
    """Every run of the report and the windows its figures and tables use."""

    runs: dict[str, Run]
    t_final: float
    t_switch: float
    window: tuple[float, float]  # where the RBF approximation error is measured [s]
    end_window: tuple[float, float]  # the last seconds of the run, for the end-of-run error
    zoom_from: float  # start of the after-switch zoom [s]
    variants: dict[str, dict[str, Any]] = field(default_factory=dict)  # name -> rbf overrides
    #: what the runs are: a hash of their cache keys ("": not known, nothing is reused)
    digest: str = ""
    base: dict[str, Any] = field(default_factory=dict)  # the scenario resolved, before the runs'
    paper: bool = True  # the paper scenario's report (all figures), else Figures 1-4 only

    def run(self, controller: str, delta: float, variant: str | None = None) -> Run:
        return self.runs[run_key(controller, delta, variant)]

    @property
    def diverged(self) -> list[Run]:
        return [r for r in self.runs.values() if r.metrics["diverged"]]


def run_key(controller: str, delta: float, variant: str | None = None) -> str:
    return f"{controller}@{delta:g}" + (f"+{variant}" if variant else "")


def _rms(run: Run, column: str, window: tuple[float, float], minus: str | None = None) -> float:
    t = run["t"]
    sel = (t >= window[0]) & (t <= window[1])
    if not sel.any():
        return math.nan
    x = run[column][sel] - (run[minus][sel] if minus else 0.0)
    return float(np.sqrt(np.mean(x**2)))


def approx_error(run: Run, net: str, window: tuple[float, float],
                 norm_window: tuple[float, float] | None = None) -> ApproxError:
    """The error of net over window, normalised by the true term's RMS over norm_window
    (default: window itself). A term that vanishes late (v1) would blow up a ratio over a short
    late window, hence the separate normalising window."""
    rms_err = _rms(run, f"rbf_{net}", window, minus=f"true_{net}")
    rms_true = _rms(run, f"true_{net}", norm_window or window)
    if math.isnan(rms_err) or math.isnan(rms_true):
        return ApproxError(math.nan, False, rms_err, rms_true)
    if rms_true <= ZERO_RMS:
        return ApproxError(rms_err, False, rms_err, rms_true)
    return ApproxError(rms_err / rms_true, True, rms_err, rms_true)


def approx_errors(data: ReportData, nets: tuple[str, ...] = NET_NAMES,
                  keys: list[str] | None = None, *,
                  end: bool = False) -> dict[tuple[str, str], ApproxError]:
    """(run key, net) -> error over the settled window (end: over the last END_S seconds, still
    normalised by the RMS of the term over the settled window), for the rbf-dsc runs (or the
    given keys)."""
    keys = keys or [run_key(controllers.DEFAULT, d) for d in DELTAS]
    window = data.end_window if end else data.window
    return {(k, n): approx_error(data.runs[k], n, window, data.window)
            for k in keys for n in nets}


# ---------------------------------------------------------------- simulation and replay

def snapshot_steps(n_steps: int, log_every: int, k_switch: int, dt: float) -> list[int]:
    """Steps at which the weights are read (on the log's grid, both ends)."""
    dense = round(DENSE_S / dt)
    steps = []
    for row, k in enumerate(range(0, n_steps + 1, log_every)):
        if k < dense or k_switch <= k < k_switch + dense or row % SPARSE_ROWS == 0:
            steps.append(k)
    if steps[-1] != n_steps:
        steps.append(n_steps)
    return steps


@dataclass(frozen=True)
class RunSpec:
    """One run the report needs: what it is, its resolved scenario and what it keeps beyond the
    log (the loop state at the snapshot steps; the per-step extremes of some columns)."""

    key: str
    controller: str
    delta: float
    variant: str | None
    scenario: dict[str, Any]
    weights: bool = False
    peaks: tuple[str, ...] = ()


def cache_key(spec: RunSpec) -> str:
    record = {"version": CACHE_VERSION, "scenario": spec.scenario, "replay": spec.weights,
              "schedule": [DENSE_S, SPARSE_ROWS] if spec.weights else None,
              "peaks": list(spec.peaks),
              "loop": generation_key(structure_of(spec.scenario), spec.scenario["model"])}
    return hashlib.sha256(json.dumps(record, sort_keys=True).encode()).hexdigest()[:24]


def _save(path: Path, run: Run) -> None:
    arrays = {"log": run.log, "columns": np.array(run.columns), "final_state": run.final_state,
              "metrics": np.array(json.dumps(run.metrics)),
              "scenario": np.array(json.dumps(run.scenario))}
    if run.weight_t is not None:
        arrays.update(weight_t=run.weight_t, weight_xi=run.weight_xi)
    for column, rows in (run.peaks or {}).items():
        arrays[f"peaks_{column}"] = rows
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    write_atomic(path, buffer.getvalue())


def _load(path: Path, spec: RunSpec) -> Run | None:
    try:
        with np.load(path, allow_pickle=False) as z:
            return Run(spec.key, spec.controller, spec.delta, spec.variant,
                       json.loads(str(z["scenario"])), tuple(str(c) for c in z["columns"]),
                       z["log"], json.loads(str(z["metrics"])), z["final_state"],
                       z["weight_t"] if "weight_t" in z else None,
                       z["weight_xi"] if "weight_xi" in z else None,
                       {name.removeprefix("peaks_"): z[name] for name in z.files
                        if name.startswith("peaks_")} or None)
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile):
        return None  # missing or unreadable: simulate again


def interval_peaks(t: np.ndarray, values: np.ndarray, every: int) -> np.ndarray:
    """(t, value) rows: the smallest and the largest value in each block of every samples
    (the last block may be shorter), the two in the order they occur, and the last sample if
    it is neither (a line through them ends where the samples end: at the step a run that
    diverged stopped before)."""
    n = len(values)
    blocks = -(-n // every)
    padded = np.full(blocks * every, np.nan)
    padded[:n] = values
    grid = padded.reshape(blocks, every)
    base = np.arange(blocks) * every
    lo, hi = base + np.nanargmin(grid, axis=1), base + np.nanargmax(grid, axis=1)
    first, second = np.minimum(lo, hi), np.maximum(lo, hi)
    index = np.stack([first, second], axis=1).ravel()
    if index[-1] != n - 1:
        index = np.append(index, n - 1)
    return np.stack([t[index], values[index]], axis=1)


def step_peaks(s: dict[str, Any], columns: tuple[str, ...] = PEAK_COLUMNS) -> dict[str, np.ndarray]:
    """The run of s once more with a row per step, reduced to interval_peaks per log interval."""
    dense = simulate({**s, "log_interval": s["dt"]})
    every = max(1, steps(s["log_interval"], s["dt"]))  # as run_inputs reads it
    return {c: interval_peaks(dense["t"], dense[c], every) for c in columns}


def _simulate(spec: RunSpec) -> Run:
    """The run, its loop state kept at the snapshot steps if its weights are wanted; once more
    with a row per step if it keeps peaks."""
    s = spec.scenario
    snapshots = tuple(snapshot_steps(*step_counts(s), s["dt"])) if spec.weights else ()
    r = simulate(s, state_steps=snapshots)
    weight_t = weight_xi = None
    if spec.weights:
        taken = sorted(r.states)
        weight_t = np.array([k * s["dt"] for k in taken])
        weight_xi = np.array([r.states[k] for k in taken])
    peaks = step_peaks(s, spec.peaks) if spec.peaks else None
    return Run(spec.key, spec.controller, spec.delta, spec.variant, s, r.columns, r.log,
               metrics_record(r), r.final_state, weight_t, weight_xi, peaks)


def plan(overrides: dict[str, Any] | None = None) -> tuple[dict[str, Any], list[RunSpec]]:
    """The paper scenario resolved and the runs of its report."""
    base_over = overrides or {}
    base = scenarios.load(PAPER, base_over)
    specs = []
    for delta in DELTAS:
        for controller in CONTROLLERS:
            s = scenarios.load(PAPER, merge(base_over, {"controller": controller,
                                                        "uncertainty": {"delta": delta}}))
            replay = controller == controllers.DEFAULT
            specs.append(RunSpec(run_key(controller, delta), controller, delta, None, s,
                                 weights=replay, peaks=PEAK_COLUMNS if replay else ()))
    for name in VARIANT_FACTORS:
        s = scenarios.load(PAPER, merge(base_over, {"controller": controllers.DEFAULT,
                                                    "uncertainty": {"delta": VARIANT_DELTA}},
                                        variant_overrides(base, name)))
        specs.append(RunSpec(run_key(controllers.DEFAULT, VARIANT_DELTA, name),
                             controllers.DEFAULT, VARIANT_DELTA, name, s))
    return base, specs


def plan_scenario(spec: str | Path,
                  overrides: dict[str, Any] | None = None) -> tuple[dict[str, Any], list[RunSpec]]:
    """Another scenario resolved and the runs of its Figures 1-4: every controller at DELTAS,
    each keeping the per-step extremes of every column the figures draw."""
    base_over = overrides or {}
    base = scenarios.load(spec, base_over)
    drawn = responses.columns(model_of(base))
    specs = [RunSpec(run_key(controller, delta), controller, delta, None,
                     scenarios.load(spec, merge(base_over, {"controller": controller,
                                                            "uncertainty": {"delta": delta}})),
                     peaks=drawn)
             for delta in DELTAS for controller in SCENARIO_CONTROLLERS]
    return base, specs


def compute(cache: Path | None, overrides: dict[str, Any] | None = None, *,
            scenario: str | Path = PAPER, fresh: bool = False,
            progress: Callable[[str], None] | None = None) -> ReportData:
    """Run (or read back from cache) every run of the report of scenario (the paper's: all its
    figures; another: its Figures 1-4); cache=None caches nothing. Fresh or uncached data has no
    digest, so its figures are all drawn again."""
    paper = str(scenario) == PAPER
    base, specs = plan(overrides) if paper else plan_scenario(scenario, overrides)
    if cache is not None:
        try:
            cache.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise WriteError(describe(cache, exc, "choose another --out")) from None
    runs: dict[str, Run] = {}
    keys = [cache_key(spec) for spec in specs]
    for spec, name in zip(specs, keys):
        path = cache / f"{name}.npz" if cache is not None else None
        run = None if fresh or path is None else _load(path, spec)
        if run is None:
            if progress:
                progress(f"simulating {spec.key}")
            run = _simulate(spec)
            if path is not None:
                _save(path, run)
        runs[spec.key] = run
    t_final, t_switch = base["t_final"], base["uncertainty"]["t_switch"]
    settle = min(SETTLE_S, max(t_final - t_switch, 0.0) / 2)
    return ReportData(runs=runs, t_final=t_final, t_switch=t_switch,
                      window=(t_switch + settle, t_final),
                      end_window=(max(t_switch + settle, t_final - END_S), t_final),
                      zoom_from=max(0.0, t_switch - ZOOM_LEAD_S),
                      variants={name: variant_overrides(base, name)["rbf"]
                                for name in VARIANT_FACTORS} if paper else {},
                      digest="" if fresh or cache is None
                      else hashlib.sha256(" ".join(keys).encode()).hexdigest(),
                      base=base, paper=paper)
