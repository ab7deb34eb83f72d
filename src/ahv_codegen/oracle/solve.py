"""Solving the oracle's NLP with IPOPT (CasADi's nlpsol, exact derivatives) and checking it.

IPOPT's own status decides between optimal, infeasible and failed; an optimal answer is then
checked on the per-step trajectory (continuity, every envelope, rate and position limit) and is
"failed" if it does not hold: a number is reported only for a solution that holds.
"""

from __future__ import annotations

import contextlib
import signal
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, replace
from typing import Any

import casadi as ca
import numpy as np

from ..compiled.params import condition_values
from ..core.scenario import model_of
from ..sim.open_loop import Drive, envelope_violation, plant_model
from ..sim.simulate import take_effect
from .feasible import interval_replay
from .problem import (Nlp, Window, build, commands, initial_guess, rollout, shooting_states,
                      tightened)

#: IPOPT statuses read as an optimum (to IPOPT's tolerance) and as a proof of infeasibility.
OPTIMAL = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
INFEASIBLE = ("Infeasible_Problem_Detected",)
#: How far a checked solution may miss a limit or continuity (relative): IPOPT's tolerance.
CHECK_TOL = 1e-7
#: The plant stepped from the start departs from IPOPT's trajectory when its window cost is
#: above that trajectory's by more than this (relative): an open-loop unstable plant amplifies
#: IPOPT's continuity residuals, and the bound is the trajectory IPOPT optimised, proved
#: interval by interval, not the drift of its commands replayed open loop.
DRIFT = 1e-6

IPOPT_OPTIONS = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
                 "ipopt.tol": 1e-8, "ipopt.constr_viol_tol": 1e-9, "ipopt.max_iter": 500,
                 "ipopt.mu_strategy": "adaptive", "ipopt.acceptable_constr_viol_tol": 1e-6,
                 # the final multipliers of the bounds would need derivatives of the
                 # compiled intervals CasADi does not have (its own: see compiled.py)
                 "calc_lam_p": False, "calc_lam_x": False}


@dataclass(frozen=True)
class Solution:
    """What IPOPT returned, read: status, and for an optimum the per-step trajectory of the
    plant under its inputs and the cost of that trajectory."""

    status: str  # optimal | infeasible | failed
    ipopt_status: str
    iterations: int
    seconds: float
    reason: str  # why failed ("" otherwise)
    cost: float | None = None
    #: (N, n_x): the state after each step: of the plant stepped from the start, or, where
    #: that leaves the envelope and the intervals stepped from their nodes do not (`replay`),
    #: of the shooting trajectory
    x: np.ndarray | None = None
    u: np.ndarray | None = None  # (N, n_u): the input applied at each step
    cmd: np.ndarray | None = None  # (N, n_u): the commands that apply u
    #: where IPOPT converged (also when its answer did not hold): the shooting nodes (M + 1,
    #: n_x) and the states after each step of each interval started from its node (N, n_x),
    #: the trajectory the NLP constrains, which the plant stepped from the start (x) follows
    #: only as far as the plant's open-loop instability lets IPOPT's continuity residuals grow
    nodes: np.ndarray | None = None
    shooting: np.ndarray | None = None
    #: "" where x is the plant stepped from the start; else how the shooting trajectory was
    #: proved (feasible.interval_replay: the plant too unstable open-loop to follow the window)
    replay: str = ""


def window_cost(model: Any, x: np.ndarray, drive: Drive, w: Window) -> float:
    """The weighted mean squared output errors of the per-step states x over the window."""
    e = x[:, list(model.output_indices)] - drive.ref
    return float(np.mean(e**2 @ np.asarray(w.weights)))


def check(s: dict[str, Any], w: Window, nlp: Nlp, x: np.ndarray, u: np.ndarray,
          cmd: np.ndarray) -> str:
    """'' if the per-step trajectory meets every limit, else what it misses."""
    model = model_of(s)
    hit = envelope_violation(s, x)
    if hit is not None:
        return f"{hit[1]} at step {w.start.k0 + hit[0] + 1}"
    cond = condition_values(s)
    du = np.diff(np.vstack([nlp.u_start, u]), axis=0)
    for j, name in enumerate(model.input_names):
        lo, hi = s["limits"][name]
        if np.any(cmd[:, j] < lo) or np.any(cmd[:, j] > hi):
            return f"{name} command outside its limits"
        step = cond["rate_step"][j]
        if step > 0 and np.abs(du[:, j]).max() > step:
            return f"{name} faster than its rate limit"
    return ""


