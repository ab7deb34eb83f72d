"""What the plant FMU exposes: variables from the model's tables, structure from exact sparsity.

Names and units come from the model definition (and the documented ports of the emitted
functions), the default initial state from the trim at the operating point, the dependencies from
the structural sparsity of the emitted CasADi functions' Jacobians. Nothing here is typed twice.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from ..compiled.build import BuildError
from ..derive.loop_layout import channel_state_names
from ..derive.model_def import ModelDefinition, rate_unit
from ..derive.terms import EmittedFunction, derive, dynamics_function, lie_function
from ..core.scenario import SCHEMA
from .variables import Unknown, VariableTable, named_units

#: The largest relative uncertainty a scenario may ask for (delta times a sign).
_P_BOUND = SCHEMA["uncertainty"]["delta"].hi * max(abs(SCHEMA["uncertainty"]["signs"].lo),
                                                  abs(SCHEMA["uncertainty"]["signs"].hi))


@dataclass(frozen=True)
class PlantStructure:
    """The variable table and the three ModelStructure lists of the plant."""

    table: VariableTable
    outputs: tuple[Unknown, ...]
    derivatives: tuple[Unknown, ...]
    initial_unknowns: tuple[Unknown, ...]
    lie_sizes: tuple[int, ...]  # rows of each lie output (yv, yh, f, B), for the C buffers
    lie_rows: tuple[int, ...]  # for each Lie output variable, its row in those outputs stacked


def _rows_depending(jac: ca.Sparsity) -> list[list[int]]:
    """Per row of a Jacobian sparsity, the columns with a structural non-zero."""
    rows: list[list[int]] = [[] for _ in range(jac.size1())]
    for r, c in zip(*jac.get_triplet()):
        rows[r].append(c)
    return [sorted(r) for r in rows]


def _jacobian_rows(fn: EmittedFunction, wrt: tuple[int, ...]) -> list[list[int]]:
    """Rows of d(all outputs stacked) / d(inputs wrt stacked) of an emitted function."""
    f = fn.function
    symbols = [ca.SX.sym(f.name_in(i), f.sparsity_in(i)) for i in range(f.n_in())]
    outputs = f.call(symbols)
    stacked = ca.vertcat(*[ca.vec(o) for o in outputs])
    return _rows_depending(ca.jacobian(stacked, ca.vertcat(*[symbols[i] for i in wrt])).sparsity())


def _lie_variables(model: ModelDefinition, lie: EmittedFunction) -> tuple[list[dict], list[int]]:
    """Output variables of the model's lie function that are not plant states, and their rows
    in its outputs.

    The channel states take channel_state_names (y, y_d1, ...: FMI names hold no primes; the
    outputs are states themselves, so they are not repeated); f and B take the names their port
    documentation gives, B in CasADi's column-major storage order.
    """
    items, rows, row = [], [], 0
    channel = iter(channel_state_names(model))
    chain_ports = {f"y{o.short}" for o in model.outputs}
    for port in lie.outputs:
        pairs = named_units(port.doc)
        if len(pairs) != port.rows * port.cols:
            raise BuildError(f"{lie.name} output {port.name}: its documentation names {len(pairs)} "
                             f"entries, the port has {port.rows * port.cols}")
        if port.cols > 1:  # a matrix documented row by row as b11, b12, ...: column-major order
            pairs = [pairs[r * port.cols + c] for c in range(port.cols) for r in range(port.rows)]
        for k, (doc_name, unit) in enumerate(pairs):
            name = next(channel) if port.name in chain_ports else doc_name
            if name not in model.state_names:
                items.append(dict(name=name, causality="output", variability="continuous",
                                  initial="calculated", unit=unit, kind="output",
                                  description=f"{doc_name}, output {port.name}[{k}] of {lie.name}"))
                rows.append(row + k)
        row += port.rows * port.cols
    return items, rows


def plant_structure(model: ModelDefinition, x0: list[float], u0: list[float], max_step: float,
                    with_time: bool = False) -> PlantStructure:
    """Variables and model structure of the plant FMU with initial state x0 and inputs u0 (and
    the independent variable time, which FMI 3 requires, last)."""
    d = derive(model)
    dyn, lie = dynamics_function(d), lie_function(d)
    t = VariableTable()
    t.add_group("x", [dict(name=q.name, causality="output", variability="continuous",
                           initial="calculated", unit=q.unit, kind="state",
                           description=f"plant state {q.name} (starts at {q.name}_0)")
                      for q in model.states])
    t.add_group("dx", [dict(name=f"der({q.name})", causality="local", variability="continuous",
                            initial="calculated", unit=rate_unit(q.unit), derivative_of=i,
                            kind="derivative", description=f"time derivative of {q.name}")
                       for i, q in enumerate(model.states)])
    t.add_group("u", [dict(name=q.name, causality="input", variability="continuous", initial=None,
                           unit=q.unit, start=s, kind="input",
                           description=f"{q.name}, held over each co-simulation step (start: trim)")
                      for q, s in zip(model.inputs, u0)])
    t.add_group("p", [dict(name=n, causality="parameter", variability="tunable", initial="exact",
                           unit=None, start=0.0, min=-_P_BOUND, max=_P_BOUND, kind="tunable",
                           description=f"relative uncertainty {n} (0 = nominal)")
                      for n in model.param_names])
    t.add_group("x0", [dict(name=f"{q.name}_0", causality="parameter", variability="fixed",
                            initial="exact", unit=q.unit, start=s, kind="fixed",
                            description=f"initial {q.name} (default: {model.trim.what} at the "
                                        "operating point)")
                       for q, s in zip(model.states, x0)])
    t.add_group("max_step", [dict(name="rk4_max_step", causality="parameter", variability="fixed",
                                  initial="exact", unit="s", start=max_step, min=0.0, kind="fixed",
                                  description="co-simulation: longest RK4 substep inside doStep")])
    lie_items, lie_rows = _lie_variables(model, lie)
    t.add_group("lie", lie_items)
    if with_time:
        t.add_time()
    return PlantStructure(t, *_model_structure(t, dyn, lie, lie_rows), lie_sizes=tuple(
        p.rows * p.cols for p in lie.outputs), lie_rows=tuple(lie_rows))


def _model_structure(t: VariableTable, dyn: EmittedFunction, lie: EmittedFunction,
                     lie_rows: list[int]) -> tuple[tuple[Unknown, ...], ...]:
    """Outputs, Derivatives and InitialUnknowns with dependencies from the Jacobian sparsity."""
    x, dx, u, p, x0 = (t.vrs(g) for g in ("x", "dx", "u", "p", "x0"))
    # Columns of the Jacobians: dynamics(x, u, p) and lie(x, p), inputs stacked.
    run_dyn, init_dyn = [*x, *u], [*x0, *u, *p]
    run_lie, init_lie = x, [*x0, *p]
    dyn_rows = _jacobian_rows(dyn, (0, 1, 2))
    lie_all = _jacobian_rows(lie, (0, 1))
    n_x, n_u = len(x), len(u)

    def pick(cols: list[int], columns: list[int], limit: int) -> tuple[int, ...]:
        return tuple(sorted(columns[c] for c in cols if c < limit))

    derivatives = tuple(Unknown(v, pick(r, run_dyn, n_x + n_u)) for v, r in zip(dx, dyn_rows))
    lie_vrs = t.vrs("lie")
    outputs = tuple([Unknown(v, (v,)) for v in x]
                    + [Unknown(v, pick(lie_all[row], run_lie, n_x)) for v, row in zip(lie_vrs, lie_rows)])
    initial = ([Unknown(v, (s,)) for v, s in zip(x, x0)]
               + [Unknown(v, pick(r, init_dyn, len(init_dyn))) for v, r in zip(dx, dyn_rows)]
               + [Unknown(v, pick(lie_all[row], init_lie, len(init_lie))) for v, row in zip(lie_vrs, lie_rows)])
    return outputs, derivatives, tuple(sorted(initial, key=lambda k: k.vr))
