"""The closed-loop FMU: the emitted closed loop (generated/ahv_closed_loop.c) as one FMI 2
Co-Simulation FMU, parameters from a scenario. A scenario with other RBF centres, transport
delays or sensor noise gets its loop generated in memory for that structure (generated/ is never
written); with noise the wrapper draws each step's samples as the compiled rollout does."""

from __future__ import annotations

from dataclasses import replace
from typing import Any

from .. import scenario as scenarios
from ..derive.generate import structure_files
from ..derive.loop_emit import CLOSED_LOOP_BASENAME
from ..derive.loop_layout import DEFAULT_STRUCTURE
from ..derive.models import DEFAULT_MODEL
from ..params import structure_of
from ..paths import GENERATED_DIR
from ..trim import trim
from .closed_loop import LoopStructure, loop_structure
from .ports import port_indices
from .package import Fmu, assemble, cosimulation_description, wrapper_name
from .render import render

IDENTIFIER = "ahv_closed_loop"
DESCRIPTION = ("The RBF-DSC closed loop of the air-breathing hypersonic vehicle in one FMU: reference "
               "filters, sampled controller and RK4 plant, one loop step per communication step")


def _texts(c: LoopStructure, guid: str, s: dict[str, Any], fmi_version: int) -> dict[str, str]:
    t = c.table
    common = dict(source="derive/ (loop layouts, closed loop) and templates/fmu/",
                  table_digest=DEFAULT_MODEL.table_digest(), identifier=IDENTIFIER, guid=guid, variables=t.variables)
    return {
        "modelDescription.xml": cosimulation_description(
            IDENTIFIER, DESCRIPTION, t, c.outputs, s, fmi_version, source=common["source"],
            table_digest=common["table_digest"], guid=guid),
        f"sources/{wrapper_name(IDENTIFIER)}": render(
            f"closed_loop_fmi{fmi_version}.c.j2", n_vars=len(t.variables), groups=list(t.groups.items()),
            model_includes=[f"{CLOSED_LOOP_BASENAME}.h", f"{CLOSED_LOOP_BASENAME}.c"],
            sizes=c.sizes, offsets=c.offsets, x0=c.x0, u0=c.u0, noisy=c.noisy,
            step_in=port_indices(c.step_ports, "in"), step_out=port_indices(c.step_ports, "out"),
            init_in=port_indices(c.init_ports, "in"), init_out=port_indices(c.init_ports, "out"), **common),
    }


def closed_loop_fmu(s: dict[str, Any] | None = None, fmi_version: int = 2) -> Fmu:
    """Build the closed-loop FMU in memory for a resolved scenario (default: paper)."""
    s = s or scenarios.load("paper")
    structure = replace(structure_of(s), log_rows=DEFAULT_STRUCTURE.log_rows)
    point = trim(s["initial"]["V"], s["initial"]["h"])
    names = (f"{CLOSED_LOOP_BASENAME}.c", f"{CLOSED_LOOP_BASENAME}.h")
    if structure == DEFAULT_STRUCTURE:
        sources = {n: (GENERATED_DIR / n).read_bytes() for n in names}
    else:
        generated = structure_files(structure)
        sources = {n: generated[n].encode() for n in names}
    c = loop_structure(s, structure, sources[names[1]].decode(), point.state, point.input, with_time=fmi_version == 3)
    return assemble(IDENTIFIER, lambda guid: _texts(c, guid, s, fmi_version), sources, fmi_version)
