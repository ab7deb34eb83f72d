"""A two-link planar arm in a vertical plane: two joint torques, two joint angles of relative
degree 2, gravity held at the trim (the torques that balance the links at the pointing)."""

from dataclasses import dataclass
from typing import Any

from ahv_codegen.derive.model_def import LoopSpec, ModelDefinition, Output, Quantity, TrimSpec


@dataclass(frozen=True)
class Arm:
    """Masses, lengths, centres of mass, inertias about them, joint friction, gravity (SI)."""

    m1: float = 1.2  # kg
    m2: float = 0.8  # kg
    l1: float = 0.5  # m, length of link 1
    r1: float = 0.25  # m, joint 1 to the centre of mass of link 1
    r2: float = 0.2  # m, joint 2 to the centre of mass of link 2
    I1: float = 0.025  # kg m^2, link 1 about its centre of mass
    I2: float = 0.011  # kg m^2
    b1: float = 0.05  # N m s, joint friction
    b2: float = 0.03  # N m s
    g: float = 9.81  # m/s^2
    q10: float = 0.6  # rad, nominal shoulder angle (from the horizontal)
    q20: float = 0.4  # rad, nominal elbow angle


def equations(m: Any, x: Any, u: Any, p: Any, c: Arm) -> dict[str, Any]:
    """M(q) q'' + C(q, q') q' + b q' + G(q) = tau, solved for q'' by the 2x2 inverse."""
    m2 = c.m2 * (1 + p.d_m2)
    b1, b2 = c.b1 * (1 + p.d_b), c.b2 * (1 + p.d_b)
    c2, s2 = m.cos(x.q2), m.sin(x.q2)
    a = c.I1 + c.m1 * c.r1**2 + c.I2 + m2 * (c.l1**2 + c.r2**2)
    b = m2 * c.l1 * c.r2
    d = c.I2 + m2 * c.r2**2
    M11, M12, M22 = a + 2 * b * c2, d + b * c2, d
    h = b * s2
    # Coriolis and centrifugal terms, friction, gravity
    n1 = -h * x.q2_dot * (2 * x.q1_dot + x.q2_dot) + b1 * x.q1_dot \
        + (c.m1 * c.r1 + m2 * c.l1) * c.g * m.cos(x.q1) + m2 * c.r2 * c.g * m.cos(x.q1 + x.q2)
    n2 = h * x.q1_dot**2 + b2 * x.q2_dot + m2 * c.r2 * c.g * m.cos(x.q1 + x.q2)
    r1, r2 = u.tau1 - n1, u.tau2 - n2
    det = M11 * M22 - M12 * M12
    return {"q1": x.q1_dot, "q1_dot": (M22 * r1 - M12 * r2) / det,
            "q2": x.q2_dot, "q2_dot": (-M12 * r1 + M11 * r2) / det}


CONSTANTS = Arm()

MODEL = ModelDefinition(
    name="arm2", prefix="arm2", summary="the two-link arm model",
    states=(Quantity("q1", "rad", "shoulder angle"), Quantity("q1_dot", "rad/s", "shoulder rate"),
            Quantity("q2", "rad", "elbow angle"), Quantity("q2_dot", "rad/s", "elbow rate")),
    inputs=(Quantity("tau1", "N m", "shoulder torque"), Quantity("tau2", "N m", "elbow torque")),
    params=(Quantity("d_m2", "-", "relative error of the outer link's mass"),
            Quantity("d_b", "-", "relative error of the joint friction")),
    constants=CONSTANTS, equations=equations,
    outputs=(Output("q1", 2, "shoulder", "s"), Output("q2", 2, "elbow", "e")),
    trim=TrimSpec(conditions=("q1", "q2"), unknowns=("tau1", "tau2"),
                  residual=("q1_dot", "q2_dot"), guess=(0.0, 0.0), bounds=(20.0, 10.0),
                  what="hold", conditions_label="pose"),
    operating_point=(CONSTANTS.q10, CONSTANTS.q20),
    loop=LoopSpec(noise_states=("q1", "q2"),
                  disturbance=((("q1_dot", 1.0),), (("q2_dot", 1.0),)),
                  disturbance_doc="q1'' [rad/s^2], q2'' [rad/s^2]", lagged_input="tau2"),
    noun="the arm")
