"""From an FMU's rendered texts and fixed sources to its archive members, GUID and binary.

The GUID is a hash of everything in the FMU but itself (sources, description), so two builds of
the same model give the same GUID, and a binary from another build is refused at instantiate.
"""

from __future__ import annotations

import hashlib
import uuid
from dataclasses import dataclass
from importlib import metadata
from typing import Any, Callable

from .binary import compile_binary, platform_folder
from .headers import fmi_headers
from .render import render
from .variables import Unknown, VariableTable

_PLACEHOLDER = "{00000000-0000-0000-0000-000000000000}"
#: The log categories every FMU of the project declares (the wrappers use exactly these two).
LOG_CATEGORIES = (("logStatusError", "errors and discarded steps: bad use of the API, invalid values"),
                  ("logAll", "everything else (with fmi2SetDebugLogging on)"))


@dataclass(frozen=True)
class Fmu:
    """An FMU's archive members (path -> bytes) and its GUID."""

    identifier: str
    guid: str
    files: dict[str, bytes]


def cosimulation_description(identifier: str, description: str, table: VariableTable,
                              outputs: tuple[Unknown, ...], s: dict[str, Any], fmi_version: int,
                              **common: Any) -> str:
    """modelDescription.xml of a Co-Simulation-only FMU that steps at the scenario's dt."""
    return render(f"modelDescription{fmi_version}.xml.j2", model_name=identifier, tool_version=metadata.version("ahv-codegen"),
                  description=description, model_exchange=False, variable_step=False,
                  compiled_sources=[wrapper_name(identifier)], units=table.units(),
                  log_categories=LOG_CATEGORIES, stop_time=repr(s["t_final"]), step_size=repr(s["dt"]),
                  outputs=outputs, derivatives=(), initial_unknowns=(), identifier=identifier,
                  variables=table.variables, **common)


def wrapper_name(identifier: str) -> str:
    """The FMU's own C file in sources/ (the FMI wrapper that includes the emitted code)."""
    return f"{identifier}_fmu.c"


def content_guid(parts: dict[str, bytes]) -> str:
    """A UUID-shaped GUID from the sha256 of the named parts."""
    digest = hashlib.sha256()
    for name in sorted(parts):
        digest.update(name.encode() + b"\0" + hashlib.sha256(parts[name]).digest())
    return "{" + str(uuid.UUID(bytes=digest.digest()[:16])) + "}"


def assemble(identifier: str, texts: Callable[[str], dict[str, str]], model_sources: dict[str, bytes],
             fmi_version: int = 2) -> Fmu:
    """texts(guid) gives modelDescription.xml and sources/<wrapper_name>; model_sources are the
    emitted C files the wrapper includes. Returns the FMU with its compiled binary."""
    headers = fmi_headers(fmi_version)
    fixed = {f"sources/{n}": data for n, data in model_sources.items()}
    fixed |= {f"sources/{h.name}": h.read_bytes() for h in headers}
    if fmi_version == 3:  # FMI 3 lists the sources to compile in sources/buildDescription.xml
        fixed["sources/buildDescription.xml"] = render(
            "buildDescription.xml.j2", identifier=identifier, compiled_sources=[wrapper_name(identifier)]).encode()
    guid = content_guid(fixed | {k: v.encode() for k, v in texts(_PLACEHOLDER).items()})
    files = fixed | {k: v.encode() for k, v in texts(guid).items()}
    sources = {k.removeprefix("sources/"): v for k, v in files.items() if k.startswith("sources/")}
    folder, suffix = platform_folder(fmi_version)
    files[f"binaries/{folder}/{identifier}{suffix}"] = compile_binary(
        sources, (wrapper_name(identifier),), headers[0].parent)
    return Fmu(identifier, guid, files)
