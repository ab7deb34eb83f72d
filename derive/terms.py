"""The exact model terms the toolchain emits, as named CasADi Functions with documented ports.

Each EmittedFunction carries, beside its CasADi Function, the meaning and unit of every input
and output: the header template prints them, the runtime checks shapes against them. Names,
sizes and docs all come from the model definition.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, replace

import casadi as ca

from .lie import LieTower, lie_tower
from .model_def import ModelDefinition, derivative_unit, output_unit, rate_unit
from .symbolic import SymbolicModel, build_model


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
    """The symbolic model and one Lie tower per output."""

    model: SymbolicModel
    towers: tuple[LieTower, ...]

    @property
    def definition(self) -> ModelDefinition:
        return self.model.definition

    @property
    def channel_states(self) -> ca.SX:
        """Every output's chain (y, y', ..., y^(r-1)), the outputs in order."""
        return ca.vertcat(*[t.channel_states for t in self.towers])

    @property
    def nominal_channel_states(self) -> ca.SX:
        """The channel states of the nominal model (p = 0)."""
        zero = ca.SX.zeros(self.model.p.shape)
        return ca.substitute(self.channel_states, self.model.p, zero)

    @property
    def drift_terms(self) -> ca.SX:
        """(L_f^r y) per output."""
        return ca.vertcat(*[t.drift_term for t in self.towers])

    @property
    def input_matrix(self) -> ca.SX:
        """B: row i is output i's L_G L_f^(r_i - 1) y_i."""
        return ca.vertcat(*[t.input_row for t in self.towers])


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


@functools.lru_cache(maxsize=None)
def derive(model: ModelDefinition) -> Derivation:
    """Build the model and differentiate each output along it to its relative degree."""
    sym = build_model(model)
    towers = tuple(lie_tower(o.state, sym.x[i], sym.x, sym.f, sym.G, o.degree)
                   for o, i in zip(model.outputs, model.output_indices))
    if not sym.affine:  # the degrees were checked with G(x, u); B is emitted at u = 0
        zero = ca.SX.zeros(sym.u.shape)
        towers = tuple(replace(t, input_row=ca.substitute(t.input_row, sym.u, zero))
                       for t in towers)
    return Derivation(model=sym, towers=towers)


# port docs ------------------------------------------------------------------------------------
def _primes(name: str, k: int) -> str:
    return name + "'" * k


def _with_unit(name: str, unit: str) -> str:
    return f"{name} [{unit}]"


def _factors(unit: str) -> tuple[list[str], list[str]]:
    """(numerator, denominator) factors of a unit: "rad/s^2" -> (["rad"], ["s^2"]),
    "rad/(s^2 N m)" -> (["rad"], ["s^2", "N", "m"]), "N m" -> (["N", "m"], []), "-" -> ([], [])."""
    def split(group: str) -> list[str]:
        return [f for f in group.strip("()").replace("*", " ").split() if f not in ("1", "-")]

    num, *dens = unit.split("/")
    return split(num), [f for group in dens for f in split(group)]


def _per(unit: str, input_unit: str) -> str:
    """unit / input_unit with one "/" and the denominator's factors in parentheses when there
    are several: rad/s^2 per N m -> rad/(s^2 N m), m/s^4 per rad -> m/(s^4 rad), m/s^2 per 1/s
    -> m s/s^2, per - -> unchanged."""
    if input_unit == "-":
        return unit
    (num, den), (in_num, in_den) = _factors(unit), _factors(input_unit)
    top, bottom = " ".join(num + in_den) or "1", den + in_num
    if not bottom:
        return top
    return f"{top}/{bottom[0]}" if len(bottom) == 1 else f"{top}/({' '.join(bottom)})"


def state_doc(model: ModelDefinition) -> str:
    return ", ".join(_with_unit(q.name, q.unit) for q in model.states)


def input_doc(model: ModelDefinition) -> str:
    return ", ".join(f"{q.name} {q.doc} [{q.unit}]" for q in model.inputs)


def param_doc(model: ModelDefinition) -> str:
    return ", ".join(model.param_names) + " (relative, 0 = nominal)"


def ports_x_u_p(model: ModelDefinition) -> tuple[Port, Port, Port]:
    return (Port("x", model.n_states, 1, f"state: {state_doc(model)}"),
            Port("u", model.n_inputs, 1, f"input: {input_doc(model)}"),
            Port("p", model.n_params, 1, f"uncertainty: {param_doc(model)}"))


