"""The closed loop around the controller (docs/closed-loop.md), as CasADi SX: sensors (delay,
noise), reference filters, actuators (delay, lag, rate limits), the plant by RK4, the per-step
metrics and log, and the stage Functions the emitters print (step, terms, advance, log, init).
"""

from __future__ import annotations

import casadi as ca

from .controller import ControlLaw, Controller, fields_of
from .loop_layout import (Structure, actuator_slots, chains, lagged_index, loop_param_layout, loop_spec,
                          loop_state_layout)
from .model_def import ModelDefinition
from .models import load as load_definition
from .plant_map import check_plant, state_map_function
from .terms import Derivation, dense_function, derive


def plant_functions(design: ModelDefinition, plant_name: str
                    ) -> tuple[ca.Function, ca.Function | None]:
    """(x' of the plant model plant_name, which the loop integrates while the controller is
    derived from design, the design's state from the plant's or None for a plant with the
    design's states): the plant takes the design's inputs and parameters (by name, in order)
    and has its states or a declared state_map."""
    plant = load_definition(plant_name)
    check_plant(design, plant)
    m = derive(plant).model
    return (ca.Function(f"{plant.prefix}_plant_rhs", [m.x, m.u, m.p], [m.xdot]),
            None if plant.state_names == design.state_names
            else state_map_function(design, plant))


