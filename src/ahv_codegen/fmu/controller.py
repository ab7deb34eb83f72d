"""What the controller FMU exposes: the sampled RBF-DSC of a model's <prefix>_controller.c.

Inputs the measured state and the filtered reference, outputs the commands (held over the
next sample), parameters one scalar per entry of the controller's parameter vector. Every size
and offset comes from derive/loop_layout.py's layouts and the generated header's documented
ports (which must agree: a controller generated for another layout is refused).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from ..compiled.build import BuildError
from ..derive.loop_layout import loop_names
from ..derive.loop_layout import (Structure, controller_param_layout, controller_state_layout, loop_state_layout,
                                  output_unit, pseudo_controls)
from ..derive.model_def import ModelDefinition
from ..compiled.params import controller_values, pack
from ..core.scenario import model_of
from .parameters import parameter_entries
from .ports import Port, check_port_sizes, header_ports
from .variables import Unknown, VariableTable, named_units


@dataclass(frozen=True)
class ControllerStructure:
    """Variables, outputs and the port order of <prefix>_ctrl_step / <prefix>_ctrl_init."""

    table: VariableTable
    outputs: tuple[Unknown, ...]
    step_ports: tuple[Port, ...]
    init_ports: tuple[Port, ...]
    p_dt: int  # offset of the sample time in the parameter vector
    cstate_size: int


def _reference_variables(port: Port) -> list[dict]:
    """The filtered reference as its port documents it (V_d [m/s], V_d' [m/s^2], ...), a prime
    written _dot in the variable name."""
    items = []
    for n, unit in named_units(port.doc):
        primes = len(n) - len(n.rstrip("'"))
        items.append(dict(name=n.rstrip("'") + "_dot" * primes, causality="input", variability="continuous",
                          initial=None, unit=unit, kind="input", description=f"filtered reference {n}"))
    if len(items) != port.size:
        raise BuildError(f"the controller's reference port documents {len(items)} entries, not {port.size}")
    return items


def packed(make: Callable[[], np.ndarray]) -> np.ndarray:
    """A parameter vector from params.py's packing, or a BuildError if that packing does not fill
    the layout (params.py and derive/loop_layout.py out of step)."""
    try:
        return make()
    except KeyError as e:
        raise BuildError(f"params.py does not fill derive/loop_layout.py's parameter layout: {e.args[0]}") from None


def reference_per_output(model: ModelDefinition, ref_size: int) -> int:
    """Entries of the filtered reference (ref_size in all) per output: y_d, y_d' (the layout's 2)."""
    return ref_size // len(model.outputs)


def reference_starts(model: ModelDefinition, ref_size: int, x0: np.ndarray) -> list[float]:
    """The loop's reference at the trim x0, at rest: per output y_d = y(x0), its derivatives 0."""
    per_output = reference_per_output(model, ref_size)
    return [float(v) for i in model.output_indices for v in [x0[i]] + [0.0] * (per_output - 1)]


def controller_structure(s: dict[str, Any], structure: Structure, header: str,
                         x0: np.ndarray, u0: np.ndarray, with_time: bool = False) -> ControllerStructure:
    """Variables of the controller FMU for scenario s (of the model s flies), started at the trim
    (x0, u0) (with the independent variable time last, for FMI 3)."""
    model = model_of(s)
    names = loop_names(model)
    cs, cp = controller_state_layout(structure, model=model), controller_param_layout(structure, model=model)
    step, init = header_ports(header, names.ctrl_step), header_ports(header, names.ctrl_init)
    loop = loop_state_layout(structure, model=model)
    pseudo = pseudo_controls(model)
    sizes = {"x": model.n_states, "ref": loop.sizes["ref"], "P": cp.size, "u": model.n_inputs}
    check_port_sizes(step, sizes | {"cstate_next": cs.size, "u_raw": len(pseudo)}, names.ctrl_step)
    check_port_sizes(init, {"x": sizes["x"], "ref": sizes["ref"], "P": sizes["P"], "cstate": cs.size}, names.ctrl_init)
    P = packed(lambda: pack(cp, controller_values(s, x0)))
    t = VariableTable()
    t.add_group("x", [dict(name=q.name, causality="input", variability="continuous", initial=None, unit=q.unit,
                           start=float(v), kind="input", description=f"measured {q.name}")
                      for q, v in zip(model.states, x0)])
    ports = {p.name: p for p in step}
    ref = _reference_variables(ports["ref"])
    t.add_group("ref", [item | dict(start=v) for item, v in zip(ref, reference_starts(model, len(ref), x0))])
    t.add_group("u", [dict(name=q.name, causality="output", variability="continuous", initial="exact",
                           unit=q.unit, start=float(v), kind="fixed",
                           description=f"command {q.name} of the last sample, held (start: trim)")
                      for q, v in zip(model.inputs, u0)])
    t.add_group("u_raw", [dict(name=n, causality="output", variability="continuous", initial="exact",
                               unit=output_unit(model, i, o.degree), start=0.0, kind="fixed",
                               description=f"pseudo-control {n} of the last sample (before allocation)")
                          for i, (n, o) in enumerate(zip(pseudo, model.outputs))])
    t.add_group("guard", [dict(name="b_guard", causality="output", variability="continuous", initial="exact",
                               unit=None, start=0.0, kind="fixed",
                               description="1 when the ill-conditioned-B guard acted in the last sample")])
    t.add_group("p", parameter_entries(cp, P))
    if with_time:
        t.add_time()
    outputs = tuple(Unknown(v, ()) for g in ("u", "u_raw", "guard") for v in t.vrs(g))
    return ControllerStructure(t, outputs, step, init, cp.offsets["dt"], cs.size)
