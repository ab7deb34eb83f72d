"""A pendulum driven by a torque at its pivot, in (angle, rate): the plant the momentum-state
design (pendulum_momentum.py) flies through its state map."""

from dataclasses import dataclass
from typing import Any

from ahv_codegen.derive.model_def import LoopSpec, ModelDefinition, Output, Quantity, TrimSpec


@dataclass(frozen=True)
class Pendulum:
    """Mass, length to the centre of mass, inertia about the pivot, friction, gravity (SI)."""

    mass: float = 1.0  # kg
    length: float = 0.5  # m
    J: float = 0.3  # kg m^2
    b: float = 0.1  # N m s
    g: float = 9.81
    theta0: float = 0.3  # rad, the nominal angle from the hanging position


def equations(m: Any, x: Any, u: Any, p: Any, c: Pendulum) -> dict[str, Any]:
    """J theta'' = tau - b theta' - mass g length sin(theta)."""
    weight = c.mass * (1 + p.d_m) * c.g * c.length
    return {"theta": x.omega, "omega": (u.tau - c.b * x.omega - weight * m.sin(x.theta)) / c.J}


CONSTANTS = Pendulum()

MODEL = ModelDefinition(
    name="pendulum_rate", prefix="pendr", summary="the pendulum model in angle and rate",
    states=(Quantity("theta", "rad", "angle"), Quantity("omega", "rad/s", "angular rate")),
    inputs=(Quantity("tau", "N m", "pivot torque"),),
    params=(Quantity("d_m", "-", "relative error of the mass"),),
    constants=CONSTANTS, equations=equations,
    outputs=(Output("theta", 2, "angle", "a"),),
    trim=TrimSpec(conditions=("theta",), unknowns=("tau",), residual=("omega",), guess=(0.0,),
                  bounds=(20.0,), what="hold", conditions_label="angle"),
    operating_point=(CONSTANTS.theta0,),
    loop=LoopSpec(noise_states=("theta",), disturbance=((("omega", 1.0),),),
                  disturbance_doc="theta'' [rad/s^2]", lagged_input="tau"),
    noun="the pendulum")
