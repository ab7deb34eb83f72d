"""The RBF-DSC control laws (seed eq. 12-22), as CasADi SX: surfaces and DSC filters, the RBF
nets and their adaptation, the allocation, the estimator; the loop around them is closed_loop.

Follows docs/closed-loop.md line by line. Everything numeric is a symbol of the parameter
vector (layout in loop_layout), so gains, centres and widths are tuned without regenerating;
only the Structure (centres per net, log rows) is compiled in. Sizes, chains and names come
from the model definition (derivation.definition): m outputs of relative degrees r_i and m
inputs (m = 1, 2, 3), allocated by B^-1.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import casadi as ca

from .allocation import adjugate, determinant, row_norms, rows_of
from .loop_layout import (Layout, Structure, authority_channel, axis_points, chains,
                          controller_param_layout, controller_state_layout, lagged_index, loop_spec,
                          net_channels, net_inputs, net_names, terms_layout)
from .terms import Derivation


def fields_of(vector: ca.SX, layout: Layout) -> dict[str, ca.SX]:
    """The named parts of a packed vector, so the laws read par["gamma"], not offsets."""
    return {f.name: vector[layout.slice(f.name)] for f in layout.fields}


@dataclass(frozen=True)
class ControlLaw:
    """Everything the controller computes at one sample, as SX of its inputs."""

    terms: ca.SX  # (terms_layout) the nominal terms the law was computed from
    u: ca.SX  # (inputs) saturated commands
    saturated: ca.SX  # (inputs) 1 where the allocated command was outside its limits (position,
    #                   and with the estimator the rate window)
    u_raw: ca.SX  # (outputs) pseudo-controls u_v, u_h
    guard: ca.SX  # 1 when the B guard acted
    filters_dot: ca.SX  # (filters) DSC filter derivatives
    kappa_next: ca.SX  # (outputs) input-gain estimates at the next sample
    phis: list[ca.SX]  # per net: the Gaussian features
    learning: list[tuple[ca.SX, ca.SX]]  # per net: (gain, decay), theta' = gain phi - decay theta
    dots: ca.SX  # (3 nets) theta_i . phi_i, |theta_i|^2, |phi_i|^2
    theta_max: ca.SX  # (nets) weight norm bounds, 0: none
    rbf: ca.SX  # (nets) RBF outputs fhat_i
    surfaces: ca.SX  # (nets) s1..s3, sh1..sh4
    filter_errors: ca.SX  # (filters) y_i = x_id - xbar_i




class Controller:
    """Builds the control law for one structure over a derivation of the model."""

    def __init__(self, derivation: Derivation, structure: Structure) -> None:
        self.structure = structure
        self.model = model = derivation.definition
        loop_spec(model)
        self.nets = net_names(model)
        self.terms_layout = terms_layout(model)
        self.state_layout = controller_state_layout(structure, model=model)
        self.param_layout = controller_param_layout(structure, model=model)
        m = derivation.model
        terms = ca.vertcat(derivation.channel_states, derivation.drift_terms,
                           ca.vec(derivation.input_matrix))
        # one Function for the terms, so CasADi emits them once and the step calls it: of x at
        # p = 0 (folded in), or of (x, p) for a controller that evaluates them at its estimate
        if structure.estimator:
            self._terms = ca.Function(f"{model.prefix}_model_terms", [m.x, m.p], [ca.cse(terms)])
            self.plant_and_regressor = ca.Function(
                f"{model.prefix}_plant_regressor", [m.x, m.u, m.p],
                [m.xdot, ca.jacobian(m.xdot, m.p)])
        else:
            self._terms = ca.Function(f"{model.prefix}_nominal_terms", [m.x],
                                      [ca.cse(ca.substitute(terms, m.p, ca.SX.zeros(m.p.shape)))])

    def nominal_terms(self, x: ca.SX, cstate: ca.SX, P: ca.SX,
                      predict: Callable[[ca.SX], ca.SX] | None = None) -> ca.SX:
        """The model terms the law uses at measured state x: nominal, or at the estimate p_hat
        held in the controller state (certainty equivalence), at the observer's state where
        its gain is on, carried over the measurement delay by predict (the loop's, which holds
        the inputs applied since)."""
        if not self.structure.estimator:
            return self._terms(x)
        st = fields_of(cstate, self.state_layout)
        seen = self.observed(x, st, fields_of(P, self.param_layout))
        return self._terms(predict(seen) if predict else seen, st["p_hat"])

    @staticmethod
    def observed(y: ca.SX, st: dict[str, ca.SX], par: dict[str, ca.SX]) -> ca.SX:
        """The state the law reads: per state, the observer's where its gain is above 0, else
        the measurement."""
        return ca.if_else(par["obs_gain"] > 0, st["x_obs"], y)

    def axis_factors(self, zt: ca.SX, P: ca.SX) -> list[list[ca.SX]]:
        """Per net, one Gaussian factor per grid-axis point: exp(-(zt_j - c)^2 / (2 b^2))."""
        par = fields_of(P, self.param_layout)
        nets = []
        for i, (name, inputs) in enumerate(zip(self.nets, net_inputs(self.model))):
            n = axis_points(self.structure.centres[i], len(inputs))
            axes = par[f"axes_{name}"]
            scale = 1 / (2 * par["width"][i] ** 2)  # one division per net, not per point
            nets.append([ca.exp(-(zt[j] - axes[a * n:(a + 1) * n]) ** 2 * scale)
                         for a, j in enumerate(inputs)])
        return nets

    @staticmethod
    def features(factors: list[ca.SX]) -> ca.SX:
        """phi of one net: its factors' tensor product, centre (a, b) at a n + b."""
        return factors[0] if len(factors) == 1 else ca.vec(ca.mtimes(factors[1], factors[0].T))

    @staticmethod
    def net_dot(theta: ca.SX, factors: list[ca.SX]) -> ca.SX:
        """theta . phi, summed per grid row: sum_a f0[a] (sum_b theta[a n + b] f1[b]). Short
        independent sums instead of one chain of n^2 additions (templates/rbf_kernel.c.j2 sums
        in the same order)."""
        if len(factors) == 1:
            return ca.dot(theta, factors[0])
        f0, f1 = factors
        n = f0.numel()
        return sum(f0[a] * ca.dot(theta[a * n:(a + 1) * n], f1) for a in range(n))

    def normalised(self, terms: ca.SX, P: ca.SX) -> ca.SX:
        """zt = (z - z_op) / z_scale, the RBF inputs, from the nominal terms."""
        par = fields_of(P, self.param_layout)
        return (terms[self.terms_layout.slice("z")] - par["z_op"]) / par["z_scale"]

    def law(self, x: ca.SX, ref: ca.SX, cstate: ca.SX, P: ca.SX,
            predict: Callable[[ca.SX], ca.SX] | None = None) -> ControlLaw:
        terms = self.nominal_terms(x, cstate, P, predict)
        factors = self.axis_factors(self.normalised(terms, P), P)
        st = fields_of(cstate, self.state_layout)
        thetas = [st[f"theta_{name}"] for name in self.nets]
        dots = ca.vertcat(*[self.net_dot(th, f) for th, f in zip(thetas, factors)],
                          *[ca.sumsqr(th) for th in thetas],
                          *[ca.sumsqr(self.features(f)) for f in factors])
        return self.law_from(terms, dots, [self.features(f) for f in factors], ref, cstate, P)

    def law_from(self, terms: ca.SX, dots: ca.SX, phis: list[ca.SX], ref: ca.SX, cstate: ca.SX,
                 P: ca.SX) -> ControlLaw:
        """The law given the nominal terms, the nets' dot products theta_i . phi_i and the
        squared norms |theta_i|^2, |phi_i|^2 (dots, 3 per net: what the staged rollout computes
        outside CasADi, see templates/rbf_kernel.c.j2)."""
        par = fields_of(P, self.param_layout)
        st = fields_of(cstate, self.state_layout)
        tl, outputs, n_nets = self.terms_layout, self.model.outputs, len(self.nets)
        z, drift = terms[tl.slice("z")], terms[tl.slice("f")]
        use_rbf = par["use_rbf"]
        fhat = [use_rbf * dots[i] for i in range(n_nets)]
        damping = par["damping"]
        # authority scheduling: the altitude chain's gains (and damping) times sigma_h, boosted
        # towards sigma_h = 1 (a faster loop while the elevator keeps its authority)
        scale_h = self.boosted(st["authority"], par) if self.structure.estimator else None
        scaled_chain = authority_channel(self.model)

        def chain(c, y_d, y_d_dot, gains, taus, filters, drift, scaled):
            """One channel's surfaces over its channel states z[c] (net and damping k of the
            channel are number c[k] of all): (s list, filter derivatives, filter errors, u)."""
            s, fdot, ferr = [], [], []
            target, target_dot = y_d, y_d_dot
            n = len(c)
            for k in range(n):
                s_k = z[c[k]] - target
                s.append(s_k)
                if scaled and scale_h is not None:
                    bar = (-fhat[c[k]] + target_dot
                           - scale_h * (damping[c[k]] + gains[k]) * s_k)
                else:
                    bar = -fhat[c[k]] - damping[c[k]] * s_k + target_dot - gains[k] * s_k
                if k == n - 1:
                    return s, fdot, ferr, bar - drift
                d_dot = (bar - filters[k]) / taus[k]
                fdot.append(d_dot)
                ferr.append(filters[k] - bar)
                target, target_dot = filters[k], d_dot
            raise AssertionError("unreachable")

        channels = [chain(c, ref[2 * i], ref[2 * i + 1], par[f"c_{o.short}"],
                          par[f"tau_{o.short}"], st[f"filters_{o.short}"], drift[i],
                          i == scaled_chain)
                    for i, (o, c) in enumerate(zip(outputs, chains(self.model)))]
        if len(outputs) == 2:
            return self._allocate_two(terms, dots, phis, par, st, fhat, channels, drift)
        return self._allocate(terms, dots, phis, par, st, fhat, channels, drift)

    @staticmethod
    def boosted(sigma: ca.SX, par: dict[str, ca.SX]) -> ca.SX:
        """sigma (1 + (ratio - 1) w^exponent), w = clip((sigma - floor) / (1 - floor), 0, 1):
        the gains a ratio faster at full authority and sigma's own at its floor, so the nominal
        loop and the weak elevator's loop are set apart (ratio 1: sigma itself)."""
        ratio, exponent = par["authority_boost"][0], par["authority_boost"][1]
        floor = par["authority_law"][1]
        w = ca.fmin(ca.fmax((sigma - floor) / ca.fmax(1 - floor, 1e-9), 0), 1)
        return sigma * (1 + (ratio - 1) * w ** exponent)

    def _allocate_two(self, terms, dots, phis, par, st, fhat, channels, drift) -> ControlLaw:
        """The 2x2 allocation written out (the paper's vehicle: its emitted C is this text),
        with the priority allocation of the robust tools."""
        tl, n_nets = self.terms_layout, len(self.nets)
        b11, b21, b12, b22 = (terms[tl.offsets["B"] + j] for j in range(tl.sizes["B"]))
        (sv, fdot_v, ferr_v, u_v), (sh, fdot_h, ferr_h, u_h) = channels  # the 2x2 design
        f_v, f_h = drift[0], drift[1]
        last_v, last_h = (c[-1] for c in chains(self.model))
        surfaces = sv + sh
        det = b11 * b22 - b12 * b21
        floor = par["det_floor"] * (b11**2 + b12**2 + b21**2 + b22**2)
        guarded = ca.fabs(det) < floor
        det_used = ca.if_else(guarded, ca.if_else(det < 0, -floor, floor), det)
        # adaptive allocation: kappa scales each channel's feedback part v = x_nd' - (c + k) s of
        # its pseudo-control u = v - fhat - f (the part that sets the loop's gain; the trim part
        # is the nets' and the drift's), estimating the inverse of the input gain the channel
        # meets (1 with the nominal B)
        kappa = st["gain_est"]
        v_fb = (u_v + f_v + fhat[last_v], u_h + f_h + fhat[last_h])
        a_v, a_h = u_v + (kappa[0] - 1) * v_fb[0], u_h + (kappa[1] - 1) * v_fb[1]
        raw = ca.vertcat((b22 * a_v - b12 * a_h) / det_used, (-b21 * a_v + b11 * a_h) / det_used)
        u_min, u_max = self.limits(par, st)
        u = ca.fmin(ca.fmax(raw, u_min), u_max)
        saturated = ca.logic_or(raw < u_min, raw > u_max)
        # priority allocation: with one input at a limit, the other solves its own row with it
        eta_alt = ca.fmin(ca.fmax((a_v - b12 * u[1]) / b11, u_min[0]), u_max[0])
        de_alt = ca.fmin(ca.fmax((a_h - b21 * u[0]) / b22, u_min[1]), u_max[1])
        only = [ca.logic_and(saturated[i], ca.logic_not(saturated[1 - i])) for i in range(2)]
        u = ca.vertcat(ca.if_else(ca.logic_and(par["priority"] > 0, only[1]), eta_alt, u[0]),
                       ca.if_else(ca.logic_and(par["priority"] > 0, only[0]), de_alt, u[1]))
        learning = [self.adaptation(i, surfaces[i], dots[i], dots[n_nets + i],
                                    saturated[channel], par)
                    for i, channel in enumerate(net_channels(self.model))]
        return ControlLaw(terms=terms, u=u, saturated=saturated, u_raw=ca.vertcat(u_v, u_h), guard=guarded,
                          filters_dot=ca.vertcat(*fdot_v, *fdot_h),
                          kappa_next=self.kappa_update(kappa, (sv[-1], sh[-1]), v_fb,
                                                       saturated, par),
                          phis=phis, learning=learning,
                          dots=dots, theta_max=par["theta_max"],
                          rbf=ca.vertcat(*fhat), surfaces=ca.vertcat(*surfaces),
                          filter_errors=ca.vertcat(*ferr_v, *ferr_h))

    def _allocate(self, terms, dots, phis, par, st, fhat, channels, drift) -> ControlLaw:
        """The m x m allocation u = adj(B) a / det B (m = 1 or 3: cofactors), det floored at
        det_floor times the product of B's row norms (Hadamard's bound on |det B|: the ratio
        does not change with each output's units, which a 3x3 B of a heater and a motor spans
        by orders of magnitude); no priority allocation (the robust tool of the 2x2 design,
        refused for other m)."""
        tl, n_nets, m = self.terms_layout, len(self.nets), len(self.model.outputs)
        B = rows_of([terms[tl.offsets["B"] + k] for k in range(m * m)], m)
        surfaces = [s for ch in channels for s in ch[0]]
        lasts = [c[-1] for c in chains(self.model)]
        det = determinant(B)
        floor = par["det_floor"] * row_norms(B, ca.sqrt)
        guarded = ca.fabs(det) < floor
        det_used = ca.if_else(guarded, ca.if_else(det < 0, -floor, floor), det)
        kappa = st["gain_est"]
        v_fb = tuple(ch[3] + drift[i] + fhat[lasts[i]] for i, ch in enumerate(channels))
        a = [ch[3] + (kappa[i] - 1) * v_fb[i] for i, ch in enumerate(channels)]
        adj = adjugate(B)
        raw = ca.vertcat(*[sum(adj[j][i] * a[i] for i in range(m)) / det_used for j in range(m)])
        u_min, u_max = self.limits(par, st)
        u = ca.fmin(ca.fmax(raw, u_min), u_max)
        saturated = ca.logic_or(raw < u_min, raw > u_max)
        learning = [self.adaptation(i, surfaces[i], dots[i], dots[n_nets + i],
                                    saturated[channel], par)
                    for i, channel in enumerate(net_channels(self.model))]
        return ControlLaw(terms=terms, u=u, saturated=saturated,
                          u_raw=ca.vertcat(*[ch[3] for ch in channels]), guard=guarded,
                          filters_dot=ca.vertcat(*[d for ch in channels for d in ch[1]]),
                          kappa_next=self.kappa_update(kappa, tuple(ch[0][-1] for ch in channels),
                                                       v_fb, saturated, par),
                          phis=phis, learning=learning, dots=dots, theta_max=par["theta_max"],
                          rbf=ca.vertcat(*fhat), surfaces=ca.vertcat(*surfaces),
                          filter_errors=ca.vertcat(*[e for ch in channels for e in ch[2]]))

    def limits(self, par: dict[str, ca.SX], st: dict[str, ca.SX]) -> tuple[ca.SX, ca.SX]:
        """(lower, upper) limits of the commands: the position limits, with the estimator
        narrowed to the rate window cmd_last -+ cmd_window where cmd_window > 0. A rate limit
        the controller knows (the data sheet) is then a limit of its allocation, so the other
        input solves its own row with what the limited one will reach (the priority
        allocation) instead of with a command the actuator cannot follow."""
        lo, hi = par["u_min"], par["u_max"]
        if not self.structure.estimator:
            return lo, hi
        w, last = par["cmd_window"], st["cmd_last"]
        n = self.model.n_inputs
        return (ca.vertcat(*[ca.if_else(w[j] > 0, ca.fmax(lo[j], last[j] - w[j]), lo[j])
                             for j in range(n)]),
                ca.vertcat(*[ca.if_else(w[j] > 0, ca.fmin(hi[j], last[j] + w[j]), hi[j])
                             for j in range(n)]))

    @staticmethod
    def adaptation(i: int, s: ca.SX, dot: ca.SX, norm2: ca.SX, saturated: ca.SX,
                   par: dict[str, ca.SX]) -> tuple[ca.SX, ca.SX]:
        """(gain, decay) of net i: theta' = gain phi - decay theta, two scalars per net, so the
        update costs two multiplications and an addition per centre.

        The paper's law is gain = use_rbf gamma s, decay = use_rbf gamma leak (sigma
        modification). The robust tools, each off at 0: no adaptation while the channel's input
        is at a limit (sat_hold) or while |s| is within the dead zone; the smooth projection of
        Lavretsky and Wise, Proj(theta, y) = y - f (theta . y) theta / |theta|^2 where f > 0 and
        theta . y > 0, with f = ((1 + eps) |theta|^2 - theta_max^2) / (eps theta_max^2), which
        only adds to the decay and keeps |theta| <= theta_max.
        """
        gamma = par["use_rbf"] * par["gamma"][i]
        gain, decay = gamma * s, gamma * par["leak"][i]
        frozen = ca.logic_or(ca.logic_and(par["sat_hold"] > 0, saturated),
                             ca.fabs(s) < par["dead_zone"][i])
        gain, decay = ca.if_else(frozen, 0, gain), ca.if_else(frozen, 0, decay)
        bound2, eps = par["theta_max"][i] ** 2, par["proj_eps"]
        f = ((1 + eps) * norm2 - bound2) / (eps * bound2)
        outward = gain * dot - decay * norm2  # theta . y with y = gain phi - decay theta
        active = ca.logic_and(par["theta_max"][i] > 0, ca.logic_and(f > 0, outward > 0))
        decay = ca.if_else(active, decay + f * outward / norm2, decay)
        return gain, decay

    @staticmethod
    def kappa_update(kappa: ca.SX, last: tuple[ca.SX, ca.SX], pseudo: tuple[ca.SX, ca.SX],
                     saturated: ca.SX, par: dict[str, ca.SX]) -> ca.SX:
        """kappa_i' = -rate_i s_i v_i (the Lyapunov law of an unknown input gain, with s_i the
        channel's last surface and v_i the feedback part of its pseudo-control), held while the
        channel's input is at a limit (with sat_hold), projected onto [kappa_min, kappa_max]
        after the Euler step."""
        rate, (low, high) = par["kappa_rate"], (par["kappa_range"][0], par["kappa_range"][1])
        out = []
        for i in range(len(last)):
            held = ca.logic_and(par["sat_hold"] > 0, saturated[i])
            step = ca.if_else(held, 0, -par["dt"] * rate[i] * last[i] * pseudo[i])
            out.append(ca.if_else(rate[i] > 0, ca.fmin(ca.fmax(kappa[i] + step, low), high),
                                  kappa[i]))
        return ca.vertcat(*out)

    def initial_state(self, x: ca.SX, ref: ca.SX, P: ca.SX) -> ca.SX:
        """Weights zero and each DSC filter at its input (seed eq. 21: x_id(0) = xbar_i(0)).

        Filled in order: a filter at its input has zero derivative, which is what the next
        surface's xbar needs.
        """
        layout = self.state_layout
        cstate = ca.SX.zeros(layout.size)
        cstate[layout.slice("gain_est")] = 1  # the nominal B
        if self.structure.estimator:  # p_hat = 0, the predictor at x, the tuned gains
            cstate[layout.slice("x_hat")] = x
            cstate[layout.slice("authority")] = 1
            cstate[layout.slice("x_obs")] = x
        names = [f"filters_{o.short}" for o in self.model.outputs]
        first = layout.offsets[names[0]]
        for name in names:
            for k in range(layout.sizes[name]):
                offset = layout.offsets[name] + k
                law = self.law(x, ref, cstate, P)
                cstate[offset] = cstate[offset] - law.filter_errors[offset - first]
        if self.structure.estimator:  # the last command: the first one, without the window
            unbounded = ca.SX(P)
            unbounded[self.param_layout.slice("cmd_window")] = 0
            cstate[layout.slice("cmd_last")] = self.law(x, ref, cstate, unbounded).u
        return cstate

    def next_filters(self, cstate: ca.SX, law: ControlLaw, P: ca.SX, y: ca.SX,
                     u_applied: ca.SX) -> ca.SX:
        """Forward-Euler update of the DSC filters, then the input-gain estimates and (with the
        estimator) p_hat, the predictor and sigma_h. y is the measured state the law read, and
        u_applied the input the plant receives over the step (the actuator positions)."""
        st = fields_of(cstate, self.state_layout)
        dt = fields_of(P, self.param_layout)["dt"]
        out = [ca.vertcat(*[st[f"filters_{o.short}"] for o in self.model.outputs])
               + dt * law.filters_dot,
               law.kappa_next]
        if self.structure.estimator:
            out.append(self.next_estimates(st, law, fields_of(P, self.param_layout), y, u_applied))
        return ca.vertcat(*out)

    def next_estimates(self, st: dict[str, ca.SX], law: ControlLaw, par: dict[str, ca.SX],
                       y: ca.SX, u: ca.SX) -> ca.SX:
        """(p_hat, x_hat, sigma_h, x_obs, cmd_last) at the next sample (docs/closed-loop.md,
        "Robust adaptation": online estimate of p, authority-scheduled gains, observer, the
        rate window's centre).

        Series-parallel predictor x_hat' = F(y, u, p_hat) - L (x_hat - y) and the gradient law
        p_hat' = -rate J^T W (x_hat - y), J = dF/dp at (y, u, p_hat): with e = x_hat - y and a
        constant J, V = e^T W e / 2 + |p_hat - p|^2 / (2 rate) has V' = -L e^T W e <= 0.
        Projected onto the box |p_hat_i| <= est_box after the Euler step; p_hat holds while the
        lagged input is more than est_gate behind its command (0: never). sigma_h moves towards
        clip((b22(p_hat) / b22_ref)^exponent, floor, 1), fast down, slowly up.
        """
        dt = par["dt"]
        p_hat, x_hat, sigma = st["p_hat"], st["x_hat"], st["authority"]
        xdot, regressor = self.plant_and_regressor(y, u, p_hat)
        error = x_hat - y
        x_next = x_hat + dt * (xdot - par["est_bandwidth"] * error)
        # the gate: while a slow elevator is behind its command, a moving estimate would move
        # the law's model terms under a command the elevator has not reached yet
        lag = lagged_index(self.model)
        gap = ca.fabs(law.u[lag] - u[lag])  # how far the lagged input is behind its command
        gate = par["est_gate"]
        held = ca.logic_and(gate > 0, gap > gate)
        step = (ca.if_else(held, 0, par["est_rate"])
                * ca.mtimes(regressor.T, par["est_weight"] * error))
        box = par["est_box"]
        p_next = ca.fmin(ca.fmax(p_hat - dt * step, -box), box)
        exponent, floor = par["authority_law"][0], par["authority_law"][1]
        a = authority_channel(self.model)  # sigma_h follows the channel's own input gain b22
        tl = self.terms_layout
        ratio = ca.fmax(law.terms[tl.offsets["B"] + a * len(self.model.outputs) + a]
                        / par["authority_ref"], 1e-6)
        target = ca.if_else(exponent > 0, ca.fmin(ca.fmax(ratio ** exponent, floor), 1), 1)
        # limit-triggered gain reduction: a slower altitude loop while the elevator cannot
        # follow its command (at a position limit, or lagging it by more than the threshold)
        lim = par["limit_authority"]  # cap at a position limit, threshold, cap behind
        at_limit = ca.logic_and(lim[0] > 0, law.saturated[lag])
        behind = ca.logic_and(ca.logic_and(lim[1] > 0, lim[2] > 0), gap > lim[1])
        target = ca.if_else(at_limit, ca.fmin(target, lim[0]), target)
        target = ca.if_else(behind, ca.fmin(target, lim[2]), target)
        down, up = par["authority_rate"][0], par["authority_rate"][1]
        sigma_next = sigma + dt * ca.if_else(target < sigma, down, up) * (target - sigma)
        # the observer: the model at p_hat from its own state, corrected towards y (a state
        # with gain 0 is not observed: it holds the measurement)
        gain, x_obs = par["obs_gain"], st["x_obs"]
        observed = self.plant_and_regressor(x_obs, u, p_hat)[0]
        obs_next = ca.if_else(gain > 0, x_obs + dt * (observed - gain * (x_obs - y)), y)
        return ca.vertcat(p_next, x_next, sigma_next, obs_next, law.u)

    @staticmethod
    def weight_factors(law: ControlLaw, dt: ca.SX) -> list[tuple[ca.SX, ca.SX]]:
        """Per net (keep, learn): theta + dt (gain phi - decay theta) = keep theta + learn phi.

        With a norm bound, the sampled-data side of the projection: the step never reverses
        theta (keep >= 0, which a large projection decay times dt could) and ends inside the
        ball |theta| <= theta_max, by scaling both factors by r = min(1, theta_max / |trial|),
        |trial|^2 = keep^2 |theta|^2 + 2 keep learn theta . phi + learn^2 |phi|^2.
        """
        n = len(law.learning)
        out = []
        for i, (gain, decay) in enumerate(law.learning):
            keep, learn = 1 - dt * decay, dt * gain
            bound = law.theta_max[i]
            kept = ca.fmax(keep, 0)
            trial2 = (kept * kept * law.dots[n + i] + 2 * kept * learn * law.dots[i]
                      + learn * learn * law.dots[2 * n + i])
            r = ca.if_else(trial2 > bound * bound, bound / ca.sqrt(trial2), 1)
            on = bound > 0
            out.append((ca.if_else(on, r * kept, keep), ca.if_else(on, r * learn, learn)))
        return out

    def next_weights(self, cstate: ca.SX, law: ControlLaw, dt: ca.SX) -> ca.SX:
        """Forward-Euler update of the RBF weights, all nets in the layout's order."""
        st = fields_of(cstate, self.state_layout)
        return ca.vertcat(*[keep * st[f"theta_{name}"] + learn * phi for name, phi, (keep, learn)
                            in zip(self.nets, law.phis, self.weight_factors(law, dt))])

    def next_state(self, cstate: ca.SX, law: ControlLaw, P: ca.SX, y: ca.SX,
                   u_applied: ca.SX) -> ca.SX:
        """Forward-Euler update of filters, estimates and weights (the layout's order)."""
        dt = fields_of(P, self.param_layout)["dt"]
        return ca.vertcat(self.next_filters(cstate, law, P, y, u_applied),
                          self.next_weights(cstate, law, dt))
