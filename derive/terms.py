"""The exact model terms the toolchain emits, as named CasADi Functions with documented ports.

Each EmittedFunction carries, beside its CasADi Function, the meaning and unit of every input
and output: the header template prints them, the runtime checks shapes against them.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from .ahv_model import SymbolicModel, build_model
from .lie import LieTower, lie_tower
from .model_table import PARAM_NAMES, STATE_NAMES, STATE_UNITS, ModelTable

VELOCITY_DEGREE = 3
ALTITUDE_DEGREE = 4

_STATE_DOC = ", ".join(f"{n} [{u}]" for n, u in zip(STATE_NAMES, STATE_UNITS))
_INPUT_DOC = "eta_c throttle command [-], delta_e elevator [rad]"
_PARAM_DOC = ", ".join(PARAM_NAMES) + " (relative, 0 = nominal)"


@dataclass(frozen=True)
class Port:
    """One input or output of an emitted function."""

    name: str
    rows: int
    cols: int
    doc: str


@dataclass(frozen=True)
class EmittedFunction:
    """A CasADi Function plus the documentation of its ports."""

    function: ca.Function
    doc: str
    inputs: tuple[Port, ...]
    outputs: tuple[Port, ...]

    @property
    def name(self) -> str:
        return self.function.name()


@dataclass(frozen=True)
class Derivation:
    """The symbolic model and its two Lie towers (velocity, altitude), nominal and true."""

    model: SymbolicModel
    velocity: LieTower
    altitude: LieTower

    @property
    def nominal_channel_states(self) -> ca.SX:
        """(V, V', V'', h, h', h'', h'''), with the nominal model's derivatives (p = 0)."""
        zero = ca.SX.zeros(self.model.p.shape)
        both = ca.vertcat(self.velocity.channel_states, self.altitude.channel_states)
        return ca.substitute(both, self.model.p, zero)


def dense_function(name: str, inputs: list[ca.SX], outputs: list[ca.SX],
                   input_names: list[str], output_names: list[str]) -> ca.Function:
    """A Function whose outputs are dense (the C contract is dense column-major buffers; CasADi
    would otherwise write only the structural nonzeros) and share common subexpressions: one
    cse over all outputs together, so a term two outputs need is computed once."""
    dense = [ca.densify(o) for o in outputs]
    joint = ca.cse(ca.vertcat(*[ca.vec(o) for o in dense]))
    parts, offset = [], 0
    for o in dense:
        parts.append(ca.reshape(joint[offset:offset + o.numel()], o.shape))
        offset += o.numel()
    return ca.Function(name, inputs, parts, input_names, output_names)


def derive(table: ModelTable) -> Derivation:
    """Build the model and differentiate V three and h four times along it."""
    model = build_model(table)
    x = model.x
    velocity = lie_tower("V", x[0], x, model.f, model.G, VELOCITY_DEGREE)
    altitude = lie_tower("h", x[1], x, model.f, model.G, ALTITUDE_DEGREE)
    return Derivation(model=model, velocity=velocity, altitude=altitude)


def _ports_x_u_p() -> tuple[Port, ...]:
    return (Port("x", 7, 1, f"state: {_STATE_DOC}"),
            Port("u", 2, 1, f"input: {_INPUT_DOC}"),
            Port("p", 6, 1, f"uncertainty: {_PARAM_DOC}"))


def dynamics_function(d: Derivation) -> EmittedFunction:
    m = d.model
    fn = dense_function("ahv_dynamics", [m.x, m.u, m.p], [m.xdot], ["x", "u", "p"], ["xdot"])
    return EmittedFunction(
        fn, "The full 7-state equations of motion x' = f(x, p) + G(x, p) u.",
        _ports_x_u_p(),
        (Port("xdot", 7, 1, "time derivative of x, in the units of x per second"),))


def dynamics_jac_p_function(d: Derivation) -> EmittedFunction:
    m = d.model
    fn = dense_function("ahv_dynamics_jac_p", [m.x, m.u, m.p], [ca.jacobian(m.xdot, m.p)],
                        ["x", "u", "p"], ["J"])
    return EmittedFunction(
        fn, "Exact Jacobian d x' / d p of ahv_dynamics: the regressor of an online estimate "
            "of p (rbf-dsc-robust's estimator).",
        _ports_x_u_p(),
        (Port("J", 7, 6, "d xdot_i / d p_j (column-major: column j is d xdot / d p_j)"),))


def lie_function(d: Derivation) -> EmittedFunction:
    m, v, h = d.model, d.velocity, d.altitude
    fn = dense_function(
        "ahv_lie", [m.x, m.p],
        [v.channel_states, h.channel_states, ca.vertcat(v.drift_term, h.drift_term),
         ca.vertcat(v.input_row, h.input_row)],
        ["x", "p"], ["yv", "yh", "f", "B"])
    return EmittedFunction(
        fn, "Exact feedback-linearisation terms: V''' = f_v + B[0,:] u, h'''' = f_h + B[1,:] u.",
        (_ports_x_u_p()[0], _ports_x_u_p()[2]),
        (Port("yv", 3, 1, "velocity channel states V [m/s], V' [m/s^2], V'' [m/s^3]"),
         Port("yh", 4, 1, "altitude channel states h [m], h' [m/s], h'' [m/s^2], h''' [m/s^3]"),
         Port("f", 2, 1, "drift terms f_v = L_f^3 V [m/s^4], f_h = L_f^4 h [m/s^4]"),
         Port("B", 2, 2, "input matrix [[b11, b12], [b21, b22]] (column-major): "
                         "b11 [m/s^4], b12 [m/s^4/rad], b21 [m/s^4], b22 [m/s^4/rad]")))


