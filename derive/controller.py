"""The RBF-DSC control laws (seed eq. 12-22) and the closed-loop step, as CasADi SX.

Follows docs/closed-loop.md line by line. Everything numeric is a symbol of the parameter
vector (layout in loop_layout), so gains, centres and widths are tuned without regenerating;
only the Structure (centres per net, log rows) is compiled in.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from .loop_layout import (NET_INPUTS, NET_NAMES, Layout, Structure, axis_points,
                          controller_param_layout,
                          controller_state_layout, loop_param_layout, loop_state_layout)
from .terms import Derivation, dense_function


def _fields(vector: ca.SX, layout: Layout) -> dict[str, ca.SX]:
    return {f.name: vector[layout.slice(f.name)] for f in layout.fields}


@dataclass(frozen=True)
class ControlLaw:
    """Everything the controller computes at one sample, as SX of its inputs."""

    u: ca.SX  # (2) saturated commands eta_c, delta_e
    u_raw: ca.SX  # (2) pseudo-controls u_v, u_h
    guard: ca.SX  # 1 when the B guard acted
    filters_dot: ca.SX  # (5) DSC filter derivatives
    phis: list[ca.SX]  # per net: the Gaussian features
    learning: list[tuple[ca.SX, ca.SX]]  # per net: (gain, decay), theta' = gain phi - decay theta
    rbf: ca.SX  # (7) RBF outputs fhat_i
    surfaces: ca.SX  # (7) s1..s3, sh1..sh4
    filter_errors: ca.SX  # (5) y_i = x_id - xbar_i


class Controller:
    """Builds the control law for one structure over a derivation of the model."""

    def __init__(self, derivation: Derivation, structure: Structure) -> None:
        self.structure = structure
        self.state_layout = controller_state_layout(structure)
        self.param_layout = controller_param_layout(structure)
        m = derivation.model
        zero = ca.SX.zeros(m.p.shape)
        nominal = ca.substitute(
            ca.vertcat(derivation.velocity.channel_states, derivation.altitude.channel_states,
                       derivation.velocity.drift_term, derivation.altitude.drift_term,
                       ca.vec(ca.vertcat(derivation.velocity.input_row,
                                         derivation.altitude.input_row))),
            m.p, zero)
        # one Function for the nominal terms, so CasADi emits them once and the step calls it
        self.nominal_terms = ca.Function("ahv_nominal_terms", [m.x], [ca.cse(nominal)])

    def law(self, x: ca.SX, ref: ca.SX, cstate: ca.SX, P: ca.SX) -> ControlLaw:
        par = _fields(P, self.param_layout)
        st = _fields(cstate, self.state_layout)
        terms = self.nominal_terms(x)
        z, f_v, f_h = terms[:7], terms[7], terms[8]
        b11, b21, b12, b22 = terms[9], terms[10], terms[11], terms[12]
        zt = (z - par["z_op"]) / par["z_scale"]
        use_rbf = par["use_rbf"]
        phis, fhat = [], []
        for i, name in enumerate(NET_NAMES):
            inputs = NET_INPUTS[i]
            n = axis_points(self.structure.centres[i], len(inputs))
            axes = par[f"axes_{name}"]
            # one Gaussian factor per axis point, then their tensor product (row-major)
            factors = [ca.exp(-(zt[j] - axes[a * n:(a + 1) * n]) ** 2 / (2 * par["width"][i] ** 2))
                       for a, j in enumerate(inputs)]
            phi = factors[0] if len(factors) == 1 else ca.vec(ca.mtimes(factors[1], factors[0].T))
            phis.append(phi)
            fhat.append(use_rbf * ca.dot(st[f"theta_{name}"], phi))
        damping, c_v, c_h = par["damping"], par["c_v"], par["c_h"]

        def chain(states, y_d, y_d_dot, gains, taus, filters, nets, drift, first):
            """One channel's surfaces: returns (s list, filter derivatives, filter errors, u)."""
            s, fdot, ferr = [], [], []
            target, target_dot = y_d, y_d_dot
            n = len(states)
            for k in range(n):
                s_k = states[k] - target
                s.append(s_k)
                bar = -fhat[nets + k] - damping[first + k] * s_k + target_dot - gains[k] * s_k
                if k == n - 1:
                    return s, fdot, ferr, bar - drift
                d_dot = (bar - filters[k]) / taus[k]
                fdot.append(d_dot)
                ferr.append(filters[k] - bar)
                target, target_dot = filters[k], d_dot
            raise AssertionError("unreachable")

        sv, fdot_v, ferr_v, u_v = chain([z[0], z[1], z[2]], ref[0], ref[1], c_v, par["tau_v"],
                                        st["filters_v"], 0, f_v, 0)
        sh, fdot_h, ferr_h, u_h = chain([z[3], z[4], z[5], z[6]], ref[2], ref[3], c_h,
                                        par["tau_h"], st["filters_h"], 3, f_h, 3)
        surfaces = sv + sh
        # theta_i' = use_rbf gamma_i (phi_i s_i - leak_i theta_i): kept as two scalars per net,
        # so the update costs two multiplications and an addition per centre
        learning = [(use_rbf * par["gamma"][i] * surfaces[i],
                     use_rbf * par["gamma"][i] * par["leak"][i]) for i in range(len(NET_NAMES))]
        det = b11 * b22 - b12 * b21
        floor = par["det_floor"] * (b11**2 + b12**2 + b21**2 + b22**2)
        guarded = ca.fabs(det) < floor
        det_used = ca.if_else(guarded, ca.if_else(det < 0, -floor, floor), det)
        raw = ca.vertcat((b22 * u_v - b12 * u_h) / det_used, (-b21 * u_v + b11 * u_h) / det_used)
        u = ca.fmin(ca.fmax(raw, par["u_min"]), par["u_max"])
        return ControlLaw(u=u, u_raw=ca.vertcat(u_v, u_h), guard=guarded,
                          filters_dot=ca.vertcat(*fdot_v, *fdot_h), phis=phis, learning=learning,
                          rbf=ca.vertcat(*fhat), surfaces=ca.vertcat(*surfaces),
                          filter_errors=ca.vertcat(*ferr_v, *ferr_h))

    def initial_state(self, x: ca.SX, ref: ca.SX, P: ca.SX) -> ca.SX:
        """Weights zero and each DSC filter at its input (seed eq. 21: x_id(0) = xbar_i(0)).

        Filled in order: a filter at its input has zero derivative, which is what the next
        surface's xbar needs.
        """
        layout = self.state_layout
        cstate = ca.SX.zeros(layout.size)
        first = layout.offsets["filters_v"]
        for name in ("filters_v", "filters_h"):
            for k in range(layout.sizes[name]):
                offset = layout.offsets[name] + k
                law = self.law(x, ref, cstate, P)
                cstate[offset] = cstate[offset] - law.filter_errors[offset - first]
        return cstate

    def next_state(self, cstate: ca.SX, law: ControlLaw, dt: ca.SX) -> ca.SX:
        """Forward-Euler update of filters and weights (the layout's order):
        theta + dt (gain phi - decay theta) = (1 - dt decay) theta + (dt gain) phi."""
        st = _fields(cstate, self.state_layout)
        filters = ca.vertcat(st["filters_v"], st["filters_h"]) + dt * law.filters_dot
        weights = [(1 - dt * decay) * st[f"theta_{name}"] + (dt * gain) * phi
                   for name, phi, (gain, decay) in zip(NET_NAMES, law.phis, law.learning)]
        return ca.vertcat(filters, *weights)


