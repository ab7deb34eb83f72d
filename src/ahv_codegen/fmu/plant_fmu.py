"""The plant FMU's files: modelDescription.xml, sources/ and the binary, with a content GUID.

The GUID is a hash of everything in the FMU but itself (sources, description), so two builds of
the same model give the same GUID, and a binary from another build is refused at instantiate.
"""

from __future__ import annotations

import hashlib
import uuid
from dataclasses import dataclass
from importlib import metadata

from .. import scenario
from ..derive.model_table import DEFAULT_TABLE, ModelTable
from ..paths import GENERATED_DIR
from ..trim import trim
from .binary import compile_binary, platform_folder
from .headers import fmi_headers
from .plant import PlantStructure, plant_structure
from .render import render

IDENTIFIER = "ahv_plant"
MODEL_SOURCES = ("ahv_model.c", "ahv_model.h")
_PLACEHOLDER = "{00000000-0000-0000-0000-000000000000}"
LOG_CATEGORIES = (("logStatusError", "errors: bad use of the API, invalid values"),
                  ("logAll", "everything else (with fmi2SetDebugLogging on)"))


@dataclass(frozen=True)
class Fmu:
    """An FMU's archive members (path -> bytes) and its GUID."""

    identifier: str
    guid: str
    files: dict[str, bytes]


def content_guid(parts: dict[str, bytes]) -> str:
    """A UUID-shaped GUID from the sha256 of the named parts."""
    digest = hashlib.sha256()
    for name in sorted(parts):
        digest.update(name.encode() + b"\0" + hashlib.sha256(parts[name]).digest())
    return "{" + str(uuid.UUID(bytes=digest.digest()[:16])) + "}"


def _texts(s: PlantStructure, guid: str, table: ModelTable, stop_time: float, step: float) -> dict[str, str]:
    t = s.table
    common = dict(source="derive/ (model table, Lie derivatives) and templates/fmu/",
                  table_digest=table.digest(), identifier=IDENTIFIER, guid=guid,
                  variables=t.variables)
    offsets, row = [], 0
    for size in s.lie_sizes:
        offsets.append(row)
        row += size
    return {
        "modelDescription.xml": render(
            "modelDescription2.xml.j2", model_name=IDENTIFIER, tool_version=metadata.version("ahv-codegen"),
            description="Air-breathing hypersonic vehicle (NASA generic winged cone, Mach 15): exact "
                        "longitudinal model with its feedback-linearisation terms",
            compiled_sources=[f"{IDENTIFIER}.c"], units=t.units(), log_categories=LOG_CATEGORIES,
            stop_time=repr(stop_time), step_size=repr(step), outputs=s.outputs,
            derivatives=s.derivatives, initial_unknowns=s.initial_unknowns, **common),
        f"sources/{IDENTIFIER}.c": render(
            "plant_fmi2.c.j2", n_vars=len(t.variables), groups=list(t.groups.items()),
            model_includes=["ahv_model.h", "ahv_model.c"],
            lie_total=row, lie_rows=s.lie_rows, lie_offsets=offsets, **common),
    }


def plant_fmu(table: ModelTable = DEFAULT_TABLE, fmi_version: int = 2) -> Fmu:
    """Build the plant FMU in memory: trim, structure, texts, GUID, binary."""
    if fmi_version != 2:
        raise ValueError(f"FMI {fmi_version} of the plant is not available yet")
    paper = scenario.load("paper")
    point = trim(table.V0, table.h0)
    s = plant_structure(table, list(point.state), list(point.input), paper["dt"])
    headers = fmi_headers(fmi_version)
    fixed = {f"sources/{n}": (GENERATED_DIR / n).read_bytes() for n in MODEL_SOURCES}
    fixed |= {f"sources/{h.name}": h.read_bytes() for h in headers}
    draft = {k: v.encode() for k, v in _texts(s, _PLACEHOLDER, table, paper["t_final"], paper["dt"]).items()}
    guid = content_guid(fixed | draft)
    files = fixed | {k: v.encode() for k, v in _texts(s, guid, table, paper["t_final"], paper["dt"]).items()}
    sources = {k.removeprefix("sources/"): v for k, v in files.items() if k.startswith("sources/")}
    folder, suffix = platform_folder(fmi_version)
    files[f"binaries/{folder}/{IDENTIFIER}{suffix}"] = compile_binary(
        sources, (f"{IDENTIFIER}.c",), headers[0].parent)
    return Fmu(IDENTIFIER, guid, files)
