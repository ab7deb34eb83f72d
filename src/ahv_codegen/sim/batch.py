"""Many runs per call: the lane-batched rollout (derive/batch_emit.py) from Python.

`simulate_batch(scenarios)` is `[simulate(s) for s in scenarios]`, computed AHV_LANES runs at a
time in one compiled call per slice: runs of one structure and one slicing (run length, log
interval) share a call, each in its own lane, with its own parameters, corner, noise seed,
switch time and envelope. Every lane computes the operations of the scalar rollout in the same
order, so its states and metrics are the scalar run's (tests/test_batch.py); a lane that
diverges or ends stops alone. `lanes=1` is the scalar path itself.

The batched library (compiled/batch_library.py) is generated on demand into the build cache,
under a hash of the closed loop's generation key (structure, model table, derive/ and templates/
sources, CasADi version) and the lane count, then compiled like every other library.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from ..compiled.batch_library import DEFAULT_LANES, MAX_LANES, BatchLoop, load_batch  # noqa: F401
from ..compiled.loop_library import load_loop
from ..compiled.params import RunInputs, run_inputs
from ..core.scenario import model_of
from ..derive.loop_layout import log_columns, run_layout
from ..derive.models import load as load_definition
from .simulate import (SimResult, chunk_bounds, divergence_of, held_signals, metrics_from, simulate,
                       start_conditions, start_trim, summary_index)
from .trim import TrimPoint


@dataclass
class _Run:
    scenario: dict[str, Any]
    point: TrimPoint
    inputs: RunInputs
    xi: np.ndarray
    acc: np.ndarray
    pieces: list[np.ndarray]
    stopped: bool = False


def prepare_runs(scenarios: Sequence[dict[str, Any]]) -> list[_Run]:
    trims: dict[tuple, TrimPoint] = {}
    runs = []
    for s in scenarios:
        key = (s["model"], s.get("plant"), start_conditions(s))
        if key not in trims:
            trims[key] = start_trim(s)
        point = trims[key]
        inputs = run_inputs(s, point.state, point.input)
        init = load_loop(inputs.structure, s["model"]).init
        xi = np.asarray(init(inputs.x0, inputs.u0, inputs.P)).ravel()
        runs.append(_Run(s, point, inputs, xi, np.zeros(len(summary_index(model_of(s)))), []))
    return runs


def _roll_lanes(loop: BatchLoop, runs: list[_Run], chunks: list[tuple[int, int]],
                log: bool) -> float:
    """Advance up to loop.lanes runs through chunks in one call per chunk; the wall time."""
    lanes, s = loop.lanes, loop.structure
    model = load_definition(loop.model_name)
    n_cols, at, run = len(log_columns(model)), summary_index(model), run_layout(model).offsets
    padded = runs + [runs[0]] * (lanes - len(runs))  # idle lanes: no steps (k_end = k_start)
    X = np.stack([r.xi for r in padded])
    P = np.stack([r.inputs.P for r in padded])
    R = np.stack([r.inputs.run for r in padded])
    A = np.stack([r.acc for r in padded])
    X_out, A_out = np.empty_like(X), np.empty_like(A)
    L_out = np.empty((lanes, s.log_rows, n_cols)) if log else None
    buffer, call = loop.rollout.buffer()
    for i, array in enumerate((X, P, R, A)):
        buffer.set_arg(i, memoryview(array))
    if L_out is not None:
        buffer.set_res(0, memoryview(L_out))
    buffer.set_res(1, memoryview(X_out))
    buffer.set_res(2, memoryview(A_out))
    start = time.perf_counter()
    with held_signals() as noted:
        for k_start, k_end in chunks:
            for lane, r in enumerate(padded):
                idle = lane >= len(runs) or r.stopped
                R[lane, run["k_start"]] = k_start
                R[lane, run["k_end"]] = k_start if idle else k_end
                R[lane, run["log_end"]] = 1.0 if k_end == r.inputs.n_steps and not idle else 0.0
            call()
            if buffer.ret():
                raise RuntimeError("the batched rollout refused its run vectors")
            for lane, r in enumerate(runs):
                if r.stopped:
                    continue
                r.acc = A_out[lane].copy()
                r.xi = X_out[lane].copy()
                rows = int(r.acc[at["rows"]])
                r.pieces.append(L_out[lane, :rows].copy() if L_out is not None
                                else np.empty((0, n_cols)))
                r.stopped = bool(r.acc[at["status"]])
                X[lane], A[lane] = r.xi, r.acc
            if noted or all(r.stopped for r in runs):
                break
    return time.perf_counter() - start


def _result(r: _Run, wall: float, log: bool) -> SimResult:
    s, acc, xi = r.scenario, r.acc, r.xi
    rows = np.concatenate(r.pieces)
    return SimResult(scenario=s, trim=r.point, log=rows if log else rows[:0], final_state=xi,
                     metrics=metrics_from(acc, s, wall, rows), divergence=divergence_of(acc, xi, s))


def simulate_batch(scenarios: Sequence[dict[str, Any]], *, lanes: int = DEFAULT_LANES,
                   log: bool = True, chunk_steps: int | None = None) -> list[SimResult]:
    """simulate() of every resolved scenario, in input order, `lanes` runs per compiled call.

    Runs of one model, one structure and one slicing share calls (a lane's result does not depend on its
    lane nor on the other lanes: a run alone in a call, the other lanes idle, gives the same
    numbers); lanes = 1 is the scalar rollout. log=False drops the logged rows once the
    metrics are made (each result's log is empty): what a campaign needs, metrics only. A run's wall_seconds is its share of its
    call's time."""
    if isinstance(lanes, bool) or not isinstance(lanes, int) or not 1 <= lanes <= MAX_LANES:
        raise ValueError(f"lanes: got {lanes!r}; expected an integer in 1..{MAX_LANES}")
    if lanes == 1:
        return [_without_log(simulate(s, chunk_steps=chunk_steps), log) for s in scenarios]
    runs = prepare_runs(scenarios)
    groups: dict[tuple, list[int]] = {}
    for i, r in enumerate(runs):
        key = (r.scenario["model"], r.inputs.structure, tuple(chunk_bounds(r.inputs, chunk_steps)))
        groups.setdefault(key, []).append(i)
    results: list[SimResult | None] = [None] * len(runs)
    for (model_name, structure, chunks), members in groups.items():
        loop = load_batch(structure, lanes, model_name)
        for start in range(0, len(members), lanes):
            part = members[start:start + lanes]
            wall = _roll_lanes(loop, [runs[i] for i in part], list(chunks), True)
            for i in part:
                results[i] = _result(runs[i], wall / len(part), log)
    return results  # type: ignore[return-value]


def _without_log(result: SimResult, log: bool) -> SimResult:
    if log:
        return result
    from dataclasses import replace

    return replace(result, log=result.log[:0])
