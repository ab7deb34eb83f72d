"""The controller FMU: the emitted RBF-DSC controller behind the FMI 2 Co-Simulation API.

Parameters start from a scenario (a builtin name or a TOML file, resolved over `paper`): its
gains, widths, rates and the controller choice (use_rbf, damping). A scenario whose RBF centres
differ from the generated controller's gets its controller generated in memory for that
structure (generated/ is never written).
"""

from __future__ import annotations

from typing import Any

from .. import scenario as scenarios
from ..derive.generate import structure_files
from ..derive.loop_emit import CONTROLLER_BASENAME
from ..derive.loop_layout import DEFAULT_STRUCTURE, Structure
from ..derive.models import DEFAULT_MODEL
from ..paths import GENERATED_DIR
from ..trim import trim
from .controller import ControllerStructure, controller_structure
from .ports import port_indices
from .package import Fmu, assemble, cosimulation_description, wrapper_name
from .render import render

IDENTIFIER = "ahv_controller"
DESCRIPTION = ("Sampled RBF-DSC controller of the air-breathing hypersonic vehicle (RBF-neural-network "
               "adaptive dynamic surface control; use_rbf = 0 and damping = 0 give traditional DSC)")


def _controller_sources(structure: Structure) -> dict[str, bytes]:
    """ahv_controller.c/.h: the generated ones, or generated in memory for another structure."""
    names = (f"{CONTROLLER_BASENAME}.c", f"{CONTROLLER_BASENAME}.h")
    if structure.centres == DEFAULT_STRUCTURE.centres:
        return {n: (GENERATED_DIR / n).read_bytes() for n in names}
    files = structure_files(Structure(centres=structure.centres))
    return {n: files[n].encode() for n in names}


def _texts(c: ControllerStructure, guid: str, s: dict[str, Any], fmi_version: int) -> dict[str, str]:
    t = c.table
    common = dict(source="derive/ (loop layouts, controller) and templates/fmu/",
                  table_digest=DEFAULT_MODEL.table_digest(), identifier=IDENTIFIER, guid=guid,
                  variables=t.variables)
    return {
        "modelDescription.xml": cosimulation_description(
            IDENTIFIER, DESCRIPTION, t, c.outputs, s, fmi_version, source=common["source"],
            table_digest=common["table_digest"], guid=guid),
        f"sources/{wrapper_name(IDENTIFIER)}": render(
            f"controller_fmi{fmi_version}.c.j2", n_vars=len(t.variables), groups=list(t.groups.items()),
            model_includes=[f"{CONTROLLER_BASENAME}.h", f"{CONTROLLER_BASENAME}.c"],
            n_cstate=c.cstate_size, p_dt=c.p_dt,
            step_in=port_indices(c.step_ports, "in"), step_out=port_indices(c.step_ports, "out"),
            init_in=port_indices(c.init_ports, "in"), init_out=port_indices(c.init_ports, "out"), **common),
    }


def controller_fmu(s: dict[str, Any] | None = None, fmi_version: int = 2) -> Fmu:
    """Build the controller FMU in memory for a resolved scenario (default: paper)."""
    s = s or scenarios.load("paper")
    structure = Structure(centres=tuple(s["rbf"]["centres"]))
    point = trim(s["initial"]["V"], s["initial"]["h"])
    sources = _controller_sources(structure)
    c = controller_structure(s, structure, sources[f"{CONTROLLER_BASENAME}.h"].decode(), point.state,
                             point.input, with_time=fmi_version == 3)
    return assemble(IDENTIFIER, lambda guid: _texts(c, guid, s, fmi_version), sources, fmi_version)
