"""The controller FMU: the emitted RBF-DSC controller of the scenario's model behind the FMI
Co-Simulation API.

Parameters start from a scenario (a builtin name or a TOML file, resolved over `paper`): its
model, gains, widths, rates and the controller choice (use_rbf, damping). A scenario whose RBF
centres differ from the generated controller's, or a model file, gets its controller generated
on demand into the build cache (compiled.sources; generated/ is never written).
"""

from __future__ import annotations

from typing import Any

from ..core import scenario as scenarios
from ..derive.loop_layout import LoopNames, loop_names
from ..derive.loop_layout import Structure
from ..derive.model_def import ModelDefinition
from ..core.scenario import model_of
from ..compiled.sources import loop_files
from ..sim.simulate import start_trim
from .controller import ControllerStructure, controller_structure
from .ports import port_indices
from .package import Fmu, assemble, cosimulation_description, wrapper_name
from .render import render


def description(model: ModelDefinition) -> str:
    return (f"Sampled RBF-DSC controller of {model.summary} (RBF-neural-network adaptive dynamic "
            "surface control; use_rbf = 0 and damping = 0 give traditional DSC)")


def _texts(c: ControllerStructure, names: LoopNames, model: ModelDefinition, guid: str,
           s: dict[str, Any], fmi_version: int) -> dict[str, str]:
    t, identifier = c.table, names.controller
    common = dict(source="derive/ (loop layouts, controller) and templates/fmu/",
                  table_digest=model.table_digest(), identifier=identifier, guid=guid,
                  variables=t.variables)
    return {
        "modelDescription.xml": cosimulation_description(
            identifier, description(model), t, c.outputs, s, fmi_version, source=common["source"],
            table_digest=common["table_digest"], guid=guid),
        f"sources/{wrapper_name(identifier)}": render(
            f"controller_fmi{fmi_version}.c.j2", n_vars=len(t.variables), groups=list(t.groups.items()),
            model_includes=[f"{names.controller}.h", f"{names.controller}.c"], names=names,
            n_cstate=c.cstate_size, p_dt=c.p_dt,
            step_in=port_indices(c.step_ports, "in"), step_out=port_indices(c.step_ports, "out"),
            init_in=port_indices(c.init_ports, "in"), init_out=port_indices(c.init_ports, "out"), **common),
    }


def controller_fmu(s: dict[str, Any] | None = None, fmi_version: int = 2) -> Fmu:
    """Build the controller FMU (identifier <prefix>_controller) in memory for a resolved
    scenario (default: paper), of the model it flies."""
    s = s or scenarios.load("paper")
    model = model_of(s)
    names = loop_names(model)
    point, structure = start_trim(s), Structure(centres=tuple(s["rbf"]["centres"]))
    sources = loop_files(structure, s["model"], names.controller)
    c = controller_structure(s, structure, sources[f"{names.controller}.h"].decode(), point.state,
                             point.input, with_time=fmi_version == 3)
    return assemble(names.controller, lambda guid: _texts(c, names, model, guid, s, fmi_version),
                    sources, fmi_version)
