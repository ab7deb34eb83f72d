"""The emitted loop code an FMU of a scenario wraps, for the model the scenario flies.

The default structure's code is committed in the model's generated folder; any other structure
(centres, delays, noise, estimator) is generated in memory for that model (generated/ is never
written).
"""

from __future__ import annotations

from ..derive.generate import structure_files
from ..derive.loop_layout import DEFAULT_STRUCTURE, Structure
from ..derive.model_def import ModelDefinition
from ..compiled.model import model_folder


def loop_sources(model: ModelDefinition, structure: Structure, basename: str) -> dict[str, bytes]:
    """basename.c and basename.h of model's loop emitted for structure."""
    names = (f"{basename}.c", f"{basename}.h")
    if structure == DEFAULT_STRUCTURE:
        folder = model_folder(model)
        return {n: (folder / n).read_bytes() for n in names}
    files = structure_files(structure, model)
    return {n: files[n].encode() for n in names}