def channel_doc(model: ModelDefinition, i: int) -> str:
    """"V [m/s], V' [m/s^2], V'' [m/s^3]": output i's channel states."""
    o, unit = model.outputs[i], output_unit(model, i)
    return ", ".join(_with_unit(_primes(o.state, k), derivative_unit(unit, k)) for k in range(o.degree))


def drift_entries(model: ModelDefinition) -> list[tuple[str, str]]:
    """Per output, (name, unit) of its drift term f_i: ("L_f^3 V", "m/s^4")."""
    return [(f"L_f^{o.degree} {o.state}", derivative_unit(output_unit(model, i), o.degree))
            for i, o in enumerate(model.outputs)]


def input_matrix_entries(model: ModelDefinition) -> list[list[tuple[str, str]]]:
    """B's rows of (name, unit): b_ij, f_i's unit per input j's, so b_ij u_j is in f_i's."""
    return [[(f"b{i + 1}{j + 1}", _per(unit, q.unit)) for j, q in enumerate(model.inputs)]
            for i, (_, unit) in enumerate(drift_entries(model))]


# the emitted functions ------------------------------------------------------------------------
def dynamics_function(d: Derivation) -> EmittedFunction:
    m, model = d.model, d.definition
    fn = dense_function(f"{model.prefix}_dynamics", [m.x, m.u, m.p], [m.xdot], ["x", "u", "p"],
                        ["xdot"])
    return EmittedFunction(
        fn, f"The full {model.n_states}-state equations of motion x' = f(x, p) + G(x, p) u.",
        ports_x_u_p(model),
        (Port("xdot", model.n_states, 1, "time derivative of x, in the units of x per second"),))


def dynamics_jac_p_function(d: Derivation) -> EmittedFunction:
    m, model = d.model, d.definition
    fn = dense_function(f"{model.prefix}_dynamics_jac_p", [m.x, m.u, m.p],
                        [ca.jacobian(m.xdot, m.p)], ["x", "u", "p"], ["J"])
    return EmittedFunction(
        fn, f"Exact Jacobian d x' / d p of {model.prefix}_dynamics: the regressor of an online "
            "estimate of p (rbf-dsc-robust's estimator).",
        ports_x_u_p(model),
        (Port("J", model.n_states, model.n_params,
              "d xdot_i / d p_j (column-major: column j is d xdot / d p_j)"),))


def lie_function(d: Derivation) -> EmittedFunction:
    m, model = d.model, d.definition
    outs, n = model.outputs, len(model.outputs)
    fn = dense_function(
        f"{model.prefix}_lie", [m.x, m.p],
        [*[t.channel_states for t in d.towers], d.drift_terms, d.input_matrix],
        ["x", "p"], [*[f"y{o.short}" for o in outs], "f", "B"])
    law = ", ".join(f"{_primes(o.state, o.degree)} = f_{o.short} + B[{i},:] u"
                    for i, o in enumerate(outs))
    entries = input_matrix_entries(model)
    matrix = "[" + ", ".join("[" + ", ".join(n for n, _ in row) + "]" for row in entries) + "]"
    units = ", ".join(_with_unit(*entry) for row in entries for entry in row)
    x_port, _, p_port = ports_x_u_p(model)
    doc = (f"Exact feedback-linearisation terms: {law}." if d.model.affine else
           f"The model is not control-affine: f and B are the outputs' derivatives "
           f"{', '.join(_primes(o.state, o.degree) for o in outs)} and their Jacobian in u, "
           f"both at u = 0 ({law} to first order in u).")
    return EmittedFunction(
        fn, doc,
        (x_port, p_port),
        (*[Port(f"y{o.short}", o.degree, 1, f"{o.label} channel states {channel_doc(model, i)}")
           for i, o in enumerate(outs)],
         Port("f", n, 1, "drift terms " + ", ".join(
             f"f_{o.short} = {_with_unit(*e)}" for o, e in zip(outs, drift_entries(model)))),
         Port("B", n, model.n_inputs, f"input matrix {matrix} (column-major): {units}")))


