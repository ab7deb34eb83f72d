"""Pure-numpy reference of the closed loop of docs/closed-loop.md, with no CasADi anywhere.

It has two jobs: to cross-check the compiled CasADi loop, which is written separately from the
same document, and to be the speed baseline that loop is measured against. The model functions
come from the emitted straight-line Python print of the model's C (<prefix>_model_py.py, floats
in, lists out), so nothing here shares code with the SX derivation except the layouts. Sizes,
output indices and the disturbance's entries come from the model definition.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np

from ..core.sensor_noise import noise_key, standard_normals
from ..derive.allocation import adjugate, determinant, row_norms, rows_of
from ..derive.loop_layout import Structure, step_metrics
from ..derive.models import DEFAULT
from .reference_layout import (ARITHMETIC_FAULTS, Indices, Params, Plant, features, indices_of,
                               normalised, params_of)


@dataclass
class ReferenceRun:
    """A reference rollout: what the compiled rollout is compared against."""

    states: np.ndarray  # (n_recorded, n_xi): xi at steps 0, every, 2 every, ... (row 0 = xi0)
    metrics: np.ndarray  # (steps_done, len(step_metrics(model))): one row per completed step
    steps_done: int
    failed: str | None  # None, or why the run stopped early


def _law(fhat: float, k: float, s: float, f: float, target_dot: float, c: float) -> float:
    """-fhat - k s - f + target' - c s: a virtual control (f = 0) or the channel input u."""
    return -fhat - k * s - f + target_dot - c * s


def _channel(z: Sequence[float], y_d: float, y_d_dot: float, filters: Sequence[float],
             fhat: Sequence[float], k: Sequence[float], c: Sequence[float],
             tau: Sequence[float], f: float) -> tuple[list[float], list[float], float]:
    """Surfaces, DSC filter derivatives and input u of one channel (steps 3 and 4).

    Every output's chain is this, whatever its length (the AHV: 3 and 4 surfaces).
    """
    s = [z[0] - y_d]
    target_dot = y_d_dot
    filter_dots = []
    for i, x_d in enumerate(filters):
        target_dot = (_law(fhat[i], k[i], s[i], 0.0, target_dot, c[i]) - x_d) / tau[i]
        filter_dots.append(target_dot)
        s.append(z[i + 1] - x_d)
    n = len(filters)
    return s, filter_dots, _law(fhat[n], k[n], s[n], f, target_dot, c[n])


def _initial_filters(z: Sequence[float], y_d: float, y_d_dot: float, k: Sequence[float],
                     c: Sequence[float]) -> list[float]:
    """DSC filters started at their inputs, in order (seed eq. 21).

    theta = 0, so fhat = 0; each filter then has zero derivative, which is the target' the
    next virtual control sees.
    """
    filters = []
    s, target_dot = z[0] - y_d, y_d_dot
    for i in range(len(z) - 1):
        x_d = _law(0.0, k[i], s, 0.0, target_dot, c[i])
        filters.append(x_d)
        s, target_dot = z[i + 1] - x_d, 0.0
    return filters


def allocate(uv: float, uh: float, B: Sequence[float], det_floor: float,
             u_min: Sequence[float], u_max: Sequence[float]
             ) -> tuple[float, float, float, tuple[float, float]]:
    """(eta_c, delta_e, guard, saturated) solving B u = (u_v, u_h), det floored, then saturated
    (step 6).

    B is column-major (b11, b21, b12, b22), as ahv_lie returns it. guard is 1.0 when the floor
    replaced det, else 0.0; saturated[i] is 1.0 where command i was outside its limits.
    """
    b11, b21, b12, b22 = B
    det = b11 * b22 - b12 * b21
    floor = det_floor * (b11 * b11 + b12 * b12 + b21 * b21 + b22 * b22)
    guard = 0.0
    if abs(det) < floor:
        det, guard = (floor if det >= 0.0 else -floor), 1.0
    eta_c = (b22 * uv - b12 * uh) / det
    delta_e = (-b21 * uv + b11 * uh) / det
    raw = (eta_c, delta_e)
    saturated = tuple(float(v < lo or v > hi) for v, lo, hi in zip(raw, u_min, u_max))
    return (min(max(eta_c, u_min[0]), u_max[0]), min(max(delta_e, u_min[1]), u_max[1]), guard,
            saturated)


