"""Is the recovery window flyable at all? The question of the flyable ceiling (margin
--oracle), cheaper than the tracking oracle's and answered only by a proof.

Flyable means: some commands keep the compiled plant inside the envelope at every step of
[t_switch, t_switch + 20 s] from the trim before the switch, through the scenario's actuators.
Each claim is proved by replaying its commands through the compiled plant at dt (open_loop:
the emitted model's C, the actuators' saturation, lag and rate limits per step) from the
start, or, where the plant is too unstable open-loop for any commands to be followed that long,
over each interval from IPOPT's shooting node (flies_per_interval); the commands come from the
first of these that holds:
1. witnesses, replayed as they are: the trim's commands held, and commands that flew another
   Delta or an identical corner (the caller's; one replay, a fraction of a second);
2. IPOPT on the oracle's NLP with zero cost (weights 0: a pure feasibility problem, at the
   default 10 ms interval), the envelope at the nodes first (solve.solve: the relaxation; where
   its answer misses a step, the full problem), the envelope tightened by MARGIN, then, if
   that is not flown, as the tracking oracle's. IPOPT's answer is replayed too.
Not flyable: IPOPT's Infeasible_Problem_Detected on the untightened NLP (the oracle's input
class at 10 ms: the same claim as the tracking oracle's `infeasible`, never from a tightened
problem or a witness that failed), or `failed` (IPOPT stopped otherwise, or its answer did not
hold in the replay): counted as not flyable, never as a pass.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np


#: IPOPT is asked first with the envelope tightened by this much (relative: 5e-5 rad of alpha,
#: 0.6 m/s, 4.5 m): a zero-cost answer may ride a limit, and the replay, which meets IPOPT's
#: answer only to its tolerance and the continuity residuals' growth over the window, must
#: stay inside the envelope itself. Only the untightened problem's infeasibility counts.
MARGIN = 1e-4
#: The largest gap (relative to the state, absolute below 1) between an interval replayed from
#: its node and the next node that still counts as one trajectory: IPOPT's continuity residuals
#: are about 1e-12, the compiled model and CasADi's differ by rounding.
GAP = 1e-8


@dataclass(frozen=True)
class Witness:
    """Commands per step over the recovery window and where they come from."""

    source: str
    cmd: np.ndarray  # (N, n_u)


def flies(s: dict[str, Any], start: Any, cmd: np.ndarray) -> str | None:
    """None if cmd keeps the compiled plant in the envelope at every step from start, else
    where it leaves it."""
    from ..sim.open_loop import replay

    return replay(s, start, cmd).violation


def flies_per_interval(s: dict[str, Any], w: Any, nodes: np.ndarray, u: np.ndarray,
                       cmd: np.ndarray) -> tuple[str | None, float]:
    """(where it leaves the envelope or None, the largest gap between an interval's end and
    the next node, relative) of the compiled plant stepped over each interval from its
    shooting node (nodes (M + 1, n_x)) by the commands cmd, the actuators at each node holding
    the input applied before it (u: (N, n_u)): multiple shooting's own certificate, for a plant
    so unstable that a replay from the start cannot follow any open-loop commands (IPOPT's
    1e-12 residuals, or the rounding of another evaluation of the same model, grow e-fold in
    about half a second in some corners beyond Delta = 0.4)."""
    import casadi as ca

    from ..core.scenario import model_of
    from ..derive.loop_layout import actuator_slots
    from ..sim.open_loop import compiled_step, drive, envelope_violation

    model, m, M = model_of(s), w.interval, w.n_intervals
    n_x, slots = model.n_states, actuator_slots(model)
    f = compiled_step(s)
    xs = ca.MX.sym("xs", n_x + len(slots))
    c, p, d = (ca.MX.sym(name, f.size1_in(i)) for name, i in (("c", 2), ("p", 3), ("d", 4)))
    x_next, act_next, _ = f(xs[:n_x], xs[n_x:], c, p, d)
    acc = ca.Function("acc", [xs, c, p, d], [ca.vertcat(x_next, act_next)]).mapaccum(m).map(M)
    act = np.tile(w.start.act, (M, 1))  # the lag's output equals the ramp from its first step
    for i, (_kind, j) in enumerate(slots):
        act[1:, i] = u[m - 1:-1:m, j]
    dr = drive(s, w.start, w.n_steps)
    x = np.asarray(acc(np.c_[nodes[:-1], act].T, cmd.T, dr.p.T, dr.d.T))[:n_x].T
    gap = np.abs(x[m - 1::m] - nodes[1:]) / np.maximum(np.abs(nodes[1:]), 1.0)
    hit = envelope_violation(s, x)
    where = None if hit is None else f"{hit[1]} at t = {(w.start.k0 + hit[0] + 1) * s['dt']:.6g} s"
    return where, float(gap.max())


def interval_replay(s: dict[str, Any], w: Any, nodes: np.ndarray, u: np.ndarray,
                    cmd: np.ndarray, departs: str = "it leaves the envelope") -> tuple[str, str]:
    """(how flies_per_interval proves the shooting trajectory of commands, "") where it holds,
    else ("", why not): the proof for commands that, stepped from the start, depart from it
    (departs: how)."""
    miss, gap = flies_per_interval(s, w, nodes, u, cmd)
    if miss is None and gap <= GAP:
        return (f"each {w.interval * s['dt']:g} s interval from its shooting node (largest gap "
                f"{gap:.1e}, relative); from the start {departs}: open-loop unstable"), ""
    return "", miss or f"a gap of {gap:.1e} at a node"


def trim_held(s: dict[str, Any], w: Any) -> Witness:
    """The commands holding the start's trim (exact for the nominal plant)."""
    from .problem import commands, last_applied
    from ..core.scenario import model_of

    u = np.tile(last_applied(model_of(s), w.start.act), (w.n_steps, 1))
    return Witness("the trim's commands held", commands(s, w.start, u))


