"""The scenario's plant without a controller: its actuators, the true p from the switch on, the
unmodeled terms and the filtered references, stepped as the closed loop steps them.

Two users: `sim --inputs` drives the compiled plant (the emitted model's C, casadi.external) by
given commands, and the oracle builds its optimal-control problem on the same step and checks
its solutions with this replay. The per-step rules are those of the compiled loop and of
reference_loop.py: commands saturated at the position limits, the lagged input's first-order
lag, then the rate limits against the last applied input; RK4 at dt with the inputs, p and the
unmodeled terms d(t_k) held over the step; p = p_true at steps k >= k_switch.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import casadi as ca
import numpy as np

from ..derive.loop_layout import actuator_slots, lagged_index, log_columns
from ..derive.model_def import ModelDefinition
from ..core.errors import InputError
from ..core.scenario import model_of, plant_key
from ..compiled.params import condition_values, steps
from .trim import TrimPoint

#: The file a run writes with its full loop state at the requested times (sim --state-at).
STATE_FILE = "states.npz"


@dataclass(frozen=True)
class Start:
    """Where an open-loop run or the oracle starts: step k0 (t = k0 dt), the plant state x, the
    actuator state (actuator_slots order) and the reference filters (y_d, y_d' per output)."""

    k0: int
    x: np.ndarray
    act: np.ndarray
    ref: np.ndarray
    ref_cmd: np.ndarray  # the commanded outputs the reference filters move to


@dataclass(frozen=True)
class Drive:
    """What acts on the plant over steps k0 .. k0 + n - 1 besides the inputs: p and the
    unmodeled terms per step (held over it), and the filtered references at the states after
    each step (row i: step k0 + i + 1)."""

    p: np.ndarray  # (n, n_params)
    d: np.ndarray  # (n, n_disturbance)
    ref: np.ndarray  # (n, n_outputs): y_d after each step


def reference_rk4(a1: float, a0: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """(A, b) of one RK4 step of y'' = a0 (cmd - y) - a1 y' on (y, y' - 0) for cmd = 1:
    r_next = A r + b cmd, the closed loop's reference step (linear, so RK4 is this affine map)."""
    M = np.array([[0.0, 1.0], [-a0, -a1]])
    c = np.array([0.0, a0])
    eye = np.eye(2)
    h = dt
    k1 = (M, c)
    k2 = (M @ (eye + h / 2 * k1[0]), M @ (h / 2 * k1[1]) + c)
    k3 = (M @ (eye + h / 2 * k2[0]), M @ (h / 2 * k2[1]) + c)
    k4 = (M @ (eye + h * k3[0]), M @ (h * k3[1]) + c)
    A = eye + h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
    b = h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
    return A, b


def reference_track(ref0: np.ndarray, cmd: np.ndarray, s: dict[str, Any], n: int) -> np.ndarray:
    """The filtered references (n + 1, 2 per output: y_d, y_d') from ref0 over n steps."""
    A, b = reference_rk4(s["reference"]["a1"], s["reference"]["a0"], s["dt"])
    out = np.empty((n + 1, len(ref0)))
    out[0] = ref0
    r = np.asarray(ref0, float).reshape(-1, 2).T  # (2, n_outputs)
    bc = np.outer(b, cmd)
    for k in range(n):
        r = A @ r + bc
        out[k + 1] = r.T.ravel()
    return out


def plant_model(s: dict[str, Any]) -> ModelDefinition:
    """The model whose equations the scenario's plant integrates: its `plant`, else its
    `model` (the controller's). The plant runs without a controller here, so the model's names
    (outputs, envelope, actuators, unmodeled terms) are read on the plant's states: a plant in
    other states than the model's (a state_map) is refused, in one line."""
    model = model_of(s)
    plant = model_of({"model": plant_key(s)})
    if plant.state_names != model.state_names:
        raise InputError(f"plant {s['plant']}: its states ({', '.join(plant.state_names)}) are "
                         f"not those of {s['model']} ({', '.join(model.state_names)}); an open-"
                         "loop run or the oracle steps a plant in its controller's states only")
    return plant


def trim_start(s: dict[str, Any], point: TrimPoint, k0: int) -> Start:
    """The trim at step k0 where the references are then: the references filtered from t = 0
    (at rest at the start trim point's outputs), the plant trimmed (nominal p) at their values
    at k0 and its actuators holding that trim, as a controller tracking them would be near."""
    from ..compiled.model import load_model
    from .trim import trim

    model, plant = model_of(s), plant_model(s)
    x = point.state
    cmd = np.array([x[i] + s["reference"][f"d{o.state}"]
                    for o, i in zip(model.outputs, model.output_indices)])
    ref0 = np.array([v for i in model.output_indices for v in (x[i], 0.0)])
    ref = reference_track(ref0, cmd, s, k0)[-1]
    at = dict(zip(point.definition.trim.conditions, point.conditions))
    at.update({o.state: ref[2 * i] for i, o in enumerate(model.outputs)})
    there = trim(*(at[c] for c in plant.trim.conditions),
                 model=load_model(plant_key(s)))
    act = np.array([there.input[j] for _kind, j in actuator_slots(model)])
    return Start(k0, there.state.copy(), act, ref, cmd)


def run_start(folder: Path, s: dict[str, Any], point: TrimPoint, k0: int) -> Start:
    """The loop state a run logged at step k0 (sim --state-at, STATE_FILE in folder)."""
    path = folder / STATE_FILE
    try:
        with np.load(path) as data:
            logged = {key: data[key] for key in ("step", "x", "act", "ref")}
    except (OSError, KeyError, ValueError) as exc:
        raise InputError(f"--from {folder}: no loop states ({STATE_FILE}: "
                         f"{getattr(exc, 'strerror', None) or exc}); run sim with "
                         f"--state-at {k0 * s['dt']:g}") from None
    hits = np.flatnonzero(logged["step"] == k0)
    if not len(hits):
        have = ", ".join(f"{k * s['dt']:g}" for k in logged["step"]) or "none"
        raise InputError(f"--from {folder}: no loop state at t = {k0 * s['dt']:g} s "
                         f"(logged at: {have}); run sim with --state-at {k0 * s['dt']:g}")
    i = hits[0]
    start = Start(k0, logged["x"][i].copy(), logged["act"][i].copy(), logged["ref"][i].copy(),
                  trim_start(s, point, 0).ref_cmd)
    if start.x.size != point.state.size or start.act.size != len(actuator_slots(model_of(s))):
        raise InputError(f"--from {folder}: its loop state is of another model than "
                         f"{s['model']}")
    return start


def drive(s: dict[str, Any], start: Start, n: int) -> Drive:
    """p, the unmodeled terms and the references over the n steps after start."""
    model = model_of(s)
    unc, dt = s["uncertainty"], s["dt"]
    k = start.k0 + np.arange(n)
    p_true = unc["delta"] * np.array(unc["signs"], float)
    active = (k >= steps(unc["t_switch"], dt))[:, None]
    amp, freq = (np.array(s["unmodeled"][key], float) for key in ("amplitude", "frequency"))
    d = amp[None, :] * np.sin(freq[None, :] * (k * dt)[:, None])
    ref = reference_track(start.ref, start.ref_cmd, s, n)[1:, 0::2]
    return Drive(np.where(active, p_true[None, :], 0.0), d, ref)


def disturbed(model: ModelDefinition, xdot: Any, d: Any) -> Any:
    """xdot plus the unmodeled terms d entering their states with their signs (step 8)."""
    add = [0] * model.n_states
    for j, entries in enumerate(model.loop.disturbance):
        for name, sign in entries:
            add[model.state_index(name)] = add[model.state_index(name)] + sign * d[j]
    return xdot + ca.vertcat(*add)


def rk4(rhs: Callable[[Any], Any], x: Any, dt: float) -> Any:
    """One classical RK4 step of x' = rhs(x) (inputs held over the step)."""
    k1 = rhs(x)
    k2 = rhs(x + dt / 2 * k1)
    k3 = rhs(x + dt / 2 * k2)
    k4 = rhs(x + dt * k3)
    return x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def _rate_limited(value: Any, last: Any, step: float) -> Any:
    return last + ca.fmin(ca.fmax(value - last, -step), step) if step > 0 else value


def actuator_step(s: dict[str, Any], cmd: Any, act: Any) -> tuple[Any, Any]:
    """(applied inputs, next actuator state) of one step from the commands: saturation, the
    lag of the lagged input, the rate limits (reference_loop.actuators without the delay)."""
    model, cond = model_of(s), condition_values(s)
    slots = actuator_slots(model)
    lag_j, gain = lagged_index(model), cond["lag_gain"]
    lo = [s["limits"][u][0] for u in model.input_names]
    hi = [s["limits"][u][1] for u in model.input_names]
    applied, nxt = [], [None] * len(slots)
    for j in range(model.n_inputs):
        c = ca.fmin(ca.fmax(cmd[j], lo[j]), hi[j])
        if j == lag_j:
            lag = act[slots.index(("lag", j))]
            c = lag + gain * (c - lag) if gain < 1 else c
            nxt[slots.index(("lag", j))] = c
        u = _rate_limited(c, act[slots.index(("last", j))], cond["rate_step"][j])
        nxt[slots.index(("last", j))] = u
        applied.append(u)
    return ca.vertcat(*applied), ca.vertcat(*nxt)


def compiled_step(s: dict[str, Any]) -> ca.Function:
    """(x, act, cmd, p, d) -> (x_next, act_next, u): one step of the compiled plant."""
    from ..compiled.model import load_model

    model = model_of(s)
    dyn = load_model(plant_key(s)).function("dynamics")
    x, cmd = ca.MX.sym("x", model.n_states), ca.MX.sym("cmd", model.n_inputs)
    act = ca.MX.sym("act", len(actuator_slots(model)))
    p, d = ca.MX.sym("p", model.n_params), ca.MX.sym("d", len(model.loop.disturbance))
    u, act_next = actuator_step(s, cmd, act)
    x_next = rk4(lambda xs: disturbed(model, dyn(xs, u, p), d), x, s["dt"])
    return ca.Function("open_loop_step", [x, act, cmd, p, d], [x_next, act_next, u])


@dataclass(frozen=True)
class Replay:
    """An open-loop run: states and applied inputs after each step (row i: step k0 + i + 1),
    the commands, the first envelope violation (None: none)."""

    start: Start
    x: np.ndarray
    u: np.ndarray
    cmd: np.ndarray
    ref: np.ndarray
    violation: str | None


def envelope_violation(s: dict[str, Any], x: np.ndarray) -> tuple[int, str] | None:
    """(row, reason) of the first row of x outside the scenario's envelope, or None."""
    model, env = model_of(s), s["envelope"]
    bad = np.zeros(len(x), bool)
    reasons = []
    for limit in sorted(model.envelope, key=lambda lim: lim.code):
        v = x[:, model.state_index(limit.state)]
        if limit.kind == "positive":
            out = ~(v > 0)
        elif limit.kind == "range":
            lo, hi = env[limit.state]
            out = ~((v >= lo) & (v <= hi))
        else:
            out = ~(np.abs(v) <= env[limit.field])
        reasons.append((out, limit.status))
        bad |= out
    if not bad.any():
        return None
    row = int(np.argmax(bad))
    return row, next(text for out, text in reasons if out[row])


def replay(s: dict[str, Any], start: Start, cmd: np.ndarray) -> Replay:
    """The compiled plant driven by cmd (one row per step from start.k0), in one call
    (mapaccum); rows after the first envelope violation are dropped."""
    n = len(cmd)
    dr = drive(s, start, n)
    f = compiled_step(s)
    n_x = start.x.size
    xs = ca.MX.sym("xs", n_x + start.act.size)
    c, p, d = (ca.MX.sym(name, f.size1_in(i)) for name, i in (("c", 2), ("p", 3), ("d", 4)))
    x_next, act_next, u = f(xs[:n_x], xs[n_x:], c, p, d)
    acc = ca.Function("acc", [xs, c, p, d], [ca.vertcat(x_next, act_next), u]).mapaccum(n)
    states, applied = acc(np.r_[start.x, start.act], cmd.T, dr.p.T, dr.d.T)
    x = np.asarray(states)[:n_x].T
    u = np.asarray(applied).T
    hit = envelope_violation(s, x)
    keep = n if hit is None else hit[0] + 1
    reason = None if hit is None else f"{hit[1]} at t = {(start.k0 + hit[0] + 1) * s['dt']:.6g} s"
    return Replay(start, x[:keep], u[:keep], cmd[:keep], dr.ref[:keep], reason)


def read_inputs(path: Path, s: dict[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    """(times, commands) of an inputs CSV: a header t, then the model's inputs by name; times
    increasing, on the step grid."""
    model = model_of(s)
    try:
        with open(path, encoding="utf-8") as fh:
            header = [c.strip() for c in fh.readline().split(",")]
            data = np.loadtxt(fh, delimiter=",", ndmin=2)
    except (OSError, ValueError) as exc:
        raise InputError(f"--inputs {path}: cannot read it "
                         f"({getattr(exc, 'strerror', None) or exc})") from None
    want = ["t", *model.input_names]
    if sorted(header) != sorted(want) or data.shape[1] != len(want):
        raise InputError(f"--inputs {path}: the columns must be {', '.join(want)}, "
                         f"found {', '.join(header)}")
    data = data[:, [header.index(c) for c in want]]
    if not len(data) or not np.isfinite(data).all():
        raise InputError(f"--inputs {path}: needs at least one row of finite numbers")
    t, dt = data[:, 0], s["dt"]
    k = np.round(t / dt)
    if np.any(np.abs(k * dt - t) > 1e-9 * max(1.0, float(np.abs(t).max()))) or np.any(np.diff(k) <= 0):
        raise InputError(f"--inputs {path}: the times must increase on the step grid "
                         f"(multiples of dt = {dt:g} s)")
    if k[0] < 0 or k[-1] >= steps(s["t_final"], dt):
        raise InputError(f"--inputs {path}: the times must be in [0, t_final = "
                         f"{s['t_final']:g} s)")
    return k.astype(int), data[:, 1:]


def held(k: np.ndarray, values: np.ndarray, k_end: int) -> np.ndarray:
    """One row per step from k[0] to k_end - 1: each row of values held until the next."""
    counts = np.diff(np.r_[k, k_end])
    return np.repeat(values, counts, axis=0)


def timeseries(s: dict[str, Any], r: Replay) -> tuple[tuple[str, ...], np.ndarray]:
    """(columns, rows) of an open-loop run in sim's columns that it has (t, states, references,
    errors, applied inputs, commands), one row per step from the start (row 0: the start)."""
    model = model_of(s)
    cols = log_columns(model)
    ys, us = [o.state for o in model.outputs], model.input_names
    wanted = (("t",) + model.state_names + tuple(f"{y}_ref" for y in ys)
              + tuple(f"e_{y}" for y in ys) + us + tuple(f"{u}_cmd" for u in us))
    assert all(c in cols for c in wanted)
    n = len(r.x)
    t = (r.start.k0 + np.arange(n + 1)) * s["dt"]
    x = np.vstack([r.start.x, r.x])
    ref = np.vstack([r.start.ref[0::2], r.ref])
    e = x[:, list(model.output_indices)] - ref
    last = [r.start.act[actuator_slots(model).index(("last", j))] for j in range(model.n_inputs)]
    u = np.vstack([last, r.u])
    cmd = np.vstack([np.full(model.n_inputs, math.nan), r.cmd])
    return wanted, np.column_stack([t, x, ref, e, u, cmd])


def state_steps(times: list[float] | None, s: dict[str, Any]) -> tuple[int, ...]:
    """The steps of --state-at's times (InputError unless on the step grid within the run)."""
    out = []
    for t in times or ():
        k = steps(t, s["dt"])
        if abs(k * s["dt"] - t) > 1e-9 * max(1.0, abs(t)) or not 0 <= t <= s["t_final"]:
            raise InputError(f"--state-at: {t:g} s is not a step of the run (multiples of "
                             f"dt = {s['dt']:g} s in [0, t_final = {s['t_final']:g}])")
        out.append(k)
    return tuple(out)


def states_bytes(s: dict[str, Any], states: dict[int, np.ndarray]) -> bytes:
    """STATE_FILE's content: per logged step its full loop state xi and its plant, reference
    and actuator parts (what --from reads)."""
    import io

    from ..compiled.params import structure_of
    from ..derive.loop_layout import loop_state_layout

    layout = loop_state_layout(structure_of(s), model=model_of(s))
    ks = sorted(states)
    xi = np.array([states[k] for k in ks]).reshape(len(ks), layout.size)
    buffer = io.BytesIO()
    np.savez(buffer, step=np.array(ks, dtype=np.int64), t=np.array(ks) * s["dt"], xi=xi,
             **{name: xi[:, layout.slice(name)] for name in ("x", "ref", "act")})
    return buffer.getvalue()


def run_metrics(s: dict[str, Any], r: Replay) -> dict[str, Any]:
    """metrics.json of an open-loop run: its status, the rms and peak tracking errors over its
    steps (None without a step), where it left the envelope."""
    model = model_of(s)
    e = r.x[:, list(model.output_indices)] - r.ref
    out: dict[str, Any] = {"mode": "open loop (--inputs)", "steps": len(r.x),
                           "t_start": r.start.k0 * s["dt"],
                           "status": "diverged" if r.violation else "ok",
                           "divergence": r.violation}
    for i, o in enumerate(model.outputs):
        out[f"rms_{o.state}"] = float(np.sqrt(np.mean(e[:, i] ** 2))) if len(e) else None
        out[f"max_abs_{o.state}"] = float(np.abs(e[:, i]).max()) if len(e) else None
    return out


def open_loop_run(s: dict[str, Any], path: Path, from_run: Path | None) -> Replay:
    """The compiled plant driven by the commands of the inputs file from its first row's time
    to t_final, each row held until the next: from the trim there (as the oracle starts) or
    from the loop state a run logged then (from_run)."""
    from .simulate import start_trim

    k, values = read_inputs(path, s)
    point = start_trim(s)
    start = run_start(from_run, s, point, int(k[0])) if from_run else trim_start(s, point, int(k[0]))
    return replay(s, start, held(k, values, steps(s["t_final"], s["dt"])))


def open_loop_files(s: dict[str, Any], r: Replay) -> dict[str, bytes]:
    """metrics.json, timeseries.csv/.npz and scenario.toml of an open-loop run."""
    import json

    from ..core import scenario as scenarios

    columns, rows = timeseries(s, r)
    return {"metrics.json": (json.dumps(run_metrics(s, r), indent=2) + "\n").encode(),
            "timeseries.csv": csv_bytes(columns, rows), "timeseries.npz": npz_bytes(columns, rows),
            "scenario.toml": scenarios.dumps(s).encode()}


def csv_bytes(columns: tuple[str, ...], rows: np.ndarray) -> bytes:
    import io

    buffer = io.StringIO()
    np.savetxt(buffer, rows, delimiter=",", fmt="%.17g", header=",".join(columns), comments="")
    return buffer.getvalue().encode()


def npz_bytes(columns: tuple[str, ...], rows: np.ndarray) -> bytes:
    import io

    buffer = io.BytesIO()
    np.savez(buffer, columns=np.array(columns), **{c: rows[:, i] for i, c in enumerate(columns)})
    return buffer.getvalue()
