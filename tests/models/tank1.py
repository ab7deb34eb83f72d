"""One output: the level of a tank drained through an orifice and filled by a pump (relative
degree 1), the pump behind a first-order motor lag in the loop's actuator model."""

from dataclasses import dataclass
from typing import Any

from ahv_codegen.derive.model_def import LoopSpec, ModelDefinition, Output, Quantity, TrimSpec


@dataclass(frozen=True)
class Tank:
    """Cross-section, orifice coefficient, pump gain (SI)."""

    A: float = 0.5  # m^2
    a: float = 0.02  # m^2 s^-1 m^-1/2: outflow a sqrt(2 g level) ~ a * 4.43 sqrt(level)
    g: float = 9.81
    k: float = 0.01  # m^3/s per V
    level0: float = 1.0  # m


def equations(m: Any, x: Any, u: Any, p: Any, c: Tank) -> dict[str, Any]:
    """Torricelli's outflow against the pump's inflow."""
    return {"level": (c.k * (1 + p.d_k) * u.v - c.a * m.sqrt(2 * c.g * x.level)) / c.A}


CONSTANTS = Tank()

MODEL = ModelDefinition(
    name="tank1", prefix="tank1", summary="the tank model",
    states=(Quantity("level", "m", "water level"),),
    inputs=(Quantity("v", "V", "pump voltage"),),
    params=(Quantity("d_k", "-", "relative error of the pump gain"),),
    constants=CONSTANTS, equations=equations,
    outputs=(Output("level", 1, "level", "l"),),
    trim=TrimSpec(conditions=("level",), unknowns=("v",), residual=("level",), guess=(1.0,),
                  bounds=(24.0,), positive=("level",), what="hold", conditions_label="level"),
    operating_point=(CONSTANTS.level0,),
    loop=LoopSpec(noise_states=("level",), disturbance=((("level", 1.0),),),
                  disturbance_doc="level' [m/s]", lagged_input="v"),
    noun="the tank")