@contextlib.contextmanager
def interruptible() -> Iterator[list[int]]:
    """A SIGINT or SIGTERM during the solve stops IPOPT, then takes effect as anywhere else.

    CasADi runs Python's handler inside the solve and turns what it raises into an IPOPT status
    (NonIpopt_Exception_Thrown, User_Requested_Stop): the command's Interrupted (exit 130/143,
    nothing written) would come back as a failed solve, written as a result. So each signal is
    noted and raised as KeyboardInterrupt to stop IPOPT, and once the solve has returned it goes
    to the handler installed before (see take_effect). A signal ignored before stays ignored;
    outside the main thread nothing changes."""
    if threading.current_thread() is not threading.main_thread():
        yield []
        return
    noted: list[int] = []
    previous = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}

    def stop(signum: int, _frame: object) -> None:
        noted.append(signum)
        raise KeyboardInterrupt

    for sig, handler in previous.items():
        if handler != signal.SIG_IGN:
            signal.signal(sig, stop)
    try:
        yield noted
    except KeyboardInterrupt:
        if not noted:
            raise
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    take_effect(list(dict.fromkeys(noted)), previous)


def solve(s: dict[str, Any], w: Window, drive: Drive,
          guess: tuple[np.ndarray, np.ndarray] | None = None) -> Solution:
    """Build and solve the window's NLP; read and check what IPOPT returns.

    First the relaxation with the envelope at the interval nodes only (problem.build): where
    its optimum's shooting trajectory (what the full problem constrains) meets the envelope,
    tightened as the full problem's, at every step, it is the full problem's optimum (a
    relaxation's optimum inside the smaller set is optimal there, whether or not the plant
    stepped from the start follows it); only otherwise is the full problem solved, from it. A relaxation found infeasible is the
    answer: what misses the envelope at the nodes misses it at their steps. guess: the states
    and inputs per step of an earlier answer to start IPOPT from (default: the start held)."""
    first = _solve(s, w, drive, False, guess)
    if first.status == "infeasible" or (first.shooting is not None and envelope_violation(
            {**s, "envelope": tightened(s)}, first.shooting) is None):
        return first
    if first.x is not None:
        guess = (first.shooting, first.u)
    second = _solve(s, w, drive, True, guess)
    return replace(second, iterations=first.iterations + second.iterations,
                   seconds=first.seconds + second.seconds)


def _solve(s: dict[str, Any], w: Window, drive: Drive, every_step: bool,
           guess: tuple[np.ndarray, np.ndarray] | None) -> Solution:
    nlp = build(s, w, drive, every_step)
    solver = ca.nlpsol("oracle", "ipopt", nlp.problem, {**IPOPT_OPTIONS, **nlp.options})
    begin = time.perf_counter()
    with interruptible():
        res = solver(x0=nlp.guess if guess is None else initial_guess(nlp, w, *guess),
                     lbx=nlp.lbx, ubx=nlp.ubx, lbg=nlp.lbg, ubg=nlp.ubg)
    seconds = time.perf_counter() - begin
    stats = solver.stats()
    ipopt_status, iterations = str(stats["return_status"]), int(stats["iter_count"])
    if ipopt_status in INFEASIBLE:
        return Solution("infeasible", ipopt_status, iterations, seconds, "")
    if ipopt_status not in OPTIMAL:
        return Solution("failed", ipopt_status, iterations, seconds,
                        f"IPOPT stopped: {ipopt_status}")
    model, plant = model_of(s), plant_model(s)
    u = np.asarray(nlp.inputs(res["x"])).T
    x = rollout(model, plant, s["dt"], w.start.x, u, drive)
    cmd = commands(s, w.start, u)
    nodes = np.asarray(nlp.nodes(res["x"])).T
    shooting = shooting_states(model, plant, s["dt"], nodes, u, w.interval, drive)
    problem, replay = check(s, w, nlp, x, u, cmd), ""
    departs = ("it leaves the envelope" if envelope_violation(s, x) is not None
               else "its cost is above the trajectory's" if window_cost(model, x, drive, w)
               > window_cost(model, shooting, drive, w) * (1 + DRIFT) else "")
    if departs and not check(s, w, nlp, shooting, u, cmd):
        replay = interval_replay(s, w, nodes, u, cmd, departs)[0]
        if replay:
            x, problem = shooting, ""
    cost = window_cost(model, x, drive, w)
    if not np.isfinite(cost) or problem:
        return Solution("failed", ipopt_status, iterations, seconds,
                        f"the solution does not hold: {problem or 'non-finite cost'}",
                        None, x, u, cmd, nodes, shooting)
    return Solution("optimal", ipopt_status, iterations, seconds, "", cost, x, u, cmd, nodes,
                    shooting, replay)