def flyable(s: dict[str, Any], witnesses: Sequence[Witness] = (), window: Any = None
            ) -> tuple[dict[str, Any], np.ndarray | None]:
    """(record, the commands that fly it or None) of s's recovery window (window: its Window
    with zero weights, recovery_window's, when the caller has it)."""
    from ..core.scenario import model_of
    from ..sim.open_loop import drive
    from .problem import tightened
    from .recovery import recovery_window
    from .solve import solve

    w = window or recovery_window(s, (0.0,) * len(model_of(s).outputs))
    begin = time.perf_counter()
    for wit in (trim_held(s, w), *witnesses):
        if flies(s, w.start, wit.cmd) is None:
            return ({"status": "feasible", "by": f"replay of {wit.source}",
                     "seconds": time.perf_counter() - begin}, wit.cmd)
    dr = drive(s, w.start, w.n_steps)
    record: dict[str, Any] = {"iterations": 0}
    for inner, how in (({**s, "envelope": tightened(s, MARGIN)}, f"IPOPT, zero cost, the "
                        f"envelope tightened by {MARGIN:g}"), (s, "IPOPT, zero cost")):
        sol = solve(inner, w, dr)
        record.update(status=sol.status, by=how, ipopt_status=sol.ipopt_status,
                      iterations=record["iterations"] + sol.iterations)
        record.pop("reason", None)
        if sol.status == "infeasible" or sol.cmd is None:
            if sol.status == "failed":
                record["reason"] = sol.reason
            continue
        miss = flies(s, w.start, sol.cmd)
        if miss is None:
            record.update(status="feasible", replay="the whole window from the start")
            break
        proof, why = interval_replay(s, w, sol.nodes, sol.u, sol.cmd)
        if proof:
            record.update(status="feasible", replay=proof)
            break
        record.update(status="failed", reason=f"IPOPT's answer does not hold in the replay: {why}")
    record["seconds"] = time.perf_counter() - begin
    return record, sol.cmd if record["status"] == "feasible" else None
