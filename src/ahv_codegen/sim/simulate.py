"""Run a scenario through the compiled closed loop and return a result object.

A run is a few casadi.external calls into the compiled rollout, each a slice of at most
MAX_SLICE_STEPS steps (about half a second) whose logged rows fit the compiled log buffer. The
driver carries its accumulators and the loop state across calls, so the numbers are those of
one call. Between slices Python takes signals: SIGINT and SIGTERM arriving during a slice are
held (never raised inside a CasADi call) and delivered when it returns, within a second.
"""

from __future__ import annotations

import contextlib
import functools
import signal
import threading
import time
from dataclasses import dataclass
from typing import Any, Callable, Iterator

import numpy as np

from .cycle import line_ratio
from ..derive.loop_layout import log_columns, run_layout, status_texts, summary_fields
from ..derive.model_def import ModelDefinition
from ..derive.models import load as load_definition
from ..compiled.loop_library import CompiledLoop, load_loop
from ..compiled.model import load_model
from ..compiled.params import RunInputs, run_inputs, step_counts
from ..core.scenario import model_of, plant_key
from ..core.statuses import run_status
from ..compiled.params import steps as steps_of
from .trim import TrimPoint, trim

@functools.lru_cache(maxsize=None)
def summary_index(model: ModelDefinition) -> dict[str, int]:
    """Where each of the driver's accumulators sits (summary_fields of the model)."""
    return {name: i for i, name in enumerate(summary_fields(model))}


@dataclass(frozen=True)
class Divergence:
    """Why and when a run stopped early."""

    reason: str
    time: float
    step: int
    state: np.ndarray  # plant state x (the model's n_states) at that step


@dataclass(frozen=True)
class SimResult:
    """One closed-loop run: the scenario, the logged rows, metrics over every step."""

    scenario: dict[str, Any]
    trim: TrimPoint
    log: np.ndarray  # (rows, len(columns))
    metrics: dict[str, Any]
    final_state: np.ndarray  # loop state xi at the last step reached
    divergence: Divergence | None = None
    states: dict[int, np.ndarray] | None = None  # loop state xi at the steps asked for

    @property
    def columns(self) -> tuple[str, ...]:
        """The log's columns: those of the model the scenario flies."""
        return log_columns(model_of(self.scenario))

    def __getitem__(self, column: str) -> np.ndarray:
        return self.log[:, self.columns.index(column)]

    @property
    def diverged(self) -> bool:
        return self.divergence is not None


def after_switch(model: ModelDefinition) -> tuple[str, ...]:
    """Metrics that need samples after the uncertainty switch: None (JSON null) without any."""
    ys = [o.state for o in model.outputs]
    return tuple(f"rms_{y}_after" for y in ys) + tuple(f"max_abs_{y}_after" for y in ys)


