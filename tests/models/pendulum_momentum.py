"""The pendulum of pendulum_rate.py in (angle, angular momentum L = J theta'): a design model
whose states differ from its plant's, so its LoopSpec declares how they are computed from the
plant's (state_map)."""

from dataclasses import dataclass
from typing import Any

from ahv_codegen.derive.model_def import LoopSpec, ModelDefinition, Output, Quantity, TrimSpec


@dataclass(frozen=True)
class Pendulum:
    """The designer's numbers (SI): the plant's, with a mass 10 % light and no friction."""

    mass: float = 0.9  # kg
    length: float = 0.5  # m
    J: float = 0.3  # kg m^2
    b: float = 0.0  # N m s
    g: float = 9.81
    theta0: float = 0.3  # rad


CONSTANTS = Pendulum()


def equations(m: Any, x: Any, u: Any, p: Any, c: Pendulum) -> dict[str, Any]:
    """L' = tau - b L / J - mass g length sin(theta)."""
    weight = c.mass * (1 + p.d_m) * c.g * c.length
    return {"theta": x.L / c.J, "L": u.tau - c.b * x.L / c.J - weight * m.sin(x.theta)}


def state_map(m: Any, x: Any, c: Pendulum) -> dict[str, Any]:
    """The design's states from the plant's (theta, omega)."""
    return {"theta": x.theta, "L": c.J * x.omega}


MODEL = ModelDefinition(
    name="pendulum_momentum", prefix="pendm", summary="the pendulum model in angle and momentum",
    states=(Quantity("theta", "rad", "angle"), Quantity("L", "kg m^2/s", "angular momentum")),
    inputs=(Quantity("tau", "N m", "pivot torque"),),
    params=(Quantity("d_m", "-", "relative error of the mass"),),
    constants=CONSTANTS, equations=equations,
    outputs=(Output("theta", 2, "angle", "a"),),
    trim=TrimSpec(conditions=("theta",), unknowns=("tau",), residual=("L",), guess=(0.0,),
                  bounds=(20.0,), what="hold", conditions_label="angle"),
    operating_point=(CONSTANTS.theta0,),
    loop=LoopSpec(noise_states=("theta",), disturbance=((("L", 1.0),),),
                  disturbance_doc="L' [N m]", lagged_input="tau", state_map=state_map),
    noun="the pendulum")
