"""Which FMUs a model has and how each is built (in memory): the plant for every model, the
controller and closed loop for a model (builtin or a file) with a closed loop."""

from __future__ import annotations

from typing import Any, Callable

from ..derive.loop_layout import no_loop_reason
from ..derive.model_def import ModelDefinition
from .closed_loop_fmu import closed_loop_fmu
from .controller_fmu import controller_fmu
from .package import Fmu
from .plant_fmu import plant_fmu

FMI_VERSIONS = (2, 3)

#: Each FMU from (FMI version, resolved scenario, model name or file); the loop's FMUs fly the
#: scenario's model, which names the same model (a model file by its resolved path).
BUILDERS: dict[str, Callable[[int, dict[str, Any], str], Fmu]] = {
    "plant": lambda fmi, s, model: plant_fmu(model, fmi_version=fmi),
    "controller": lambda fmi, s, model: controller_fmu(s, fmi),
    "closed_loop": lambda fmi, s, model: closed_loop_fmu(s, fmi),
}
#: The FMUs that need the closed loop (a model with a LoopSpec).
LOOP_FMUS = ("controller", "closed_loop")


def build_all(fmi: int, scenario: dict[str, Any], which: list[str], model: str) -> dict[str, Fmu]:
    """The chosen FMUs of one FMI version, in memory."""
    return {name: BUILDERS[name](fmi, scenario, model) for name in which}


def loop_refusal(model: ModelDefinition, asked: list[str]) -> str | None:
    """Why the asked FMUs cannot be built for model (None: they can)."""
    loop = [f for f in asked if f in LOOP_FMUS]
    if not loop:
        return None
    if model.loop is None:
        return f"--fmus {' '.join(loop)}: {no_loop_reason(model)}; only its plant FMU exists"
    return None