def metrics_from(acc: np.ndarray, s: dict[str, Any], wall: float,
                 log: np.ndarray | None = None) -> dict[str, Any]:
    """The metrics.json keys (SI; error = output - filtered reference) from the accumulators
    and the logged rows (osc_line: sim/cycle.py), named by the model's outputs and inputs (the
    AHV: rms_V, rms_h, tv_eta_c, osc_delta_e).

    A metric without data is None, never 0: the after-switch ones of a run that stopped before
    the switch, the final-window ones of a run that stopped before that window, osc_<lagged>
    without a whole window after the switch, osc_line without a spectrum after the settle, all
    of them for a run with no step. Oscillating: osc_<lagged> above its bound and, where the log
    gives a spectrum, osc_line above its (a line, not noise); without one, osc_<lagged> alone.
    """
    model = model_of(s)
    a = {name: float(acc[i]) for name, i in summary_index(model).items()}
    steps, after = int(a["steps_done"]), int(a["steps_after"])
    track = s["track"]
    ys, us = [o.state for o in model.outputs], model.input_names
    lagged = model.loop.lagged_input

    def ratio(value: float, count: int) -> float | None:
        return value / count if count else None

    def rms(total: float, count: int) -> float | None:
        return (total / count) ** 0.5 if count else None

    duration = steps * s["dt"]
    in_final = steps > max(0, step_counts(s)[0] - steps_of(track["final_window"], s["dt"]))
    windows = int(a["osc_windows"])
    osc = a["osc_max"] / track["osc_window"] if windows else None
    diverged = int(a["status"]) != 0
    lost = not diverged and steps > 0 and (
        any(a[f"max_abs_{y}"] > track[f"peak_{y}"] for y in ys)
        or any(a[f"max_abs_{y}_final"] > track[f"final_{y}"] for y in ys))
    line = None
    if log is not None and len(log) and osc is not None:
        columns = log_columns(model)
        t0 = s["uncertainty"]["t_switch"] + track["osc_settle"]
        line = line_ratio(log[:, columns.index("t")], log[:, columns.index(lagged)], t0)
    oscillating = osc is not None and osc > track[f"osc_{lagged}"] and (
        line is None or line > track["osc_line"])
    status = run_status(diverged, lost, oscillating)
    out = {
        **{f"rms_{y}": rms(a[f"sum_e_{y}2"], steps) for y in ys},
        **{f"rms_{y}_after": rms(a[f"sum_e_{y}2_after"], after) for y in ys},
        **{f"max_abs_{y}": a[f"max_abs_{y}"] if steps else None for y in ys},
        **{f"max_abs_{y}_after": a[f"max_abs_{y}_after"] for y in ys},
        **{f"tv_{u}": ratio(a[f"tv_{u}"], duration) for u in us},
        **{f"sat_{u}": ratio(a[f"sat_{u}_steps"], steps) for u in us},
        "rbf_off_grid": ratio(a["off_grid_steps"], steps),
        f"osc_{lagged}": osc, "osc_line": line,
        **{f"max_abs_{y}_final": a[f"max_abs_{y}_final"] if in_final else None for y in ys},
        "guard_steps": int(a["guard_steps"]),
        "t_final": s["t_final"], "dt": s["dt"], "steps": steps,
        "controller": s["controller"], "delta": s["uncertainty"]["delta"],
        "diverged": diverged, "lost_track": lost, "oscillating": oscillating, "status": status,
        "wall_seconds": wall,
    }
    if not after:
        out.update(dict.fromkeys(after_switch(model)))
    return out


#: The longest slice of a run in one call: about half a second of the compiled rollout.
MAX_SLICE_STEPS = 800_000