class ClosedLoop:
    """The whole loop: sensors, reference filters, controller, actuators, plant (RK4), per-step
    metrics and log."""

    def __init__(self, derivation: Derivation, structure: Structure) -> None:
        self.derivation = derivation
        self.structure = structure
        self.controller = Controller(derivation, structure)
        self.model = model = derivation.definition
        self.state_layout = loop_state_layout(structure, model=model)
        self.param_layout = loop_param_layout(structure, model=model)
        self.n_x, self.n_u = model.n_states, model.n_inputs
        m = derivation.model
        # the controller's model (its predictor, its nominal terms) and what the plant integrates
        self.plant = ca.Function(f"{model.prefix}_plant_rhs", [m.x, m.u, m.p], [m.xdot])
        self.truth, self.read = (plant_functions(model, structure.plant) if structure.plant
                                 else (self.plant, None))
        self.xi = ca.SX.sym("xi", self.state_layout.size)
        self.P = ca.SX.sym("P", self.param_layout.size)
        self.t = ca.SX.sym("t")
        self.active = ca.SX.sym("active")
        self.noise = ca.SX.sym("noise", len(loop_spec(model).noise_states))
        self.fields = fields_of(self.xi, self.state_layout)
        self.x, self.ref, self.act = self.fields["x"], self.fields["ref"], self.fields["act"]
        first = self.state_layout.offsets[self.controller.state_layout.fields[0].name]
        self.cstate = self.xi[first:first + self.controller.state_layout.size]
        self.par = fields_of(self.P, self.param_layout)
        self.y = self.measured()
        self.law = self.controller.law(self.y, self.ref, self.cstate, self.P, self.predicted)

    def measured(self) -> ca.SX:
        """What the controller reads: the plant state delay_measurement steps ago (the current one
        without delay) plus sensor noise sigma_j n_j on the loop's noise states (in a structure
        with noise; without, the noise input is unused)."""
        delay = self.structure.delay_measurement
        seen = self.design_state(self.fields["meas_buf"][self.n_x * (delay - 1):] if delay
                                 else self.x)
        if not self.structure.noise:
            return seen
        noise = self.par["noise_sigma"] * self.noise
        where = {self.model.state_index(n): j for j, n in enumerate(loop_spec(self.model).noise_states)}
        return seen + ca.vertcat(*[noise[where[i]] if i in where else 0 for i in range(self.n_x)])

    def design_state(self, x: ca.SX) -> ca.SX:
        """The controller's model's state from the plant's x: x itself, or by the design's
        state_map when the plant's states differ."""
        return x if self.read is None else self.read(x)

    def actuate(self, u_cmd: ca.SX) -> tuple[ca.SX, ca.SX, ca.SX]:
        """(what the plant receives, next actuator state, next command buffer) from the
        controller's saturated command: command delay, elevator lag, then rate limits."""
        delay, n_u = self.structure.delay_command, self.n_u
        buf = self.fields["cmd_buf"] if delay else None
        arriving = buf[n_u * (delay - 1):] if delay else u_cmd
        gain, rate = self.par["lag_gain"], self.par["rate_step"]
        slots = actuator_slots(self.model)
        last = {j: self.act[k] for k, (kind, j) in enumerate(slots) if kind == "last"}
        lag = lagged_index(self.model)
        lag_state = self.act[slots.index(("lag", lag))]

        def limited(value: ca.SX, last: ca.SX, step: ca.SX) -> ca.SX:
            return ca.if_else(step > 0, last + ca.fmin(ca.fmax(value - last, -step), step), value)

        lagged = ca.if_else(gain < 1, lag_state + gain * (arriving[lag] - lag_state),
                            arriving[lag])
        u = ca.vertcat(*[limited(lagged if j == lag else arriving[j], last[j], rate[j])
                         for j in range(n_u)])
        act_next = ca.vertcat(*[lagged if kind == "lag" else u[j] for kind, j in slots])
        buf_next = ca.vertcat(u_cmd, buf[:n_u * (delay - 1)]) if delay else ca.SX(0, 1)
        return u, act_next, buf_next

    def _disturbance(self, t: ca.SX) -> ca.SX:
        a, w = self.par["dist_amp"], self.par["dist_freq"]
        d = a * ca.sin(w * t)
        rows: list = [None] * self.n_x  # per state, the components entering it (None: none)
        for k, component in enumerate(loop_spec(self.model).disturbance):
            for name, sign in component:
                i = self.model.state_index(name)
                term = d[k] if sign == 1 else -d[k] if sign == -1 else sign * d[k]
                rows[i] = term if rows[i] is None else rows[i] + term
        return ca.vertcat(*[0 if r is None else r for r in rows])

    def _field(self, x: ca.SX, ref: ca.SX, u: ca.SX, p: ca.SX, d: ca.SX) -> tuple[ca.SX, ca.SX]:
        """Plant (with the held unmodeled terms d) and reference filter derivatives."""
        a1, a0 = self.par["ref_filter"][0], self.par["ref_filter"][1]
        cmd = self.par["ref_cmd"]
        ref_dot = ca.vertcat(*[e for i in range(len(self.model.outputs)) for e in
                               (ref[2 * i + 1], a0 * (cmd[i] - ref[2 * i]) - a1 * ref[2 * i + 1])])
        return self.truth(x, u, p) + d, ref_dot

    def _advance(self, law: ControlLaw) -> tuple[ca.SX, ca.SX]:
        """Plant and reference by RK4 with the held plant inputs, actuators and delay buffers,
        DSC filters by Euler, metrics."""
        dt = self.par["dt"]
        p = self.active * self.par["p_true"]
        x, ref = self.x, self.ref
        u, act_next, cmd_next = self.actuate(law.u)
        d = self._disturbance(self.t)  # sampled at t_k and held over the step, like u
        k1 = self._field(x, ref, u, p, d)
        k2 = self._field(x + dt / 2 * k1[0], ref + dt / 2 * k1[1], u, p, d)
        k3 = self._field(x + dt / 2 * k2[0], ref + dt / 2 * k2[1], u, p, d)
        k4 = self._field(x + dt * k3[0], ref + dt * k3[1], u, p, d)
        x_next = x + dt / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        ref_next = ref + dt / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        delay = self.structure.delay_measurement
        meas_next = (ca.vertcat(x, self.fields["meas_buf"][:self.n_x * (delay - 1)]) if delay
                     else ca.SX(0, 1))
        held, u_next = self.input_history(u)
        head = ca.vertcat(x_next, ref_next, act_next, meas_next, cmd_next, u_next,
                          self.controller.next_filters(self.cstate, law, self.P, self.y, held))
        metrics = ca.vertcat(self.errors(), u, law.guard, law.u_raw, law.u,
                             law.saturated, self.off_grid(law))
        return head, metrics

    def errors(self) -> ca.SX:
        """Tracking errors of the true outputs: y_i - y_i,d."""
        x, ref = self.design_state(self.x), self.ref
        return ca.vertcat(*[x[j] - ref[2 * i] for i, j in enumerate(self.model.output_indices)])

    def predicted(self, x: ca.SX) -> ca.SX:
        """The state now from the state D steps ago (the measurement delay): Euler steps of the
        model at p_hat with the inputs applied since (u_buf, oldest last), where P's
        delay_predict is on; x itself without a delay or without the estimator."""
        delay = self.structure.delay_measurement
        if not (self.structure.estimator and delay):
            return x
        p_hat = fields_of(self.cstate, self.controller.state_layout)["p_hat"]
        buf, dt, n_u = self.fields["u_buf"], self.par["dt"], self.n_u
        z = x
        for j in range(delay):  # from the oldest input to the newest
            z = z + dt * self.plant(z, buf[n_u * (delay - 1 - j):n_u * (delay - j)], p_hat)
        return ca.if_else(self.par["delay_predict"] > 0, z, x)

    def input_history(self, u: ca.SX) -> tuple[ca.SX, ca.SX]:
        """(the plant input applied when the measured state was, next input buffer): with a
        measurement delay of D steps and the estimator, the input of D steps ago from the
        buffer u_buf (newest first), else u itself and no buffer."""
        delay = self.structure.delay_measurement
        if not (self.structure.estimator and delay):
            return u, ca.SX(0, 1)
        buf, n_u = self.fields["u_buf"], self.n_u
        return buf[n_u * (delay - 1):], ca.vertcat(u, buf[:n_u * (delay - 1)])

    def off_grid(self, law: ControlLaw) -> ca.SX:
        """1 when an RBF input is beyond the grid's edge (P.grid_edge, normalised units)."""
        zt = self.controller.normalised(law.terms, self.P)
        return ca.mmax(ca.fabs(zt)) > self.par["grid_edge"]

    def _inputs(self) -> tuple[list[ca.SX], list[str]]:
        """The leading inputs every stage takes (one argument array serves them all)."""
        return [self.xi, self.P, self.t, self.active, self.noise], ["xi", "P", "t", "active",
                                                                    "noise"]

    def step_function(self) -> ca.Function:
        """(xi_k, P, t_k, active, noise_k) -> (xi_{k+1}, metrics row)."""
        head, metrics = self._advance(self.law)
        weights = self.controller.next_weights(self.cstate, self.law, self.par["dt"])
        inputs, names = self._inputs()
        return dense_function(f"{self.model.prefix}_cl_step", inputs, [ca.vertcat(head, weights), metrics],
                              names, ["xi_next", "metrics"])

    def terms_function(self) -> ca.Function:
        """Stage 1 of the staged step: (xi_k, P, t_k, active, noise_k) -> (nominal terms at the
        measured state, normalised channel states)."""
        terms = self.controller.nominal_terms(self.y, self.cstate, self.P, self.predicted)
        inputs, names = self._inputs()
        return dense_function(f"{self.model.prefix}_cl_terms", inputs,
                              [terms, self.controller.normalised(terms, self.P)],
                              names, ["terms", "zt"])

    def advance_function(self) -> ca.Function:
        """Stage 2: (xi_k, P, t_k, active, noise_k, terms, dots) -> (xi_{k+1} up to the weights,
        metrics, the (keep, learn) factors of each net's weight update)."""
        terms = ca.SX.sym("terms", self.controller.terms_layout.size)
        dots = ca.SX.sym("dots", 3 * len(self.controller.nets))
        law = self.controller.law_from(terms, dots, [], self.ref, self.cstate, self.P)
        head, metrics = self._advance(law)
        factors = ca.vertcat(*[ca.vertcat(keep, learn) for keep, learn
                               in self.controller.weight_factors(law, self.par["dt"])])
        inputs, names = self._inputs()
        return dense_function(f"{self.model.prefix}_cl_advance", [*inputs, terms, dots],
                              [head, metrics, factors], [*names, "terms", "dots"],
                              ["head_next", "metrics", "factors"])

    def log_function(self) -> ca.Function:
        """(xi_k, P, t_k, active, noise_k) -> one logged row (loop_layout.log_columns)."""
        m = self.derivation.model
        law, x, ref = self.law, self.x, self.ref
        u = self.actuate(law.u)[0]
        p = self.active * self.par["p_true"]
        xd = self.design_state(x)
        z_nominal = ca.substitute(self.derivation.nominal_channel_states, m.x, xd)
        grad = ca.jacobian(z_nominal, x)
        f_true = self._field(x, ref, u, p, self._disturbance(self.t))[0]
        f_nominal = self.plant(xd, u, ca.SX.zeros(self.model.n_params))
        if self.read is None:
            true_terms = ca.mtimes(grad, f_true - f_nominal)
        else:  # the plant's rates along the chains minus the design's, each in its own state
            grad_design = ca.substitute(ca.jacobian(self.derivation.nominal_channel_states, m.x),
                                        m.x, xd)
            true_terms = ca.mtimes(grad, f_true) - ca.mtimes(grad_design, f_nominal)
        st = fields_of(self.cstate, self.controller.state_layout)
        thetas = [st[f"theta_{n}"] for n in self.controller.nets]
        wnorm = ca.vertcat(*[ca.norm_2(th) for th in thetas])
        gamma = self.par["gamma"]
        energy = [ca.if_else(gamma[i] > 0, ca.sumsqr(th) / (2 * gamma[i]), 0)  # 0: frozen
                  for i, th in enumerate(thetas)]
        s, y = law.surfaces, law.filter_errors
        spans, filtered = chains(self.model), 0  # per channel: its surfaces, filters and nets
        lyapunov = []
        for c in spans:
            lyapunov.append((ca.sumsqr(s[c[0]:c[-1] + 1])
                             + ca.sumsqr(y[filtered:filtered + len(c) - 1])) / 2)
            filtered += len(c) - 1
        row = ca.vertcat(self.t, xd, *[ref[2 * i] for i in range(len(spans))], self.errors(), u,
                         law.u, law.u_raw, law.rbf, true_terms, wnorm, *lyapunov,
                         *[sum(energy[c[0]:c[-1] + 1]) for c in spans], law.guard)
        inputs, names = self._inputs()
        return dense_function(f"{self.model.prefix}_cl_log", inputs, [row], names, ["row"])

    def init_function(self) -> ca.Function:
        """(x0, u0, P) -> xi0: reference at x0, actuators and delay buffers holding the trim
        (x0, u0) as if flown so before t = 0, weights zero, DSC filters at their inputs."""
        x0, u0 = ca.SX.sym("x0", self.n_x), ca.SX.sym("u0", self.n_u)
        xd0 = self.design_state(x0)  # x0: the plant's start
        ref0 = ca.vertcat(*[e for j in self.model.output_indices for e in (xd0[j], 0)])
        s = self.structure
        xi0 = ca.vertcat(x0, ref0, *[u0[j] for _kind, j in actuator_slots(self.model)],
                         ca.repmat(x0, s.delay_measurement, 1), ca.repmat(u0, s.delay_command, 1),
                         ca.repmat(u0, s.delay_measurement if s.estimator else 0, 1),
                         self.controller.initial_state(xd0, ref0, self.P))
        return dense_function(f"{self.model.prefix}_cl_init", [x0, u0, self.P], [xi0], ["x0", "u0", "P"], ["xi0"])
