"""An SSP package (<prefix>_loop.ssp) of a model's plant and controller FMUs, coupled by
variable names.

Every controller input named like a plant output is connected to it (the measured states), and
every plant input named like a controller output (the commands); the step is the controller's
sample time. The controller's reference inputs stay open.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass

from ..derive.model_def import ModelDefinition
from .archive import zip_bytes
from .package import Fmu
from .render import render


def ssp_name(model: ModelDefinition) -> str:
    """The SSP's name (and its file's stem): ahv_loop for the default model."""
    return f"{model.prefix}_loop"


@dataclass(frozen=True)
class Component:
    name: str
    source: str
    connectors: tuple[tuple[str, str], ...]  # (variable, "input" | "output")


def _ports(fmu: Fmu) -> tuple[list[str], list[str]]:
    """Input and output names of an FMI 2 FMU, from its modelDescription.xml, in order."""
    variables = list(ET.fromstring(fmu.files["modelDescription.xml"]).iter("ScalarVariable"))
    return ([v.get("name") for v in variables if v.get("causality") == "input"],
            [v.get("name") for v in variables if v.get("causality") == "output"])


def system_structure(name: str, plant: Fmu, controller: Fmu, step: float, stop_time: float) -> str:
    """SystemStructure.ssd text coupling plant and controller by variable names."""
    p_in, p_out = _ports(plant)
    c_in, c_out = _ports(controller)
    measured = [n for n in c_in if n in p_out]
    commands = [n for n in p_in if n in c_out]
    if not measured or not commands:
        raise ValueError("plant and controller share no variable names to couple")
    connections = [("plant", n, "controller", n) for n in measured] + [("controller", n, "plant", n) for n in commands]
    components = [
        Component("plant", f"resources/{plant.identifier}.fmu",
                  tuple((n, "output") for n in measured) + tuple((n, "input") for n in commands)),
        Component("controller", f"resources/{controller.identifier}.fmu",
                  tuple((n, "input") for n in measured) + tuple((n, "output") for n in commands)),
    ]
    return render("SystemStructure.ssd.j2", name=name, components=components, connections=connections,
                  step=repr(step), stop_time=repr(stop_time))


def ssp_files(name: str, plant: Fmu, controller: Fmu, step: float, stop_time: float) -> dict[str, bytes]:
    """The members of the SSP name: SystemStructure.ssd and the two FMUs under resources/."""
    return {"SystemStructure.ssd": system_structure(name, plant, controller, step, stop_time).encode(),
            f"resources/{plant.identifier}.fmu": zip_bytes(plant.files),
            f"resources/{controller.identifier}.fmu": zip_bytes(controller.files)}