def mismatch_function(d: Derivation) -> EmittedFunction:
    """What the true model adds to each nominal channel state's derivative.

    For a nominal channel state z_i(x), z_i' = grad z_i . F(x, u, p) = (nominal chain term)
    + grad z_i . (F(x, u, p) - F(x, u, 0)). The second part is exactly the unknown function
    the RBF nets approximate (seed eq. 7): f_v1..f_v3, f_h1..f_h4.
    """
    m, model = d.model, d.definition
    z = d.nominal_channel_states
    zero = ca.SX.zeros(m.p.shape)
    delta_field = m.xdot - ca.substitute(m.xdot, m.p, zero)
    mismatch = ca.cse(ca.mtimes(ca.jacobian(z, m.x), delta_field))
    parts, docs, start = [], [], 0
    for i, o in enumerate(model.outputs):
        parts.append(mismatch[start:start + o.degree])
        start += o.degree
        unit = output_unit(model, i)
        docs.append(", ".join(f"f_{o.short}{k + 1} [{derivative_unit(unit, k + 1)}]"
                              for k in range(o.degree)))
    names = [f"d{o.short}" for o in model.outputs]
    fn = dense_function(f"{model.prefix}_mismatch", [m.x, m.u, m.p], parts, ["x", "u", "p"], names)
    return EmittedFunction(
        fn, "Exact uncertainty terms of the strict-feedback form: the true minus the nominal "
            "derivative of each nominal channel state (the functions the RBF nets learn).",
        ports_x_u_p(model),
        tuple(Port(name, o.degree, 1, doc) for name, o, doc in zip(names, model.outputs, docs)))


def trim_point(model: ModelDefinition, z: ca.SX, conditions: ca.SX) -> tuple[ca.SX, ca.SX]:
    """(x, u) of the trim specification at unknowns z and condition values."""
    t = model.trim
    values = {n: conditions[i] for i, n in enumerate(t.conditions)}
    values.update({n: z[i] for i, n in enumerate(t.unknowns)})
    values.update({inp: values[state] for inp, state in t.tied})
    x = ca.vertcat(*[values.get(n, 0) for n in model.state_names])
    u = ca.vertcat(*[values.get(n, 0) for n in model.input_names])
    return x, u


def trim_functions(d: Derivation) -> tuple[EmittedFunction, EmittedFunction]:
    """Residual of the trim specification and its Jacobian in the unknowns z."""
    m, model = d.model, d.definition
    t = model.trim
    z = ca.SX.sym("z", len(t.unknowns))
    port = t.conditions_port
    vh = ca.SX.sym(port, len(t.conditions))
    x, u = trim_point(model, z, vh)
    xdot = ca.substitute(m.xdot, ca.vertcat(m.x, m.u), ca.vertcat(x, u))
    residual = ca.vertcat(*[xdot[model.state_index(n)] for n in t.residual])

    tied = ", ".join(f"{a} = {b}" for a, b in t.tied)
    zeros = [n for n in model.state_names if n not in t.conditions + t.unknowns]
    z_port = Port("z", len(t.unknowns), 1, "trim unknowns " + ", ".join(
        _with_unit(n, model.unit_of(n)) for n in t.unknowns) + (f" ({tied})" if tied else ""))
    vh_port = Port(port, len(t.conditions), 1, f"{t.conditions_label} " + ", ".join(
        _with_unit(n, model.unit_of(n)) for n in t.conditions)
        + (f" ({' = '.join(zeros)} = 0)" if zeros else ""))
    p_port = ports_x_u_p(model)[2]
    res = dense_function(f"{model.prefix}_trim_residual", [z, vh, m.p], [residual],
                         ["z", port, "p"], ["r"])
    jac = dense_function(f"{model.prefix}_trim_jacobian", [z, vh, m.p],
                         [ca.jacobian(residual, z)], ["z", port, "p"], ["J"])
    r_doc = ", ".join(f"{n}' [{rate_unit(model.unit_of(n))}]" for n in t.residual)
    n_z = len(t.unknowns)
    return (
        EmittedFunction(res, f"{t.what[:1].upper()}{t.what[1:]} residual: zero at a trim point.",
                        (z_port, vh_port, p_port), (Port("r", n_z, 1, r_doc),)),
        EmittedFunction(jac, f"Exact Jacobian of {model.prefix}_trim_residual with respect to z.",
                        (z_port, vh_port, p_port),
                        (Port("J", n_z, n_z, "d r / d z (column-major)"),)),
    )


def model_functions(d: Derivation) -> tuple[EmittedFunction, ...]:
    """Everything that goes into generated/<prefix>_model.c, in emission order."""
    return (dynamics_function(d), lie_function(d), mismatch_function(d), *trim_functions(d),
            dynamics_jac_p_function(d))
