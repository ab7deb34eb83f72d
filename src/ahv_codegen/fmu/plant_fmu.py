"""The plant FMU: a model's emitted C (prefix_model.c) behind the FMI 2 or 3 API, ME and CS."""

from __future__ import annotations

from importlib import metadata

from ..core import scenario
from ..derive.models import DEFAULT, load
from ..compiled.model import load_model
from ..compiled.sources import model_source
from ..sim.trim import trim
from .package import LOG_CATEGORIES, Fmu, assemble, wrapper_name
from .plant import PlantStructure, plant_structure
from .render import render


def plant_identifier(model_name: str = DEFAULT) -> str:
    """ahv_plant for the default model, prefix_plant for any other."""
    return f"{load(model_name).prefix}_plant"


def _texts(s: PlantStructure, guid: str, model_name: str, stop_time: float, step: float,
           fmi_version: int) -> dict[str, str]:
    model, t = load(model_name), s.table
    identifier = plant_identifier(model_name)
    common = dict(source="derive/ (model definition, Lie derivatives) and templates/fmu/",
                  table_digest=model.table_digest(), identifier=identifier, guid=guid,
                  variables=t.variables, prefix=model.prefix, summary=model.summary)
    offsets, row = [], 0
    for size in s.lie_sizes:
        offsets.append(row)
        row += size
    description = (f"{model.summary[:1].upper()}{model.summary[1:]}: the exact model "
                   f"{model.prefix}_model.c with its feedback-linearisation terms")
    return {
        "modelDescription.xml": render(
            f"modelDescription{fmi_version}.xml.j2", model_name=identifier,
            tool_version=metadata.version("ahv-codegen"), description=description,
            model_exchange=True, variable_step=True, compiled_sources=[wrapper_name(identifier)],
            units=t.units(), log_categories=LOG_CATEGORIES, stop_time=repr(stop_time),
            step_size=repr(step), outputs=s.outputs, derivatives=s.derivatives,
            initial_unknowns=s.initial_unknowns, **common),
        f"sources/{wrapper_name(identifier)}": render(
            f"plant_fmi{fmi_version}.c.j2", n_vars=len(t.variables), groups=list(t.groups.items()),
            model_includes=[f"{model.prefix}_model.h", f"{model.prefix}_model.c"], lie_total=row,
            lie_rows=s.lie_rows, lie_offsets=offsets, **common),
    }


def plant_fmu(model_name: str = DEFAULT, fmi_version: int = 2) -> Fmu:
    """Build the plant FMU of a model (builtin name or model file) in memory: trim at its
    operating point, structure, texts, GUID, binary."""
    if fmi_version not in (2, 3):
        raise ValueError(f"FMI {fmi_version} does not exist (2 or 3)")
    model = load(model_name)
    paper = scenario.load("paper", {"model": model_name}) if model.loop is not None \
        else scenario.load("paper")  # the model's own base scenario: its step and run length
    point = trim(*model.operating_point, model=load_model(model_name))
    s = plant_structure(model, list(point.state), list(point.input), paper["dt"],
                        with_time=fmi_version == 3)
    source = model_source(model_name)
    sources = {p.name: p.read_bytes() for p in (source, source.with_suffix(".h"))}
    stop_time = paper["t_final"] if model.loop is not None else model.stop_time
    return assemble(plant_identifier(model_name),
                    lambda guid: _texts(s, guid, model_name, stop_time, paper["dt"],
                                        fmi_version), sources, fmi_version)
