"""The oracle's optimal-control problem on the true plant, as a sparse NLP (multiple shooting).

Decisions: the applied inputs U_j at the interval nodes (j = 1..M; U_0 is the last input applied
before the window). Within interval j the applied input is linear from U_j to U_{j+1}, so the
per-step rate limit |U_{j+1} - U_j| <= m rate dt is a linear constraint the per-step limiter never
cuts, and the lagged input's command that makes its lag output equal to that ramp is linear in
the step too (its position limits checked at the interval's first and last step are checked at
every step). The plant states X_j at the nodes are decisions as well; continuity X_{j+1} =
F(X_j, U_j, U_{j+1}) closes the shooting, F being m RK4 steps of the model's CasADi equations at
dt (casadi Function.map over the M intervals). Constraints every step: the envelope (V, h ranges,
|alpha|). Cost: the weighted mean squared tracking errors of the outputs against the filtered
references over the window's steps.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from ..derive.loop_layout import actuator_slots, lagged_index
from ..derive.model_def import ModelDefinition
from ..compiled.params import condition_values
from ..core.scenario import model_of
from ..sim.open_loop import Drive, Start, disturbed, plant_model, rk4
from .compiled import local_functions

#: Constraints of the NLP are tightened by this much (relative) so that the replay of a solution,
#: which IPOPT meets to its tolerance only, satisfies the scenario's limits themselves.
TIGHTEN = 1e-6


@dataclass(frozen=True)
class Window:
    """What is solved: the window's steps from start.k0, the interval in steps, the weights."""

    start: Start
    n_steps: int
    interval: int
    weights: tuple[float, ...]  # one per output (the AHV: V in 1/(m/s)^2, h in 1/m^2)

    @property
    def n_intervals(self) -> int:
        return self.n_steps // self.interval


@functools.lru_cache(maxsize=8)
def interval_function(model: ModelDefinition, plant: ModelDefinition, dt: float, m: int
                      ) -> ca.Function:
    """(x, u_a, u_b, P (n_p x m), D (n_d x m)) -> the states after each of m RK4 steps (n_x x m)
    of plant's equations with model's unmodeled terms (open_loop.plant_model: the same states),
    the applied input going linearly from u_a to u_b (reaching u_b at the last step)."""
    from ..derive.symbolic import build_model  # the symbolic side, where the NLP is made

    sym = build_model(plant)
    f = ca.Function("xdot", [sym.x, sym.u, sym.p], [sym.xdot])
    n_d = len(model.loop.disturbance)
    x = ca.SX.sym("x", model.n_states)
    ua, ub = ca.SX.sym("ua", model.n_inputs), ca.SX.sym("ub", model.n_inputs)
    P, D = ca.SX.sym("P", model.n_params, m), ca.SX.sym("D", n_d, m)
    states, xs = [], x
    for i in range(m):
        u = ua + (i + 1) / m * (ub - ua)
        xs = rk4(lambda z, u=u, i=i: disturbed(model, f(z, u, P[:, i]), D[:, i]), xs, dt)
        states.append(xs)
    return ca.Function("interval", [x, ua, ub, P, D], [ca.horzcat(*states)])


def rollout(model: ModelDefinition, plant: ModelDefinition, dt: float, x0: np.ndarray,
            u: np.ndarray, drive: Drive) -> np.ndarray:
    """The states (N, n_x) after each step from x0 with the applied inputs u (N, n_u) held over
    their steps: the plant itself (one interval of one step, accumulated), not the shooting
    nodes, so a solution's trajectory is what its inputs do whatever IPOPT's tolerance left
    in the continuity constraints."""
    step = interval_function(model, plant, dt, 1).mapaccum(len(u))
    return np.asarray(step(x0, u.T, u.T, drive.p.T, drive.d.T)).T