def _plant_rhs(x: Sequence[float], u: Sequence[float], p: Sequence[float], t: float,
               prm: Params, plant: Plant) -> list[float]:
    """The true plant: model at p plus the unmodeled additive terms d(t_k) (step 8), each
    component a_k sin(w_k t) entering its states with their signs."""
    xdot = plant.truth(x, u, p)[0]
    for entries, a, w in zip(plant.disturbance, prm.dist_amp, prm.dist_freq):
        d = a * math.sin(w * t)
        for i, sign in entries:
            xdot[i] += sign * d
    return xdot


def _ref_rhs(r: Sequence[float], prm: Params) -> list[float]:
    """Each output's reference filter y'' = a0 (cmd - y) - a1 y' on (y_d, y_d') (step 9)."""
    return [e for i, cmd in enumerate(prm.ref_cmd)
            for e in (r[2 * i + 1], prm.a0 * (cmd - r[2 * i]) - prm.a1 * r[2 * i + 1])]


def allocate_m(a: Sequence[float], B: Sequence[float], det_floor: float,
               u_min: Sequence[float], u_max: Sequence[float]
               ) -> tuple[list[float], float, tuple[float, ...]]:
    """(u, guard, saturated) solving B u = a for m = 1 or 3 outputs: u = adj(B) a / det B,
    det floored at det_floor times the product of B's row norms, then saturated (the 2x2 case
    is allocate)."""
    m = len(a)
    rows = rows_of(list(B), m)
    det = determinant(rows)
    floor = det_floor * row_norms(rows, math.sqrt)
    guard = 0.0
    if abs(det) < floor:
        det, guard = (floor if det >= 0.0 else -floor), 1.0
    adj = adjugate(rows)
    raw = [sum(adj[j][i] * a[i] for i in range(m)) / det for j in range(m)]
    saturated = tuple(float(v < lo or v > hi) for v, lo, hi in zip(raw, u_min, u_max))
    return [min(max(v, lo), hi) for v, lo, hi in zip(raw, u_min, u_max)], guard, saturated


def _rk4(rhs: Callable[[list[float], float], list[float]], x: list[float], t: float,
         dt: float) -> list[float]:
    """One classical RK4 step, stages at t, t + dt/2, t + dt/2, t + dt."""
    half = dt / 2
    k1 = rhs(x, t)
    k2 = rhs([a + half * b for a, b in zip(x, k1)], t + half)
    k3 = rhs([a + half * b for a, b in zip(x, k2)], t + half)
    k4 = rhs([a + dt * b for a, b in zip(x, k3)], t + dt)
    sixth = dt / 6
    return [a + sixth * (b1 + 2 * b2 + 2 * b3 + b4) for a, b1, b2, b3, b4 in zip(x, k1, k2, k3, k4)]


def _measured(xi: np.ndarray, prm: Params, idx: Indices, noise: Sequence[float]) -> list[float]:
    """What the controller reads: x delay steps ago (buffer newest first), plus sensor noise."""
    n_x = idx.plant.n_x
    seen = idx.plant.design_state(
        (xi[idx.meas_buf][-n_x:] if idx.delay_meas else xi[idx.x]).tolist())
    if idx.noise:
        for j, (sigma, n) in enumerate(zip(prm.noise_sigma, noise)):
            seen[j] += sigma * n
    return seen


