"""The plant FMU: the emitted model (generated/ahv_model.c) behind the FMI 2 or 3 API, ME and CS."""

from __future__ import annotations

from importlib import metadata

from .. import scenario
from ..derive.models import DEFAULT_MODEL
from ..derive.model_def import ModelDefinition
from ..paths import GENERATED_DIR
from ..trim import trim
from .package import LOG_CATEGORIES, Fmu, assemble, wrapper_name
from .plant import PlantStructure, plant_structure
from .render import render

IDENTIFIER = "ahv_plant"
MODEL_SOURCES = ("ahv_model.c", "ahv_model.h")
DESCRIPTION = ("Air-breathing hypersonic vehicle (NASA generic winged cone, Mach 15): exact "
               "longitudinal model with its feedback-linearisation terms")


def _texts(s: PlantStructure, guid: str, table: ModelDefinition, stop_time: float, step: float,
           fmi_version: int) -> dict[str, str]:
    t = s.table
    common = dict(source="derive/ (model table, Lie derivatives) and templates/fmu/",
                  table_digest=table.table_digest(), identifier=IDENTIFIER, guid=guid,
                  variables=t.variables)
    offsets, row = [], 0
    for size in s.lie_sizes:
        offsets.append(row)
        row += size
    return {
        "modelDescription.xml": render(
            f"modelDescription{fmi_version}.xml.j2", model_name=IDENTIFIER, tool_version=metadata.version("ahv-codegen"),
            description=DESCRIPTION, model_exchange=True, variable_step=True,
            compiled_sources=[wrapper_name(IDENTIFIER)], units=t.units(), log_categories=LOG_CATEGORIES,
            stop_time=repr(stop_time), step_size=repr(step), outputs=s.outputs,
            derivatives=s.derivatives, initial_unknowns=s.initial_unknowns, **common),
        f"sources/{wrapper_name(IDENTIFIER)}": render(
            f"plant_fmi{fmi_version}.c.j2", n_vars=len(t.variables), groups=list(t.groups.items()),
            model_includes=list(MODEL_SOURCES[::-1]), lie_total=row, lie_rows=s.lie_rows,
            lie_offsets=offsets, **common),
    }


def plant_fmu(table: ModelDefinition = DEFAULT_MODEL, fmi_version: int = 2) -> Fmu:
    """Build the plant FMU in memory: trim, structure, texts, GUID, binary."""
    if fmi_version not in (2, 3):
        raise ValueError(f"FMI {fmi_version} does not exist (2 or 3)")
    paper = scenario.load("paper")
    point = trim(*table.operating_point)
    s = plant_structure(table, list(point.state), list(point.input), paper["dt"], with_time=fmi_version == 3)
    sources = {n: (GENERATED_DIR / n).read_bytes() for n in MODEL_SOURCES}
    return assemble(IDENTIFIER, lambda guid: _texts(s, guid, table, paper["t_final"], paper["dt"], fmi_version),
                    sources, fmi_version)