def shooting_states(model: ModelDefinition, plant: ModelDefinition, dt: float,
                    nodes: np.ndarray, u: np.ndarray, m: int, drive: Drive) -> np.ndarray:
    """The states (N, n_x) after each step of each interval of m steps started from its node
    (nodes (M + 1, n_x)) with the applied inputs u (N, n_u): the trajectory the NLP constrains."""
    M = len(nodes) - 1
    step = interval_function(model, plant, dt, 1).mapaccum(m).map(M)
    x = step(nodes[:-1].T, u.T, u.T, drive.p.T, drive.d.T)  # (n_x, m M), interval-major
    return np.asarray(x).T


def limited_states(model: ModelDefinition) -> tuple[int, ...]:
    """The states the envelope limits (a range or |x| <= limit), in the envelope's order."""
    return tuple(model.state_index(lim.state) for lim in model.envelope if lim.kind != "positive")


@functools.lru_cache(maxsize=8)
def shooting_function(model: ModelDefinition, plant: ModelDefinition, dt: float, m: int
                      ) -> ca.Function:
    """One shooting interval as the NLP sees it, all in SX so the mapped NLP stays small:
    (x, u_a, u_b, P, D, R (n_y x m references), W (n_y weights)) -> (x at the interval's end,
    the limited states after each step (n_limited x m), the sum of the weighted squared errors)."""
    inner = interval_function(model, plant, dt, m)
    n_y = len(model.outputs)
    args = [ca.SX.sym(n, *inner.sparsity_in(i).shape) for i, n in enumerate(inner.name_in())]
    R, W = ca.SX.sym("R", n_y, m), ca.SX.sym("W", n_y)
    xs = inner(*args)
    err = xs[list(model.output_indices), :] - R
    cost = ca.sum2(W.T @ (err * err))
    return ca.Function("shooting", [*args, R, W],
                       [xs[:, -1], xs[list(limited_states(model)), :], cost])


@dataclass(frozen=True)
class Nlp:
    """The NLP and what is needed to read its solution."""

    problem: dict[str, ca.MX]
    guess: np.ndarray
    lbx: np.ndarray
    ubx: np.ndarray
    lbg: np.ndarray
    ubg: np.ndarray
    x_scale: np.ndarray
    u_scale: np.ndarray
    u_start: np.ndarray  # U_0: the inputs last applied before the window
    inputs: ca.Function  # z -> the applied inputs at every step (n_u x N)
    nodes: ca.Function  # z -> the shooting nodes X_0 .. X_M (n_x x M + 1)
    options: dict[str, ca.Function]  # nlpsol's jac_g, grad_f, hess_lag from compiled.py


def last_applied(model: ModelDefinition, act: np.ndarray) -> np.ndarray:
    slots = actuator_slots(model)
    return np.array([act[slots.index(("last", j))] for j in range(model.n_inputs)])


def lag_state(model: ModelDefinition, act: np.ndarray) -> float:
    return float(act[actuator_slots(model).index(("lag", lagged_index(model)))])


def _tight(lo: float, hi: float, by: float = TIGHTEN) -> tuple[float, float]:
    pad = by * max(abs(lo), abs(hi), 1e-12)
    return lo + pad, hi - pad


def tightened(s: dict[str, Any], by: float = TIGHTEN) -> dict[str, Any]:
    """s's envelope tightened by `by` (relative; default: as the NLP constrains it)."""
    env = dict(s["envelope"])
    for lim in model_of(s).envelope:
        if lim.kind == "range":
            env[lim.state] = list(_tight(*env[lim.state], by))
        elif lim.kind != "positive":
            env[lim.field] = _tight(-env[lim.field], env[lim.field], by)[1]
    return env


