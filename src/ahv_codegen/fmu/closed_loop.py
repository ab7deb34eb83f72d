"""What the closed-loop FMU exposes: the whole sampled loop of a model's <prefix>_closed_loop.c.

Parameters are the loop's parameter vector entry by entry (loop_param_layout), except its
commanded outputs, which are inputs (<output>_cmd: V_cmd, h_cmd), like the uncertainty switch;
outputs are the plant states, the tracking errors (e_<output>) and the applied inputs. With
sensor noise, the parameter noise_seed gives the sequence: step k's samples are the compiled
rollout's for that seed (the same counter-based generator, from the steps since
initialisation). Sizes, names and offsets come from the model and derive/loop_layout.py and are
checked against the generated header.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..compiled.build import BuildError
from ..derive.loop_layout import loop_names
from ..derive.loop_layout import (Structure, loop_param_layout, loop_state_layout, output_unit, run_layout,
                                  step_metrics)
from ..compiled.params import run_inputs
from ..core.scenario import model_of
from .controller import packed, reference_per_output
from .parameters import parameter_entries
from .ports import Port, check_port_sizes, header_ports
from .variables import Unknown, VariableTable

#: The loop parameter field whose entries are inputs, not parameters.
COMMAND_FIELD = "ref_cmd"
#: The largest noise seed: the run vector holds it as a double, a whole number up to 2^53.
SEED_MAX = 2.0 ** 53


@dataclass(frozen=True)
class LoopStructure:
    """Variables of the closed-loop FMU and what its C wrapper needs to call <prefix>_cl_step."""

    table: VariableTable
    outputs: tuple[Unknown, ...]
    step_ports: tuple[Port, ...]
    init_ports: tuple[Port, ...]
    offsets: dict[str, int]  # x in the loop state; dt in P
    errors: tuple[tuple[int, int], ...]  # per output: its state and its filtered reference in xi
    applied: tuple[int, ...]  # per input: the metric that holds it as applied over the step
    sizes: dict[str, int]  # xi, P, metrics, noise
    noisy: bool  # the loop reads noisy measurements: the wrapper draws the samples of each step
    x0: tuple[float, ...]
    u0: tuple[float, ...]


def loop_structure(s: dict[str, Any], structure: Structure, header: str,
                   x0: np.ndarray, u0: np.ndarray, with_time: bool = False) -> LoopStructure:
    """Variables of the closed-loop FMU for scenario s (of the model s flies), trimmed at
    (x0, u0) (with the independent variable time last, for FMI 3)."""
    model = model_of(s)
    names, metrics = loop_names(model), step_metrics(model)
    xl, pl = loop_state_layout(structure, model=model), loop_param_layout(structure, model=model)
    step, init = header_ports(header, names.step), header_ports(header, names.init)
    check_port_sizes(step, {"xi": xl.size, "P": pl.size, "xi_next": xl.size, "metrics": len(metrics)}, names.step)
    check_port_sizes(init, {"x0": model.n_states, "u0": model.n_inputs, "P": pl.size, "xi0": xl.size}, names.init)
    noise = {p.name: p.size for p in step}.get("noise", 0)
    P = packed(lambda: run_inputs(s, x0, u0).P)
    t = VariableTable()
    t.add_group("active", [dict(name="uncertainty_on", causality="input", variability="continuous",
                                initial=None, unit=None, start=0.0, min=0.0, max=1.0, kind="input",
                                description="0: nominal plant, 1: the true uncertainty p_true applies")])
    t.add_group("x", [dict(name=q.name, causality="output", variability="continuous", initial="exact", unit=q.unit,
                           start=float(v), kind="output", description=f"plant state {q.name}")
                      for q, v in zip(model.states, x0)])
    t.add_group("err", [dict(name=f"e_{o.state}", causality="output", variability="continuous", initial="exact",
                             unit=output_unit(model, i), start=0.0, kind="output",
                             description=f"{o.state} minus its filtered reference")
                        for i, o in enumerate(model.outputs)])
    t.add_group("u", [dict(name=q.name, causality="output", variability="continuous", initial="exact", unit=q.unit,
                           start=float(v), kind="output", description=f"{q.name} applied over the last step")
                      for q, v in zip(model.inputs, u0)])
    command = {COMMAND_FIELD: lambda i: dict(
        name=f"{model.outputs[i].state}_cmd", causality="input", variability="continuous", initial=None,
        unit=output_unit(model, i), kind="input",
        description=f"commanded {model.outputs[i].state} (the reference filter's input)")}
    t.add_group("p", parameter_entries(pl, P, command))
    if structure.noise:
        seed = next(f for f in run_layout(model).fields if f.name == "noise_seed")
        t.add_group("seed", [dict(name="noise_seed", causality="parameter", variability="fixed",
                                  initial="exact", unit=None, start=float(s["noise"]["seed"]), min=0.0,
                                  max=SEED_MAX, kind="fixed", description=seed.doc)])
    if with_time:
        t.add_time()
    outputs = tuple(Unknown(v, ()) for g in ("x", "err", "u") for v in t.vrs(g))
    per_output = reference_per_output(model, xl.sizes["ref"])
    errors = tuple((xl.offsets["x"] + i, xl.offsets["ref"] + per_output * k)
                   for k, i in enumerate(model.output_indices))
    if not noise and structure.noise:
        raise BuildError("the generated closed loop takes no noise samples, the scenario has sensor noise")
    return LoopStructure(t, outputs, step, init, {"x": xl.offsets["x"], "dt": pl.offsets["dt"]}, errors,
                         tuple(metrics.index(u) for u in model.input_names),
                         {"xi": xl.size, "P": pl.size, "metrics": len(metrics), "noise": noise},
                         structure.noise, tuple(map(float, x0)), tuple(map(float, u0)))
