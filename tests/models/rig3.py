"""A three-output test rig: a heated block (temperature, relative degree 1), a cart on a spring
(position, degree 2) and a link behind an elastic joint (link angle, degree 4), the cart's
position moving the link's centre of mass (the gravity torque couples them)."""

from dataclasses import dataclass
from typing import Any

from ahv_codegen.derive.model_def import LoopSpec, ModelDefinition, Output, Quantity, TrimSpec


@dataclass(frozen=True)
class Rig:
    """Heat capacity and loss, cart mass, spring and damping, link and motor inertias, joint
    stiffness, gravity torque (SI)."""

    C: float = 50.0  # J/K
    h: float = 2.0  # W/K, loss to the ambient
    T_amb: float = 0.0  # K above ambient: temperatures are measured from it
    mc: float = 2.0  # kg, cart
    k: float = 40.0  # N/m, cart spring
    bc: float = 4.0  # N s/m
    I: float = 0.05  # kg m^2, link
    J: float = 0.02  # kg m^2, motor
    K: float = 30.0  # N m/rad, joint stiffness
    mgl: float = 0.8  # N m, gravity torque of the link at 90 deg
    mgx: float = 2.0  # N m / m: what the cart's offset adds to it
    T0: float = 20.0  # K above ambient, nominal temperature
    x0: float = 0.1  # m, nominal cart position
    q0: float = 0.5  # rad, nominal link angle


def equations(m: Any, x: Any, u: Any, p: Any, c: Rig) -> dict[str, Any]:
    """Heat balance, cart on a spring, elastic joint (Spong's model) with a cart-dependent
    gravity torque."""
    h = c.h * (1 + p.d_h)
    I = c.I * (1 + p.d_I)
    gravity = (c.mgl + c.mgx * x.xc) * m.sin(x.q)
    return {"T": (u.P - h * (x.T - c.T_amb)) / c.C,
            "xc": x.xc_dot, "xc_dot": (u.F - c.k * x.xc - c.bc * x.xc_dot) / c.mc,
            "q": x.q_dot, "q_dot": (-gravity - c.K * (x.q - x.th)) / I,
            "th": x.th_dot, "th_dot": (u.tau + c.K * (x.q - x.th)) / c.J}


CONSTANTS = Rig()

MODEL = ModelDefinition(
    name="rig3", prefix="rig3", summary="the three-output rig model",
    states=(Quantity("T", "K", "block temperature above ambient"),
            Quantity("xc", "m", "cart position"), Quantity("xc_dot", "m/s", "cart velocity"),
            Quantity("q", "rad", "link angle"), Quantity("q_dot", "rad/s", "link rate"),
            Quantity("th", "rad", "motor angle"), Quantity("th_dot", "rad/s", "motor rate")),
    inputs=(Quantity("P", "W", "heater power"), Quantity("F", "N", "cart force"),
            Quantity("tau", "N m", "motor torque")),
    params=(Quantity("d_h", "-", "relative error of the heat loss"),
            Quantity("d_I", "-", "relative error of the link inertia")),
    constants=CONSTANTS, equations=equations,
    outputs=(Output("T", 1, "temperature", "t"), Output("xc", 2, "cart", "c"),
             Output("q", 4, "link", "q")),
    trim=TrimSpec(conditions=("T", "xc", "q"), unknowns=("th", "P", "F", "tau"),
                  residual=("T", "xc_dot", "q_dot", "th_dot"), guess=(0.5, 0.0, 0.0, 0.0),
                  bounds=(1.5, 200.0, 20.0, 5.0), what="hold", conditions_label="set point"),
    operating_point=(CONSTANTS.T0, CONSTANTS.x0, CONSTANTS.q0),
    loop=LoopSpec(noise_states=("T", "xc", "q"),
                  disturbance=((("xc_dot", 1.0),), (("q_dot", 1.0),)),
                  disturbance_doc="xc'' [m/s^2], q'' [rad/s^2]", lagged_input="tau"),
    noun="the rig")
