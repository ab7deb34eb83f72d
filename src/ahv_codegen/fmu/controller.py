"""What the controller FMU exposes: the sampled RBF-DSC of generated/ahv_controller.c.

Inputs the measured state and the filtered reference, outputs the commands (held over the
next sample), parameters one scalar per entry of the controller's parameter vector. Every size
and offset comes from derive/loop_layout.py's layouts and the generated header's documented
ports (which must agree: a controller generated for another layout is refused).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from ..build import BuildError
from ..derive.loop_layout import Structure, controller_param_layout, controller_state_layout, loop_state_layout
from ..derive.models import DEFAULT_MODEL
from ..params import controller_values, pack
from .parameters import parameter_entries
from .ports import Port, check_port_sizes, header_ports
from ..derive.model_def import rate_unit
from .variables import Unknown, VariableTable, named_units


@dataclass(frozen=True)
class ControllerStructure:
    """Variables, outputs and the port order of ahv_ctrl_step / ahv_ctrl_init."""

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


def controller_structure(s: dict[str, Any], structure: Structure, header: str,
                         x0: np.ndarray, u0: np.ndarray, with_time: bool = False) -> ControllerStructure:
    """Variables of the controller FMU for scenario s, started at the trim (x0, u0) (with the
    independent variable time last, for FMI 3)."""
    cs, cp = controller_state_layout(structure), controller_param_layout(structure)
    step, init = header_ports(header, "ahv_ctrl_step"), header_ports(header, "ahv_ctrl_init")
    loop = loop_state_layout(structure)
    sizes = {"x": len(DEFAULT_MODEL.state_names), "ref": loop.sizes["ref"], "cstate": cs.size, "P": cp.size,
             "u": len(DEFAULT_MODEL.input_names)}
    check_port_sizes(step, {k: v for k, v in sizes.items() if k != "cstate"} | {"cstate_next": cs.size}, "ahv_ctrl_step")
    check_port_sizes(init, {"x": sizes["x"], "ref": sizes["ref"], "P": sizes["P"], "cstate": cs.size}, "ahv_ctrl_init")
    P = packed(lambda: pack(cp, controller_values(s, x0)))
    t = VariableTable()
    t.add_group("x", [dict(name=n, causality="input", variability="continuous", initial=None, unit=u,
                           start=float(v), kind="input", description=f"measured {n}")
                      for n, u, v in zip(DEFAULT_MODEL.state_names, tuple(q.unit for q in DEFAULT_MODEL.states), x0)])
    ports = {p.name: p for p in step}
    ref = _reference_variables(ports["ref"])
    ref_start = [x0[0], 0.0, x0[1], 0.0]  # the loop's reference starts at the trim, at rest
    t.add_group("ref", [item | dict(start=float(v)) for item, v in zip(ref, ref_start)])
    t.add_group("u", [dict(name=n, causality="output", variability="continuous", initial="exact",
                           unit=u, start=float(v), kind="fixed",
                           description=f"command {n} of the last sample, held (start: trim)")
                      for n, u, v in zip(DEFAULT_MODEL.input_names, (q.unit for q in DEFAULT_MODEL.inputs), u0)])
    velocity_unit, altitude_unit = tuple(q.unit for q in DEFAULT_MODEL.states)[0], tuple(q.unit for q in DEFAULT_MODEL.states)[1]
    for _ in range(DEFAULT_MODEL.outputs[0].degree):
        velocity_unit = rate_unit(velocity_unit)
    for _ in range(DEFAULT_MODEL.outputs[1].degree):
        altitude_unit = rate_unit(altitude_unit)
    t.add_group("u_raw", [dict(name=n, causality="output", variability="continuous", initial="exact",
                               unit=u, start=0.0, kind="fixed",
                               description=f"pseudo-control {n} of the last sample (before allocation)")
                          for n, u in (("u_v", velocity_unit), ("u_h", altitude_unit))])
    t.add_group("guard", [dict(name="b_guard", causality="output", variability="continuous", initial="exact",
                               unit=None, start=0.0, kind="fixed",
                               description="1 when the ill-conditioned-B guard acted in the last sample")])
    t.add_group("p", parameter_entries(cp, P))
    if with_time:
        t.add_time()
    outputs = tuple(Unknown(v, ()) for g in ("u", "u_raw", "guard") for v in t.vrs(g))
    return ControllerStructure(t, outputs, step, init, cp.offsets["dt"], cs.size)