def chunk_bounds(inputs: RunInputs, chunk_steps: int | None) -> list[tuple[int, int]]:
    """Step ranges of the calls: slices aligned to the log interval, each short enough to be
    interrupted within a second and to log no more rows than the compiled buffer holds."""
    n, every = inputs.n_steps, inputs.log_every
    size = min(chunk_steps or n, MAX_SLICE_STEPS, (inputs.structure.log_rows - 1) * every)
    size = max(every, size // every * every)
    return [(k, min(k + size, n)) for k in range(0, n, size)] or [(0, 0)]


@contextlib.contextmanager
def held_signals() -> Iterator[list[int]]:
    """SIGINT and SIGTERM noted, not raised, while the body runs (the main thread only); on
    exit each one noted goes to the handler that was installed before (see take_effect). An
    ignored one stays ignored: a pool worker's Ctrl-C must not cut its run short."""
    if threading.current_thread() is not threading.main_thread():
        yield []
        return
    noted: list[int] = []
    previous = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    for sig, handler in previous.items():
        if handler != signal.SIG_IGN:
            signal.signal(sig, lambda signum, _frame: noted.append(signum))
    try:
        yield noted
    finally:  # even when the body raised: the interrupt wins over its error
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        take_effect(list(dict.fromkeys(noted)), previous)


def take_effect(signals: list[int], handlers: dict[int, Any]) -> None:
    """Deliver each signal to its handler in order, the later ones even if an earlier handler
    raises: a worker that ignores the terminal's SIGINT must still die of the SIGTERM that
    follows it (else it blocks on a queue nobody reads and its pool waits for it forever)."""
    if not signals:
        return
    signum, handler = signals[0], handlers[signals[0]]
    try:
        if callable(handler):
            handler(signum, None)
        elif handler == signal.SIG_DFL:
            signal.raise_signal(signum)
    finally:
        take_effect(signals[1:], handlers)


def start_conditions(s: dict[str, Any]) -> tuple[float, ...]:
    """The trim conditions the run starts at (the AHV: V, h), from the scenario's [initial]."""
    return tuple(s["initial"][name] for name in model_of(s).trim.conditions)


def start_trim(s: dict[str, Any]) -> TrimPoint:
    """The trim the run starts at (the paper: at cruise, the default): of the plant's model
    (the scenario's `plant`, else its `model`), the system flown."""
    return trim(*start_conditions(s), model=load_model(plant_key(s)))


def divergence_of(acc: np.ndarray, xi: np.ndarray, s: dict[str, Any]) -> Divergence | None:
    """Why and when the run stopped early, from its accumulators and last loop state."""
    model = model_of(s)
    at = summary_index(model)
    status = int(acc[at["status"]])
    if not status:
        return None
    step = int(acc[at["fail_step"]])
    return Divergence(status_texts(model)[status], step * s["dt"], step,
                      xi[:model.n_states].copy())


def split_at(chunks: list[tuple[int, int]], at: tuple[int, ...]) -> list[tuple[int, int]]:
    """chunks cut at the steps in at, so a call ends at each of them."""
    cuts = sorted(set(at))
    out = []
    for a, b in chunks:
        inner = [k for k in cuts if a < k < b]
        out += list(zip([a, *inner], [*inner, b]))
    return out


def simulate(scenario: dict[str, Any], *, chunk_steps: int | None = None,
             on_chunk: Callable[[int], None] | None = None,
             state_steps: tuple[int, ...] = ()) -> SimResult:
    """Run the resolved scenario; chunk_steps splits it into calls (progress via on_chunk);
    the loop state at each of state_steps is kept (SimResult.states)."""
    point = start_trim(scenario)
    inputs = run_inputs(scenario, point.state, point.input)
    loop = load_loop(inputs.structure, scenario["model"])
    chunks = split_at(chunk_bounds(inputs, chunk_steps), state_steps)
    return rollout(loop, inputs, scenario, point, chunks, on_chunk, state_steps)


class RolloutBuffers:
    """The rollout's inputs and outputs as numpy memory CasADi reads and writes in place
    (Function.buffer): no DM is made per call, and each slice's logged rows land straight at
    their place in one log array for the whole run, so the log is written once."""

    def __init__(self, loop: CompiledLoop, inputs: RunInputs, xi0: np.ndarray) -> None:
        f = loop.rollout
        self.summary = summary_index(load_definition(loop.model_name))
        self.buffer, self.trigger = f.buffer()
        self.xi = np.array(xi0, dtype=float)
        self.P = np.array(inputs.P, dtype=float)
        self.run = np.array(inputs.run, dtype=float)
        self.acc = np.zeros(len(self.summary))
        self.xi_out, self.acc_out = np.zeros_like(self.xi), np.zeros_like(self.acc)
        self.cols, self.rows_per_call = f.size1_out(0), f.size2_out(0)
        total = inputs.n_steps // inputs.log_every + 1
        self.log = np.empty((self.cols, total + self.rows_per_call), order="F")
        self.rows = 0
        for i, array in enumerate((self.xi, self.P, self.run, self.acc)):
            self.buffer.set_arg(i, memoryview(array))
        self.buffer.set_res(1, memoryview(self.xi_out))
        self.buffer.set_res(2, memoryview(self.acc_out))

    def call(self) -> None:
        """One slice: its rows go after the rows so far; the state and accumulators carry on."""
        window = self.log[:, self.rows:self.rows + self.rows_per_call].reshape(-1, order="F")
        self.buffer.set_res(0, memoryview(window))
        self.trigger()
        self.rows += int(self.acc_out[self.summary["rows"]])
        self.xi[:] = self.xi_out
        self.acc[:] = self.acc_out


def rollout(loop: CompiledLoop, inputs: RunInputs, s: dict[str, Any], point: TrimPoint,
             chunks: list[tuple[int, int]], on_chunk: Callable[[int], None] | None,
             state_steps: tuple[int, ...] = ()) -> SimResult:
    start = time.perf_counter()
    model = load_definition(loop.model_name)
    run = run_layout(model)
    io = RolloutBuffers(loop, inputs, np.asarray(loop.init(inputs.x0, inputs.u0, inputs.P)).ravel())
    states = {0: io.xi.copy()} if 0 in state_steps else {}
    with held_signals() as noted:
        for k_start, k_end in chunks:
            io.run[run.slice("k_start")] = k_start
            io.run[run.slice("k_end")] = k_end
            io.run[run.slice("log_end")] = 1.0 if k_end == inputs.n_steps else 0.0
            io.call()
            if k_end in state_steps and int(io.acc[io.summary["steps_done"]]) == k_end:
                states[k_end] = io.xi.copy()
            if on_chunk:
                on_chunk(int(io.acc[io.summary["steps_done"]]) - k_start)
            if io.acc[io.summary["status"]] or noted:
                break
    acc, xi = io.acc, io.xi
    wall = time.perf_counter() - start
    return SimResult(scenario=s, trim=point, log=io.log[:, :io.rows].T, final_state=xi,
                     metrics=metrics_from(acc, s, wall, io.log[:, :io.rows].T),
                     divergence=divergence_of(acc, xi, s), states=states)
