"""The libraries the build cache should hold before a first simulation: every builtin model's
committed C, its model and, for a model the loop flies, its closed loop (`ahv prebuild`)."""

from __future__ import annotations

from ..derive.loop_layout import DEFAULT_STRUCTURE
from ..derive.models import BUILTIN
from ..derive.models import load as load_definition
from .build import LibrarySpec
from .model import model_library_spec
from .sources import loop_source


def library_specs() -> list[LibrarySpec]:
    """Each builtin model's library and, for a model the loop flies, its closed loop's."""
    specs = []
    for name in BUILTIN:
        specs.append(model_library_spec(name))
        if load_definition(name).loop is not None:
            source = loop_source(DEFAULT_STRUCTURE, name)
            specs.append(LibrarySpec(stem=source.stem, sources=(source,)))
    return specs