def build(s: dict[str, Any], w: Window, drive: Drive, every_step: bool = True) -> Nlp:
    """The NLP of window w on scenario s's true plant driven by drive (p, d, references).

    every_step False: the envelope only at the nodes, as bounds on their states: a relaxation
    with a far smaller KKT system (the per-step rows are 3 per step, the nodes' bounds cost
    nothing), whose optimum is the full problem's wherever it meets the envelope at every step
    (solve.py checks that)."""
    model = model_of(s)
    n_x, n_u, m, M = model.n_states, model.n_inputs, w.interval, w.n_intervals
    cond = condition_values(s)
    x0, u0 = w.start.x, last_applied(model, w.start.act)
    x_scale = np.maximum(1e-3 * np.abs(x0), 1e-2)
    u_scale = np.maximum(1e-2 * np.abs(u0), 1e-2)
    z = ca.MX.sym("z", (n_x + n_u) * M)
    zx = ca.reshape(z[:n_x * M], n_x, M)
    zu = ca.reshape(z[n_x * M:], n_u, M)
    X = ca.horzcat(ca.DM(x0), ca.repmat(ca.DM(x0), 1, M) + ca.diag(ca.DM(x_scale)) @ zx)
    U = ca.horzcat(ca.DM(u0), ca.repmat(ca.DM(u0), 1, M) + ca.diag(ca.DM(u_scale)) @ zu)
    local = local_functions(model, plant_model(s), s["dt"], m)
    V = ca.vertcat(X[:, :-1], U[:, :-1], U[:, 1:])
    data = (drive.p.T, drive.d.T, drive.ref.T, ca.DM(w.weights))
    r_all, costs = local.local.map(M)(V, *data)
    x_end, limited = r_all[:n_x, :], r_all[n_x:, :]
    g, lbg, ubg = [], [], []

    def add(expr: ca.MX, lo: Any, hi: Any) -> None:
        expr = ca.vec(expr)
        g.append(expr)
        lbg.append(np.broadcast_to(lo, expr.shape[0]))
        ubg.append(np.broadcast_to(hi, expr.shape[0]))

    add(ca.diag(ca.DM(1 / x_scale)) @ (x_end - X[:, 1:]), 0.0, 0.0)  # continuity
    env = tightened(s)
    lims = [lim for lim in model.envelope if lim.kind != "positive"]
    bounds = [env[lim.state] if lim.kind == "range" else (-env[lim.field], env[lim.field])
              for lim in lims]
    if every_step:
        add(limited, np.tile([b[0] for b in bounds], w.n_steps),
            np.tile([b[1] for b in bounds], w.n_steps))
    n_nonlinear, n_groups = sum(e.shape[0] for e in g), len(g)
    dU = U[:, 1:] - U[:, :-1]
    for j in range(n_u):
        if cond["rate_step"][j] > 0:
            add(dU[j, :] / (m * cond["rate_step"][j]), -(1 - TIGHTEN), 1 - TIGHTEN)
    lag_j, gain = lagged_index(model), cond["lag_gain"]
    if gain < 1:  # the command making the lag output the ramp: at the first and last step
        slope = dU[lag_j, :] / m
        lag0 = ca.horzcat(ca.DM(lag_state(model, w.start.act)), U[lag_j, 1:-1])
        first = lag0 + (U[lag_j, :-1] + slope - lag0) / gain
        last = U[lag_j, :-1] + (m - 1) * slope + slope / gain
        lo, hi = _tight(*s["limits"][model.input_names[lag_j]])
        add(ca.vertcat(first, last), lo, hi)
    cost = ca.sum2(costs) / w.n_steps
    lbx = np.empty(z.shape[0])
    ubx = np.empty(z.shape[0])
    lbx[:n_x * M], ubx[:n_x * M] = -np.inf, np.inf
    if not every_step:  # the nodes' states X_1 .. X_M inside the envelope
        for i, (b_lo, b_hi) in zip(limited_states(model), bounds):
            lbx[i:n_x * M:n_x] = (b_lo - x0[i]) / x_scale[i]
            ubx[i:n_x * M:n_x] = (b_hi - x0[i]) / x_scale[i]
    lo, hi = np.array([_tight(*s["limits"][u]) for u in model.input_names]).T
    lbx[n_x * M:] = np.tile((lo - u0) / u_scale, M)
    ubx[n_x * M:] = np.tile((hi - u0) / u_scale, M)
    per_step_u = ca.horzcat(*[U[:, :-1] + (i + 1) / m * dU for i in range(m)])
    order = [i * M + j for j in range(M) for i in range(m)]  # step-major: interval j, step i
    layout = _Layout(n_x, n_u, M, x_scale, u_scale)
    g_all = ca.vertcat(*g)
    # g with its nonlinear parts (the intervals' x_end and limited states) zeroed: the rest is
    # linear in z and CasADi's own Jacobian of it is a constant sparse matrix
    g_linear = ca.vertcat(ca.vec(-ca.diag(ca.DM(1 / x_scale)) @ X[:, 1:]),
                          ca.MX.zeros(n_nonlinear - n_x * M), *g[n_groups:])
    J_all, _ = local.jac.map(M)(V, *data)
    if not every_step:
        J_all = J_all[:n_x, :]
    jac = layout.jacobian(J_all, g_all.shape[0]) + ca.jacobian(g_linear, z)
    lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", g_all.shape[0])
    n_r = r_all.shape[0]
    lam_limited = (ca.reshape(lam_g[n_x * M:n_x * M + (n_r - n_x) * M], n_r - n_x, M)
                   if every_step else ca.MX.zeros(n_r - n_x, M))
    lam_r = ca.vertcat(ca.diag(ca.DM(1 / x_scale)) @ ca.reshape(lam_g[:n_x * M], n_x, M),
                       lam_limited)
    H_all = local.hess.map(M)(V, *data, lam_r, lam_f / w.n_steps)
    p = ca.MX.sym("p", 0)
    options = {
        "jac_g": ca.Function("jac_g", [z, p], [g_all, jac]),
        "grad_f": ca.Function("grad_f", [z, p], [cost, ca.densify(layout.gradient(
            local.grad.map(M)(V, *data)[1])) / w.n_steps]),
        "hess_lag": ca.Function("hess_lag", [z, p, lam_f, lam_g], [layout.hessian(H_all)]),
    }
    return Nlp(problem={"x": z, "f": cost, "g": g_all},
               guess=np.zeros(z.shape[0]), lbx=lbx, ubx=ubx,
               lbg=np.concatenate(lbg), ubg=np.concatenate(ubg), x_scale=x_scale,
               u_scale=u_scale, u_start=u0,
               inputs=ca.Function("inputs", [z], [per_step_u[:, order]]),
               nodes=ca.Function("nodes", [z], [X]), options=options)