class ClosedLoop:
    """The whole loop: reference filters, controller, plant (RK4), per-step metrics and log."""

    def __init__(self, derivation: Derivation, structure: Structure) -> None:
        self.derivation = derivation
        self.structure = structure
        self.controller = Controller(derivation, structure)
        self.state_layout = loop_state_layout(structure)
        self.param_layout = loop_param_layout(structure)
        m = derivation.model
        self.plant = ca.Function("ahv_plant_rhs", [m.x, m.u, m.p], [m.xdot])
        self.xi = ca.SX.sym("xi", self.state_layout.size)
        self.P = ca.SX.sym("P", self.param_layout.size)
        self.t = ca.SX.sym("t")
        self.active = ca.SX.sym("active")
        n_c = self.controller.state_layout.size
        self.x = self.xi[0:7]
        self.ref = self.xi[7:11]
        self.cstate = self.xi[11:11 + n_c]
        self.par = _fields(self.P, self.param_layout)
        self.law = self.controller.law(self.x, self.ref, self.cstate, self.P)

    def _disturbance(self, t: ca.SX) -> ca.SX:
        a, w = self.par["dist_amp"], self.par["dist_freq"]
        d = a * ca.sin(w * t)
        return ca.vertcat(d[0], 0, d[1], -d[1], d[2], 0, 0)

    def _field(self, x: ca.SX, ref: ca.SX, u: ca.SX, p: ca.SX, d: ca.SX) -> tuple[ca.SX, ca.SX]:
        """Plant (with the held unmodeled terms d) and reference filter derivatives."""
        a1, a0 = self.par["ref_filter"][0], self.par["ref_filter"][1]
        cmd = self.par["ref_cmd"]
        ref_dot = ca.vertcat(ref[1], a0 * (cmd[0] - ref[0]) - a1 * ref[1],
                             ref[3], a0 * (cmd[1] - ref[2]) - a1 * ref[3])
        return self.plant(x, u, p) + d, ref_dot

    def step_function(self) -> ca.Function:
        """(xi_k, P, t_k, active) -> (xi_{k+1}, metrics row)."""
        dt = self.par["dt"]
        u = self.law.u
        p = self.active * self.par["p_true"]
        x, ref = self.x, self.ref
        d = self._disturbance(self.t)  # sampled at t_k and held over the step, like u
        k1 = self._field(x, ref, u, p, d)
        k2 = self._field(x + dt / 2 * k1[0], ref + dt / 2 * k1[1], u, p, d)
        k3 = self._field(x + dt / 2 * k2[0], ref + dt / 2 * k2[1], u, p, d)
        k4 = self._field(x + dt * k3[0], ref + dt * k3[1], u, p, d)
        x_next = x + dt / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        ref_next = ref + dt / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        c_next = self.controller.next_state(self.cstate, self.law, dt)
        metrics = ca.vertcat(x[0] - ref[0], x[1] - ref[2], u, self.law.guard, self.law.u_raw)
        return dense_function("ahv_cl_step", [self.xi, self.P, self.t, self.active],
                              [ca.vertcat(x_next, ref_next, c_next), metrics],
                              ["xi", "P", "t", "active"], ["xi_next", "metrics"])

    def log_function(self) -> ca.Function:
        """(xi_k, P, t_k, active) -> one logged row (loop_layout.log_columns)."""
        m = self.derivation.model
        law, x, ref = self.law, self.x, self.ref
        p = self.active * self.par["p_true"]
        z_nominal = ca.substitute(self.derivation.nominal_channel_states, m.x, x)
        grad = ca.jacobian(z_nominal, x)
        f_true = self._field(x, ref, law.u, p, self._disturbance(self.t))[0]
        f_nominal = self.plant(x, law.u, ca.SX.zeros(6))
        true_terms = ca.mtimes(grad, f_true - f_nominal)
        st = _fields(self.cstate, self.controller.state_layout)
        thetas = [st[f"theta_{n}"] for n in NET_NAMES]
        wnorm = ca.vertcat(*[ca.norm_2(th) for th in thetas])
        gamma = self.par["gamma"]
        energy = [ca.sumsqr(th) / (2 * gamma[i]) for i, th in enumerate(thetas)]
        s, y = law.surfaces, law.filter_errors
        L_v = (ca.sumsqr(s[0:3]) + ca.sumsqr(y[0:2])) / 2
        L_h = (ca.sumsqr(s[3:7]) + ca.sumsqr(y[2:5])) / 2
        row = ca.vertcat(self.t, x, ref[0], ref[2], x[0] - ref[0], x[1] - ref[2], law.u, law.u_raw,
                         law.rbf, true_terms, wnorm, L_v, L_h, sum(energy[0:3]),
                         sum(energy[3:7]), law.guard)
        return dense_function("ahv_cl_log", [self.xi, self.P, self.t, self.active], [row],
                              ["xi", "P", "t", "active"], ["row"])

    def init_function(self) -> ca.Function:
        """(x0, P) -> xi0: reference at x0, weights zero, DSC filters at their inputs."""
        x0 = ca.SX.sym("x0", 7)
        ref0 = ca.vertcat(x0[0], 0, x0[1], 0)
        xi0 = ca.vertcat(x0, ref0, self.controller.initial_state(x0, ref0, self.P))
        return dense_function("ahv_cl_init", [x0, self.P], [xi0], ["x0", "P"], ["xi0"])
