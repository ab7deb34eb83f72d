"""Many runs per call: the lane-batched rollout (derive/batch_emit.py) from Python.

`simulate_batch(scenarios)` is `[simulate(s) for s in scenarios]`, computed AHV_LANES runs at a
time in one compiled call per slice: runs of one structure and one slicing (run length, log
interval) share a call, each in its own lane, with its own parameters, corner, noise seed,
switch time and envelope. Every lane computes the operations of the scalar rollout in the same
order, so its states and metrics are the scalar run's (tests/test_batch.py); a lane that
diverges or ends stops alone. `lanes=1` is the scalar path itself.

The batched library is generated on demand into the build cache, under a hash of the closed
loop's generation key (structure, model table, derive/ and templates/ sources, CasADi version)
and the lane count, then compiled like every other library.
"""

from __future__ import annotations

import functools
import hashlib
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import casadi as ca
import numpy as np

from .atomic import write_atomic
from .derive.models import DEFAULT
from .derive.models import load as load_definition
from .build import LibrarySpec, ensure_library
from .derive.loop_layout import loop_names
from .derive.loop_layout import (Structure, log_columns, loop_param_layout, loop_state_layout,
                                 run_layout)
from .loop_library import generated_source, generation_key, load_loop
from .params import RunInputs, model_of, run_inputs
from .simulate import (SimResult, _chunks, divergence_of, held_signals, metrics_from, simulate,
                       start_conditions, start_trim, summary_index)
from .trim import TrimPoint

#: Lanes per call, chosen by measurement (W in every lane, interleaved with the scalar rollout, on
#: this 2-core AVX-512 machine, default flags, stages on vectors of up to 8 lanes; median of 11
#: rounds): 4 lanes 2.90 x the scalar runs per second, 8 lanes 3.52 x, 16 lanes 3.12 x (its
#: working set no longer fits the first-level cache): 8.
DEFAULT_LANES = 8
MAX_LANES = 64


def batch_key(structure: Structure, lanes: int, model_name: str = DEFAULT) -> str:
    digest = hashlib.sha256(b"lane-batched rollout\0")
    digest.update(generation_key(structure, model_name).encode() + b"\0" + str(lanes).encode())
    return digest.hexdigest()


def batch_source(structure: Structure, lanes: int, model_name: str = DEFAULT) -> Path:
    """The C source of model_name's batched rollout, generated into the cache if it is not
    there."""
    def emit(folder: Path) -> None:
        from .derive.batch_emit import batch_source as text  # symbolic side, on demand

        source = text(structure, lanes, model)
        write_atomic(folder / f"{basename}.c", source.encode())

    model = load_definition(model_name)
    basename, key = loop_names(model).batch, batch_key(structure, lanes, model_name)
    return generated_source("batch-" + key[:20], f"{basename}.c", emit)


@dataclass(frozen=True)
class BatchLoop:
    structure: Structure
    lanes: int
    model_name: str
    library: Path
    rollout: ca.Function


@functools.lru_cache(maxsize=16)
def load_batch(structure: Structure, lanes: int = DEFAULT_LANES,
               model_name: str = DEFAULT) -> BatchLoop:
    if not 2 <= lanes <= MAX_LANES:
        raise ValueError(f"lanes must be in 2..{MAX_LANES} for the batched rollout, got {lanes}")
    model = load_definition(model_name)
    source = batch_source(structure, lanes, model_name)
    library = ensure_library(LibrarySpec(stem=source.stem, sources=(source,)))
    rollout = ca.external(loop_names(model).batch_rollout, str(library))
    expected = (loop_state_layout(structure, model=model).size, lanes)
    if (rollout.size1_in(0), rollout.size2_in(0)) != expected or \
            rollout.size1_in(1) != loop_param_layout(structure, model=model).size:
        raise RuntimeError(f"{library}: not the batched loop of this code's layouts; clear the "
                           "cache")
    return BatchLoop(structure, lanes, model_name, library, rollout)


@dataclass
class _Run:
    scenario: dict[str, Any]
    point: TrimPoint
    inputs: RunInputs
    xi: np.ndarray
    acc: np.ndarray
    pieces: list[np.ndarray]
    stopped: bool = False


def _prepare(scenarios: Sequence[dict[str, Any]]) -> list[_Run]:
    trims: dict[tuple, TrimPoint] = {}
    runs = []
    for s in scenarios:
        key = (s["model"], start_conditions(s))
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


def _result(r: _Run, wall: float) -> SimResult:
    s, acc, xi = r.scenario, r.acc, r.xi
    return SimResult(scenario=s, trim=r.point, log=np.concatenate(r.pieces), final_state=xi,
                     metrics=metrics_from(acc, s, wall), divergence=divergence_of(acc, xi, s),
                     columns=log_columns(model_of(s)))


def simulate_batch(scenarios: Sequence[dict[str, Any]], *, lanes: int = DEFAULT_LANES,
                   log: bool = True, chunk_steps: int | None = None) -> list[SimResult]:
    """simulate() of every resolved scenario, in input order, `lanes` runs per compiled call.

    Runs of one model, one structure and one slicing share calls (a lane's result does not depend on its
    lane nor on the other lanes: a run alone in a call, the other lanes idle, gives the same
    numbers); lanes = 1 is the scalar rollout. log=False skips the logged rows (each result's
    log is empty): what a campaign needs, metrics only. A run's wall_seconds is its share of its
    call's time."""
    if isinstance(lanes, bool) or not isinstance(lanes, int) or not 1 <= lanes <= MAX_LANES:
        raise ValueError(f"lanes: got {lanes!r}; expected an integer in 1..{MAX_LANES}")
    if lanes == 1:
        return [_without_log(simulate(s, chunk_steps=chunk_steps), log) for s in scenarios]
    runs = _prepare(scenarios)
    groups: dict[tuple, list[int]] = {}
    for i, r in enumerate(runs):
        key = (r.scenario["model"], r.inputs.structure, tuple(_chunks(r.inputs, chunk_steps)))
        groups.setdefault(key, []).append(i)
    results: list[SimResult | None] = [None] * len(runs)
    for (model_name, structure, chunks), members in groups.items():
        loop = load_batch(structure, lanes, model_name)
        for start in range(0, len(members), lanes):
            part = members[start:start + lanes]
            wall = _roll_lanes(loop, [runs[i] for i in part], list(chunks), log)
            for i in part:
                results[i] = _result(runs[i], wall / len(part))
    return results  # type: ignore[return-value]


def _without_log(result: SimResult, log: bool) -> SimResult:
    if log:
        return result
    from dataclasses import replace

    return replace(result, log=result.log[:0])
