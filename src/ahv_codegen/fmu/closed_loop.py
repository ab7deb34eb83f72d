"""What the closed-loop FMU exposes: the whole sampled loop of generated/ahv_closed_loop.c.

Parameters are the loop's parameter vector entry by entry (loop_param_layout), except its
commanded V and h, which are inputs (V_cmd, h_cmd), like the uncertainty switch; outputs are the
plant states, the tracking errors and the commands. With sensor noise, the parameter noise_seed
gives the sequence: step k's samples are the compiled rollout's for that seed (the same
counter-based generator, from the steps since initialisation). Sizes and offsets come from
derive/loop_layout.py and are checked against the generated header.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..build import BuildError
from ..derive.loop_layout import RUN_LAYOUT, STEP_METRICS, Structure, loop_param_layout, loop_state_layout
from ..derive.models import DEFAULT_MODEL
from ..params import run_inputs
from .controller import packed
from .parameters import parameter_entries
from .ports import Port, check_port_sizes, header_ports
from .variables import Unknown, VariableTable

#: The loop parameter field whose entries are inputs, not parameters.
COMMAND_FIELD = "ref_cmd"
#: The largest noise seed: the run vector holds it as a double, a whole number up to 2^53.
SEED_MAX = 2.0 ** 53


@dataclass(frozen=True)
class LoopStructure:
    """Variables of the closed-loop FMU and what its C wrapper needs to call ahv_cl_step."""

    table: VariableTable
    outputs: tuple[Unknown, ...]
    step_ports: tuple[Port, ...]
    init_ports: tuple[Port, ...]
    offsets: dict[str, int]  # x, ref in the loop state; dt in P; eta_c, delta_e in the metrics
    sizes: dict[str, int]  # xi, P, metrics, noise
    noisy: bool  # the loop reads noisy measurements: the wrapper draws the samples of each step
    x0: tuple[float, ...]
    u0: tuple[float, ...]


def loop_structure(s: dict[str, Any], structure: Structure, header: str,
                   x0: np.ndarray, u0: np.ndarray, with_time: bool = False) -> LoopStructure:
    """Variables of the closed-loop FMU for scenario s, trimmed at (x0, u0) (with the independent
    variable time last, for FMI 3)."""
    xl, pl = loop_state_layout(structure), loop_param_layout(structure)
    step, init = header_ports(header, "ahv_cl_step"), header_ports(header, "ahv_cl_init")
    check_port_sizes(step, {"xi": xl.size, "P": pl.size, "xi_next": xl.size, "metrics": len(STEP_METRICS)}, "ahv_cl_step")
    check_port_sizes(init, {"x0": len(DEFAULT_MODEL.state_names), "u0": len(DEFAULT_MODEL.input_names), "P": pl.size, "xi0": xl.size}, "ahv_cl_init")
    noise = {p.name: p.size for p in step}.get("noise", 0)
    P = packed(lambda: run_inputs(s, x0, u0).P)
    t = VariableTable()
    t.add_group("active", [dict(name="uncertainty_on", causality="input", variability="continuous",
                                initial=None, unit=None, start=0.0, min=0.0, max=1.0, kind="input",
                                description="0: nominal plant, 1: the true uncertainty p_true applies")])
    t.add_group("x", [dict(name=n, causality="output", variability="continuous", initial="exact", unit=u,
                           start=float(v), kind="output", description=f"plant state {n}")
                      for n, u, v in zip(DEFAULT_MODEL.state_names, tuple(q.unit for q in DEFAULT_MODEL.states), x0)])
    t.add_group("err", [dict(name=f"e_{n}", causality="output", variability="continuous", initial="exact",
                             unit=u, start=0.0, kind="output", description=f"{n} minus its filtered reference")
                        for n, u in zip(DEFAULT_MODEL.state_names[:2], tuple(q.unit for q in DEFAULT_MODEL.states)[:2])])
    t.add_group("u", [dict(name=n, causality="output", variability="continuous", initial="exact", unit=u,
                           start=float(v), kind="output", description=f"{n} applied over the last step")
                      for n, u, v in zip(DEFAULT_MODEL.input_names, (q.unit for q in DEFAULT_MODEL.inputs), u0)])
    command = {COMMAND_FIELD: lambda i: dict(
        name=f"{DEFAULT_MODEL.state_names[i]}_cmd", causality="input", variability="continuous", initial=None,
        unit=tuple(q.unit for q in DEFAULT_MODEL.states)[i], kind="input", description=f"commanded {DEFAULT_MODEL.state_names[i]} (the reference filter's input)")}
    params = parameter_entries(pl, P, command)
    t.add_group("p", params)
    if structure.noise:
        seed = next(f for f in RUN_LAYOUT.fields if f.name == "noise_seed")
        t.add_group("seed", [dict(name="noise_seed", causality="parameter", variability="fixed",
                                  initial="exact", unit=None, start=float(s["noise"]["seed"]), min=0.0,
                                  max=SEED_MAX, kind="fixed", description=seed.doc)])
    if with_time:
        t.add_time()
    outputs = tuple(Unknown(v, ()) for g in ("x", "err", "u") for v in t.vrs(g))
    offsets = {"x": xl.offsets["x"], "ref": xl.offsets["ref"], "dt": pl.offsets["dt"],
               "eta_c": STEP_METRICS.index("eta_c"), "delta_e": STEP_METRICS.index("delta_e")}
    if not noise and structure.noise:
        raise BuildError("the generated closed loop takes no noise samples, the scenario has sensor noise")
    return LoopStructure(t, outputs, step, init, offsets,
                         {"xi": xl.size, "P": pl.size, "metrics": len(STEP_METRICS), "noise": noise},
                         structure.noise,
                         tuple(map(float, x0)), tuple(map(float, u0)))