def mismatch_function(d: Derivation) -> EmittedFunction:
    """What the true model adds to each nominal channel state's derivative.

    For a nominal channel state z_i(x), z_i' = grad z_i . F(x, u, p) = (nominal chain term)
    + grad z_i . (F(x, u, p) - F(x, u, 0)). The second part is exactly the unknown function
    the RBF nets approximate (seed eq. 7): f_v1..f_v3, f_h1..f_h4.
    """
    m = d.model
    z = d.nominal_channel_states
    zero = ca.SX.zeros(m.p.shape)
    delta_field = m.xdot - ca.substitute(m.xdot, m.p, zero)
    mismatch = ca.cse(ca.mtimes(ca.jacobian(z, m.x), delta_field))
    fn = dense_function("ahv_mismatch", [m.x, m.u, m.p], [mismatch[:3], mismatch[3:]],
                     ["x", "u", "p"], ["dv", "dh"])
    return EmittedFunction(
        fn, "Exact uncertainty terms of the strict-feedback form: the true minus the nominal "
            "derivative of each nominal channel state (the functions the RBF nets learn).",
        _ports_x_u_p(),
        (Port("dv", 3, 1, "f_v1 [m/s^2], f_v2 [m/s^3], f_v3 [m/s^4]"),
         Port("dh", 4, 1, "f_h1 [m/s], f_h2 [m/s^2], f_h3 [m/s^3], f_h4 [m/s^4]")))


def trim_functions(d: Derivation) -> tuple[EmittedFunction, EmittedFunction]:
    """Residual (V', gamma', q') of level flight and its Jacobian, in z = (alpha, eta, delta_e)."""
    m = d.model
    z = ca.SX.sym("z", 3)
    vh = ca.SX.sym("vh", 2)
    x = ca.vertcat(vh[0], vh[1], 0, z[0], 0, z[1], 0)
    u = ca.vertcat(z[1], z[2])
    xdot = ca.substitute(m.xdot, ca.vertcat(m.x, m.u), ca.vertcat(x, u))
    residual = ca.vertcat(xdot[0], xdot[2], xdot[4])
    z_port = Port("z", 3, 1, "trim unknowns alpha [rad], eta [-], delta_e [rad] (eta_c = eta)")
    vh_port = Port("vh", 2, 1, "flight condition V [m/s], h [m] (gamma = q = eta_dot = 0)")
    p_port = _ports_x_u_p()[2]
    res = dense_function("ahv_trim_residual", [z, vh, m.p], [residual], ["z", "vh", "p"], ["r"])
    jac = dense_function("ahv_trim_jacobian", [z, vh, m.p], [ca.jacobian(residual, z)],
                      ["z", "vh", "p"], ["J"])
    return (
        EmittedFunction(res, "Level-flight trim residual: zero at a trim point.",
                        (z_port, vh_port, p_port),
                        (Port("r", 3, 1, "V' [m/s^2], gamma' [rad/s], q' [rad/s^2]"),)),
        EmittedFunction(jac, "Exact Jacobian of ahv_trim_residual with respect to z.",
                        (z_port, vh_port, p_port),
                        (Port("J", 3, 3, "d r / d z (column-major)"),)),
    )


def model_functions(d: Derivation) -> tuple[EmittedFunction, ...]:
    """Everything that goes into generated/ahv_model.c, in emission order."""
    return (dynamics_function(d), lie_function(d), mismatch_function(d), *trim_functions(d),
            dynamics_jac_p_function(d))