def prioritised(eta_c: float, delta_e: float, saturated: Sequence[float], uv: float, uh: float,
                B: Sequence[float], prm: Params, lo: Sequence[float], hi: Sequence[float]
                ) -> tuple[float, float]:
    """With priority allocation and exactly one input at a limit, the other input solves its
    own channel's row of B u = (u_v, u_h) with the limited one held (within lo, hi)."""
    if not prm.priority or saturated[0] == saturated[1]:
        return eta_c, delta_e
    b11, b21, b12, b22 = B
    if saturated[0]:
        return eta_c, min(max((uh - b21 * eta_c) / b22, lo[1]), hi[1])
    return min(max((uv - b12 * delta_e) / b11, lo[0]), hi[0]), delta_e


def limits(prm: Params, cmd_last: Sequence[float]) -> tuple[list[float], list[float]]:
    """The commands' limits: the position limits, narrowed to the rate window cmd_last -+
    cmd_window where cmd_window > 0 (the estimator's structure; cmd_last empty elsewhere)."""
    lo, hi = list(prm.u_min), list(prm.u_max)
    for j, (w, last) in enumerate(zip(prm.cmd_window, cmd_last)):
        if w > 0:
            lo[j], hi[j] = max(lo[j], last - w), min(hi[j], last + w)
    return lo, hi


def adaptation(i: int, s: float, dot: float, norm2: float, saturated: bool,
               prm: Params) -> tuple[float, float]:
    """(gain, decay) of net i, theta_i' = gain phi_i - decay theta_i: sigma modification, held
    while the channel's input is at a limit (sat_hold) or |s| within the dead zone, and the
    smooth projection onto |theta_i| <= theta_max_i (docs/closed-loop.md)."""
    gain, decay = prm.net_rate[i] * s, prm.net_rate[i] * prm.net_leak[i]
    if (prm.sat_hold and saturated) or abs(s) < prm.dead_zone[i]:
        return 0.0, 0.0
    bound = prm.theta_max[i]
    if bound > 0:
        f = ((1 + prm.proj_eps) * norm2 - bound * bound) / (prm.proj_eps * bound * bound)
        outward = gain * dot - decay * norm2
        if f > 0 and outward > 0:
            decay += f * outward / norm2
    return gain, decay


def weight_factors(gain: float, decay: float, dt: float, bound: float, dot: float, norm2: float,
                   phi2: float) -> tuple[float, float]:
    """(keep, learn), theta_next = keep theta + learn phi: forward Euler, and with a norm bound
    the step never reverses theta and ends inside |theta| <= bound (scaled back radially)."""
    keep, learn = 1 - dt * decay, dt * gain
    if bound <= 0:
        return keep, learn
    keep = max(keep, 0.0)
    trial2 = keep * keep * norm2 + 2 * keep * learn * dot + learn * learn * phi2
    r = bound / math.sqrt(trial2) if trial2 > bound * bound else 1.0
    return r * keep, r * learn


def kappa_next(kappa: Sequence[float], last: Sequence[float], pseudo: Sequence[float],
               saturated: Sequence[float], prm: Params) -> list[float]:
    """The input-gain estimates after one Euler step of kappa_i' = -rate_i s_i u_i (held at a
    limit with sat_hold), projected onto kappa_range."""
    out = []
    for i in range(len(kappa)):
        if prm.kappa_rate[i] <= 0:
            out.append(kappa[i])
            continue
        step = 0.0 if (prm.sat_hold and saturated[i]) else -prm.dt * prm.kappa_rate[i] * last[i] * pseudo[i]
        out.append(min(max(kappa[i] + step, prm.kappa_range[0]), prm.kappa_range[1]))
    return out