def initial_guess(nlp: Nlp, w: Window, x: np.ndarray, u: np.ndarray) -> np.ndarray:
    """z of the states and applied inputs per step x (N, n_x), u (N, n_u), e.g. an earlier
    answer's: the nodes are the states and inputs at the intervals' last steps."""
    last = np.arange(1, w.n_intervals + 1) * w.interval - 1
    zx = (x[last] - w.start.x) / nlp.x_scale
    zu = (u[last] - nlp.u_start) / nlp.u_scale
    return np.clip(np.r_[zx.ravel(), zu.ravel()], nlp.lbx, nlp.ubx)


@dataclass(frozen=True)
class _Layout:
    """Where interval j's variables v_j = [X_j; U_j; U_{j+1}] sit in z (scaled), and the
    placement of the intervals' dense derivative blocks into the NLP's sparse ones."""

    n_x: int
    n_u: int
    M: int
    x_scale: np.ndarray
    u_scale: np.ndarray

    @functools.cached_property
    def columns(self) -> tuple[np.ndarray, np.ndarray]:
        """(z index or -1 for a constant, scale) of v_j's entries, (M, n_v) each."""
        n_x, n_u, M = self.n_x, self.n_u, self.M
        j = np.arange(M)[:, None]
        a, b = np.arange(n_x)[None, :], np.arange(n_u)[None, :]
        x_col = np.where(j >= 1, (j - 1) * n_x + a, -1)
        ua_col = np.where(j >= 1, n_x * M + (j - 1) * n_u + b, -1)
        ub_col = n_x * M + j * n_u + b
        scale = np.r_[self.x_scale, self.u_scale, self.u_scale]
        return np.hstack([x_col, ua_col, ub_col]), np.broadcast_to(scale, (M, scale.size))

    @property
    def n_z(self) -> int:
        return (self.n_x + self.n_u) * self.M

    def jacobian(self, J_all: ca.MX, n_g: int) -> ca.MX:
        """The intervals' dr/dv blocks (n_r x n_v M) placed at their rows of g: x_end's in the
        continuity rows (divided by the state scales), the limited states' after those."""
        n_x, M = self.n_x, self.M
        n_r, n_v = J_all.shape[0], J_all.shape[1] // M
        cols, scale = self.columns
        j, r, c = np.meshgrid(np.arange(M), np.arange(n_r), np.arange(n_v), indexing="ij")
        flat = (j * n_v + c) * n_r + r
        row = np.where(r < n_x, j * n_x + r, n_x * M + j * (n_r - n_x) + (r - n_x))
        col = cols[j, c]
        weight = scale[j, c] / np.where(r < n_x, self.x_scale[np.minimum(r, n_x - 1)], 1.0)
        keep = col >= 0
        row, col, weight, flat = row[keep], col[keep], weight[keep], flat[keep]
        order = np.lexsort((row, col))  # compressed columns: by column, then row
        position = np.empty_like(order)
        position[order] = np.arange(order.size)
        sp = ca.Sparsity.triplet(n_g, self.n_z, row[order].tolist(), col[order].tolist())
        S = _placing(position, weight, flat, order.size, n_r * n_v * M)
        return ca.MX(sp, S @ ca.vec(J_all))

    def gradient(self, grads: ca.MX) -> ca.MX:
        """The intervals' dc/dv (n_v x M) summed into dc/dz."""
        cols, scale = self.columns
        n_v = cols.shape[1]
        j, c = np.meshgrid(np.arange(self.M), np.arange(n_v), indexing="ij")
        flat = j * n_v + c
        col = cols[j, c]
        keep = col >= 0
        S = _placing(col[keep], scale[j, c][keep], flat[keep], self.n_z, n_v * self.M)
        return S @ ca.vec(grads)

    def hessian(self, H_all: ca.MX) -> ca.MX:
        """The intervals' Lagrangian Hessians (n_v x n_v M) summed into the upper triangle of
        the NLP's (shared variables U_j appear in two intervals)."""
        cols, scale = self.columns
        n_v = cols.shape[1]
        j, a, b = np.meshgrid(np.arange(self.M), np.arange(n_v), np.arange(n_v), indexing="ij")
        flat = (j * n_v + b) * n_v + a
        row, col = cols[j, a], cols[j, b]
        weight = scale[j, a] * scale[j, b]
        keep = (row >= 0) & (col >= 0) & (row <= col)
        row, col, weight, flat = row[keep], col[keep], weight[keep], flat[keep]
        codes, position = np.unique(col * self.n_z + row, return_inverse=True)
        sp = ca.Sparsity.triplet(self.n_z, self.n_z, (codes % self.n_z).tolist(),
                                 (codes // self.n_z).tolist())
        S = _placing(position, weight, flat, codes.size, n_v * n_v * self.M)
        return ca.MX(sp, S @ ca.vec(H_all))


def _placing(target: np.ndarray, weight: np.ndarray, source: np.ndarray, n_target: int,
             n_source: int) -> ca.DM:
    """S (n_target x n_source), S[target[e], source[e]] = weight[e] (repeated targets add)."""
    order = np.lexsort((target, source))
    return ca.DM(ca.Sparsity.triplet(n_target, n_source, target[order].tolist(),
                                     source[order].tolist()), weight[order].tolist())


def commands(s: dict[str, Any], start: Start, u: np.ndarray) -> np.ndarray:
    """The commands (N, n_u) that make the actuators apply u (N, n_u) step by step: u itself,
    and for the lagged input the command whose lag output is u (the rate limiter never cuts)."""
    model = model_of(s)
    gain = condition_values(s)["lag_gain"]
    cmd = u.copy()
    if gain < 1:
        j = lagged_index(model)
        lag = np.r_[lag_state(model, start.act), u[:-1, j]]
        cmd[:, j] = lag + (u[:, j] - lag) / gain
    return cmd
