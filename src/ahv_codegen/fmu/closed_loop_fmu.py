"""The closed-loop FMU: the emitted closed loop of the scenario's model (<prefix>_closed_loop.c)
as one Co-Simulation FMU, parameters from a scenario. A scenario with other RBF centres,
transport delays or sensor noise, or a model file, gets its loop generated on demand into the
build cache (compiled.sources; generated/ is never written); with noise the wrapper draws each step's samples as the compiled
rollout does."""

from __future__ import annotations

from dataclasses import replace
from typing import Any

from ..core import scenario as scenarios
from ..derive.loop_layout import LoopNames, loop_names
from ..derive.loop_layout import DEFAULT_STRUCTURE
from ..derive.model_def import ModelDefinition
from ..compiled.params import structure_of
from ..core.scenario import model_of
from ..compiled.sources import loop_files
from ..sim.simulate import start_trim
from .closed_loop import LoopStructure, loop_structure
from .ports import port_indices
from .package import Fmu, assemble, cosimulation_description, wrapper_name
from .render import render


def description(model: ModelDefinition) -> str:
    return (f"The RBF-DSC closed loop of {model.summary} in one FMU: reference filters, sampled "
            "controller and RK4 plant, one loop step per communication step")


def _texts(c: LoopStructure, names: LoopNames, model: ModelDefinition, guid: str, s: dict[str, Any],
           fmi_version: int) -> dict[str, str]:
    t, identifier = c.table, names.closed_loop
    common = dict(source="derive/ (loop layouts, closed loop) and templates/fmu/",
                  table_digest=model.table_digest(), identifier=identifier, guid=guid, variables=t.variables)
    errors = [dict(x=x, ref=ref, name=v.name) for (x, ref), v in zip(c.errors, t.group("err"))]
    return {
        "modelDescription.xml": cosimulation_description(
            identifier, description(model), t, c.outputs, s, fmi_version, source=common["source"],
            table_digest=common["table_digest"], guid=guid),
        f"sources/{wrapper_name(identifier)}": render(
            f"closed_loop_fmi{fmi_version}.c.j2", n_vars=len(t.variables), groups=list(t.groups.items()),
            model_includes=[f"{names.closed_loop}.h", f"{names.closed_loop}.c"], names=names,
            sizes=c.sizes, offsets=c.offsets, errors=errors, applied=c.applied, x0=c.x0, u0=c.u0,
            commands=[v.name for v in t.group("p") if v.causality == "input"], noisy=c.noisy,
            step_in=port_indices(c.step_ports, "in"), step_out=port_indices(c.step_ports, "out"),
            init_in=port_indices(c.init_ports, "in"), init_out=port_indices(c.init_ports, "out"), **common),
    }


def closed_loop_fmu(s: dict[str, Any] | None = None, fmi_version: int = 2) -> Fmu:
    """Build the closed-loop FMU (identifier <prefix>_closed_loop) in memory for a resolved
    scenario (default: paper), of the model it flies."""
    s = s or scenarios.load("paper")
    model = model_of(s)
    names = loop_names(model)
    structure = replace(structure_of(s), log_rows=DEFAULT_STRUCTURE.log_rows)
    point = start_trim(s)
    sources = loop_files(structure, s["model"], names.closed_loop)
    c = loop_structure(s, structure, sources[f"{names.closed_loop}.h"].decode(), point.state, point.input,
                       with_time=fmi_version == 3)
    return assemble(names.closed_loop, lambda guid: _texts(c, names, model, guid, s, fmi_version),
                    sources, fmi_version)