def seen_state(y: list[float], x_obs: list[float], u_buf: list[float], p_hat: Sequence[float],
               prm: Params, plant: Plant) -> list[float]:
    """What the law reads with the estimator: per state the observer's where its gain is on,
    else the measurement; then, with a measurement delay and delay_predict, carried over the
    delay by Euler steps of the model at p_hat with the inputs applied since (u_buf, newest
    first)."""
    z = [o if g > 0 else v for o, v, g in zip(x_obs, y, prm.obs_gain)]
    n_u = plant.definition.n_inputs
    if u_buf and prm.delay_predict:
        for j in range(len(u_buf) // n_u - 1, -1, -1):  # oldest inputs last in the buffer
            xdot = plant.dynamics(z, u_buf[n_u * j:n_u * (j + 1)], p_hat)[0]
            z = [a + prm.dt * b for a, b in zip(z, xdot)]
    return z


def boosted(sigma: float, prm: Params) -> float:
    """sigma (1 + (ratio - 1) w^exponent), w = clip((sigma - floor) / (1 - floor), 0, 1): the
    scheduled chain's gain factor, a ratio faster at full authority and sigma at its floor."""
    ratio, exponent = prm.authority_boost
    floor = prm.authority_law[1]
    w = min(max((sigma - floor) / max(1.0 - floor, 1e-9), 0.0), 1.0)
    return sigma * (1.0 + (ratio - 1.0) * w ** exponent)


def estimates(p_hat: list[float], x_hat: list[float], sigma: float, x_obs: list[float],
              y: list[float], u: Sequence[float], b22: float, lag_cmd: float,
              at_limit: bool, prm: Params, plant: Plant
              ) -> tuple[list[float], list[float], float, list[float]]:
    """(p_hat, x_hat, sigma_h, x_obs) at the next sample: the series-parallel predictor
    x_hat' = F(y, u, p_hat) - L (x_hat - y), the gradient law p_hat' = -rate J^T W (x_hat - y)
    projected onto the box and held while the lagged input is more than est_gate behind its
    command (0: never), sigma_h moving to clip((b22 / b22_ref)^exponent, floor, 1) (b22: the
    last channel's gain on its own input, lag_cmd the lagged input's command), and the
    observer x_obs' = F(x_obs, u, p_hat) - K (x_obs - y) (holding y where K is 0)."""
    dt = prm.dt
    xdot = plant.dynamics(y, u, p_hat)[0]
    J = np.array(plant.jac_p(y, u, p_hat)[0]).reshape(len(p_hat), plant.n_x)  # row j: dx'/dp_j
    error = np.array(x_hat) - np.array(y)
    x_next = [xh + dt * (xd - prm.est_bandwidth * e) for xh, xd, e in zip(x_hat, xdot, error)]
    gap = abs(lag_cmd - u[plant.lagged])  # how far the lagged input is behind its command
    held = prm.est_gate > 0 and gap > prm.est_gate
    step = (0.0 if held else prm.est_rate) * (J @ (prm.est_weight * error))
    p_next = [min(max(ph - dt * g, -prm.est_box), prm.est_box) for ph, g in zip(p_hat, step)]
    exponent, floor = prm.authority_law
    target = (min(max(max(b22 / prm.authority_ref, 1e-6) ** exponent, floor), 1.0)
              if exponent > 0 else 1.0)
    cap_limit, threshold, cap_behind = prm.limit_authority
    if cap_limit > 0 and at_limit:  # the elevator command at a position limit
        target = min(target, cap_limit)
    if threshold > 0 and cap_behind > 0 and gap > threshold:
        target = min(target, cap_behind)  # the elevator held back (rate limit, lag)
    rate = prm.authority_rate[0] if target < sigma else prm.authority_rate[1]
    observed = plant.dynamics(x_obs, u, p_hat)[0]
    obs_next = [xo + dt * (f - g * (xo - v)) if g > 0 else v
                for xo, f, g, v in zip(x_obs, observed, prm.obs_gain, y)]
    return p_next, x_next, sigma + dt * rate * (target - sigma), obs_next


def _rate_limited(value: float, last: float, step: float) -> float:
    return last + min(max(value - last, -step), step) if step > 0 else value


def actuators(u_cmd: Sequence[float], xi: np.ndarray, prm: Params, idx: Indices
              ) -> tuple[list[float], list[float], list[float]]:
    """(plant input, next actuator state, next command buffer): the saturated command through
    the command delay, the lagged input's first-order lag, then the rate limits."""
    plant, n_u = idx.plant, len(u_cmd)
    act = xi[idx.act].tolist()
    last = {j: act[k] for k, (kind, j) in enumerate(plant.slots) if kind == "last"}
    lag_state = act[plant.slots.index(("lag", plant.lagged))]
    buf = xi[idx.cmd_buf].tolist()
    arriving = buf[-n_u:] if idx.delay_cmd else list(u_cmd)
    lag = plant.lagged
    lagged = (lag_state + prm.lag_gain * (arriving[lag] - lag_state) if prm.lag_gain < 1
              else arriving[lag])
    u = [_rate_limited(lagged if j == lag else arriving[j], last[j], prm.rate_step[j])
         for j in range(n_u)]
    buf_next = (list(u_cmd) + buf[:-n_u]) if idx.delay_cmd else []
    return u, [lagged if kind == "lag" else u[j] for kind, j in plant.slots], buf_next


def _step(xi: np.ndarray, prm: Params, idx: Indices, t: float, active: bool,
          noise: Sequence[float]) -> tuple[np.ndarray, tuple[float, ...]]:
    """Steps 1-10 of docs/closed-loop.md on an unpacked P."""
    plant = idx.plant
    m, n_u = len(plant.outputs), plant.definition.n_inputs
    x, ref = xi[idx.x].tolist(), xi[idx.ref].tolist()
    filters = [xi[f].tolist() for f in idx.filters]
    theta = xi[idx.theta]
    y = _measured(xi, prm, idx, noise)
    p_hat = xi[idx.p_hat].tolist() if idx.estimator else plant.nominal  # certainty equivalence
    u_buf = xi[idx.u_buf].tolist()  # inputs applied since the measured state (newest first)
    seen = (seen_state(y, xi[idx.x_obs].tolist(), u_buf, p_hat, prm, plant) if idx.estimator
            else y)
    *zs, f, B = plant.lie(seen, p_hat)
    z = [v for chain in zs for v in chain]
    phi = features(z, prm, idx)
    dots = np.add.reduceat(theta * phi, idx.starts).tolist()
    norms2 = np.add.reduceat(theta * theta, idx.starts).tolist()
    fhat = [prm.use_rbf * d for d in dots]
    k = prm.damping
    s_all, filter_dots, pseudo = [], [], []
    for i, span in enumerate(idx.spans):
        k_i, c_i = k[span], prm.c[i]
        if idx.estimator and i == m - 1:  # authority scheduling: the last chain's gains times sigma
            sigma = float(xi[idx.authority][0])
            scale = boosted(sigma, prm)
            k_i, c_i = [0.0] * len(k_i), [scale * (d + c) for d, c in zip(k_i, c_i)]
        s_i, dots_i, u_i = _channel(zs[i], ref[2 * i], ref[2 * i + 1], filters[i], fhat[span],
                                    k_i, c_i, prm.tau[i], f[i])
        s_all.append(s_i)
        filter_dots.append(dots_i)
        pseudo.append(u_i)
    kappa = xi[idx.gain_est].tolist()
    # adaptive allocation: kappa scales the feedback part v = u + f + fhat of each pseudo-control
    v_fb = [pseudo[i] + f[i] + fhat[span.stop - 1] for i, span in enumerate(idx.spans)]
    a = [pseudo[i] + (kappa[i] - 1) * v_fb[i] for i in range(m)]
    lo, hi = limits(prm, xi[idx.cmd_last].tolist())
    if m == 2:
        eta_c, delta_e, guard, saturated = allocate(a[0], a[1], B, prm.det_floor, lo, hi)
        cmd = list(prioritised(eta_c, delta_e, saturated, a[0], a[1], B, prm, lo, hi))
    else:
        cmd, guard, saturated = allocate_m(a, B, prm.det_floor, lo, hi)
    surfaces = [v for s_i in s_all for v in s_i]
    channel = [i for i, s_i in enumerate(s_all) for _ in s_i]
    learning = np.array([adaptation(i, surfaces[i], dots[i], norms2[i],
                                    bool(saturated[channel[i]]), prm)
                         for i in range(len(idx.net_names))])
    phis2 = np.add.reduceat(phi * phi, idx.starts).tolist()
    factors = np.array([weight_factors(g, d, prm.dt, prm.theta_max[i], dots[i], norms2[i],
                                       phis2[i]) for i, (g, d) in enumerate(learning)])
    keep, learn = factors[idx.net_of_row, 0], factors[idx.net_of_row, 1]
    off_grid = float(np.abs(normalised(z, prm)[:idx.n_z]).max() > prm.grid_edge)
    u, act_next, cmd_next = actuators(cmd, xi, prm, idx)
    p = prm.p_true if active else plant.nominal
    dt = prm.dt
    xi_next = np.empty(idx.n_xi)
    # the unmodeled terms are sampled at t_k and held over the step, like the commands
    xi_next[idx.x] = _rk4(lambda xs, _ts: _plant_rhs(xs, u, p, t, prm, plant), x, t, dt)
    xi_next[idx.ref] = _rk4(lambda rs, _ts: _ref_rhs(rs, prm), ref, t, dt)
    xi_next[idx.act] = act_next
    xi_next[idx.meas_buf] = ((x + xi[idx.meas_buf].tolist()[:-plant.n_x]) if idx.delay_meas
                             else [])
    xi_next[idx.cmd_buf] = cmd_next
    for where, values, rates in zip(idx.filters, filters, filter_dots):
        xi_next[where] = [a + dt * b for a, b in zip(values, rates)]
    xi_next[idx.gain_est] = kappa_next(kappa, [s_i[-1] for s_i in s_all], v_fb, saturated, prm)
    if idx.estimator:
        held = u_buf[-n_u:] if u_buf else list(u)  # the input applied when the measured state was
        xi_next[idx.u_buf] = (list(u) + u_buf[:-n_u]) if u_buf else []
        a_b = B[(m - 1) * m + m - 1]  # the last channel's gain on its own input
        xi_next[idx.cmd_last] = cmd
        (xi_next[idx.p_hat], xi_next[idx.x_hat], xi_next[idx.authority],
         xi_next[idx.x_obs]) = estimates(p_hat, xi[idx.x_hat].tolist(), sigma,
                                         xi[idx.x_obs].tolist(), y, held, a_b,
                                         cmd[plant.lagged], bool(saturated[plant.lagged]), prm,
                                         plant)
    xi_next[idx.theta] = keep * theta + learn * phi
    # tracking errors of the true state (the controller's surfaces see the measured one)
    true = plant.design_state(x)
    errors = [true[j] - ref[2 * i] for i, j in enumerate(plant.outputs)]
    return xi_next, (*errors, *u, guard, *pseudo, *cmd, *saturated, off_grid)


def _checked_state(xi: np.ndarray, idx: Indices) -> np.ndarray:
    xi = np.asarray(xi, dtype=float)
    if xi.shape != (idx.n_xi,):
        raise ValueError(f"xi must have shape ({idx.n_xi},), got {xi.shape}")
    return xi


def initial_loop_state(x0: np.ndarray, u0: np.ndarray, P: np.ndarray,
                       structure: Structure, model_name: str = DEFAULT) -> np.ndarray:
    """xi0 at the trim (x0, u0): ref = (V_0, 0, h_0, 0), actuators and delay buffers holding the
    trim as if flown so before t = 0, theta = 0, DSC filters at their inputs."""
    idx, prm = indices_of(structure, model_name), params_of(P, structure, model_name)
    plant = idx.plant
    x = np.asarray(x0, dtype=float).tolist()
    u = np.asarray(u0, dtype=float).tolist()
    n_u = plant.definition.n_inputs
    if len(x) != plant.n_x or len(u) != n_u:
        raise ValueError(f"x0 must be the {plant.n_x} plant states and u0 the {n_u} inputs, got "
                         f"{len(x)}, {len(u)}")
    xd = plant.design_state(x)  # x: the plant's start
    ref = [v for i in plant.outputs for v in (xd[i], 0.0)]  # each output's filter at rest
    *zs, _, _ = plant.lie(xd, plant.nominal)
    xi = np.zeros(idx.n_xi)
    xi[idx.x], xi[idx.ref], xi[idx.act] = x, ref, [u[j] for _kind, j in plant.slots]
    xi[idx.gain_est] = 1.0
    if idx.estimator:  # p_hat = 0, the predictor at x0, the tuned gains
        xi[idx.x_hat], xi[idx.authority], xi[idx.x_obs] = xd, 1.0, xd
    xi[idx.meas_buf] = x * idx.delay_meas
    xi[idx.cmd_buf] = u * idx.delay_cmd
    xi[idx.u_buf] = u * (idx.delay_meas if idx.estimator else 0)
    for i, (where, span) in enumerate(zip(idx.filters, idx.spans)):
        xi[where] = _initial_filters(zs[i], ref[2 * i], ref[2 * i + 1], prm.damping[span],
                                     prm.c[i])
    if idx.estimator:  # the last command: the first one, without the window
        first = _step(xi, replace(prm, cmd_window=[0.0] * n_u), idx, 0.0, False,
                      (0.0,) * idx.n_noise)[1]
        names = step_metrics(plant.definition)
        xi[idx.cmd_last] = [first[names.index(f"{u}_cmd")] for u in plant.definition.input_names]
    return xi


def reference_step(xi: np.ndarray, P: np.ndarray, structure: Structure, t: float,
                   active: bool, noise: Sequence[float] | None = None,
                   model_name: str = DEFAULT) -> tuple[np.ndarray, np.ndarray]:
    """One closed-loop step from xi at t_k; active = [k >= k_switch]; noise the standard normal
    samples of the step (None: none). Returns (xi_next, metrics).

    For comparing single steps; it unpacks P on every call, which run_reference does once.
    Arithmetic faults of the model (ARITHMETIC_FAULTS) propagate.
    """
    idx = indices_of(structure, model_name)
    noise = (0.0,) * idx.n_noise if noise is None else noise
    xi_next, row = _step(_checked_state(xi, idx), params_of(P, structure, model_name), idx, t,
                         active, noise)
    return xi_next, np.array(row)


def run_reference(xi0: np.ndarray, P: np.ndarray, structure: Structure, n_steps: int,
                  k_switch: int, record_every: int = 1, noise_seed: int = 0,
                  model_name: str = DEFAULT) -> ReferenceRun:
    """n_steps steps from xi0 at t_k = k dt, stopping at the first non-finite state; with the
    sensor noise of noise_seed in a structure with noise (sensor_noise, as the driver draws it).

    A step that raises an arithmetic fault or yields a non-finite xi is not counted (steps_done
    is the number of steps before it) and its metrics row is dropped.
    """
    if n_steps < 0 or record_every < 1:
        raise ValueError(f"need n_steps >= 0 and record_every >= 1, got {n_steps}, {record_every}")
    idx, prm = indices_of(structure, model_name), params_of(P, structure, model_name)
    xi = _checked_state(xi0, idx)
    states = np.empty((n_steps // record_every + 1, idx.n_xi))
    states[0] = xi
    metrics = np.empty((n_steps, idx.n_metrics))
    steps_done, failed = 0, None
    key, quiet = noise_key(noise_seed), (0.0,) * idx.n_noise
    with np.errstate(over="ignore", invalid="ignore"):  # non-finite results are checked below
        for k in range(n_steps):
            try:
                noise = standard_normals(key, k, idx.n_noise) if idx.noise else quiet
                xi, metrics[k] = _step(xi, prm, idx, k * prm.dt, k >= k_switch, noise)
            except ARITHMETIC_FAULTS as err:
                failed = f"non-finite state at step {k} ({type(err).__name__}: {err})"
                break
            if not np.isfinite(xi).all():
                failed = f"non-finite state at step {k}"
                break
            steps_done = k + 1
            if steps_done % record_every == 0:
                states[steps_done // record_every] = xi
    return ReferenceRun(states=states[:steps_done // record_every + 1],
                        metrics=metrics[:steps_done], steps_done=steps_done, failed=failed)
