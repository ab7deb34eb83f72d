"""Parker et al.'s curve-fit hypersonic vehicle, the plant: every term of the rigid model. One file.

The rigid-body curve-fit model of Bolender and Doman's first-principles air-breathing vehicle
(Parker, Serrani, Yurkovich, Bolender and Doman, "Control-oriented modeling of an air-breathing
hypersonic vehicle", JGCD 30(3), 2007), as docs/model.md's section "Variant parker" transcribes
it; the flexible modes are left out (their coefficients are not public). The elevator makes lift
and drag here (C_L^de, C_D^de, C_D^de2): with them the decoupling matrix of (V, h) is singular
(V has relative degree 1 and h 2, both through delta_e alone, the thrust's Phi_c entering
neither), so this model is emitted, cross-checked and exported as a plant, never flown by the
RBF-DSC loop; parker_design.py is its control-design model. The drag is quadratic in delta_e:
the model is not control-affine, so its emitted Lie terms are taken at u = 0 (derive/terms.py).

Units. The sources give US customary values per unit span (the vehicle is two-dimensional: S in
ft^2/ft, m in slug/ft, I_yy in slug ft^2/ft, the thrust fit in lbf/ft). They are converted to SI
per metre of span with the factors below (S in m^2/m, m in kg/m, I_yy in kg m^2/m, forces in
N/m): every equation of motion is a ratio of two per-span quantities (force / mass, moment /
inertia), so the span cancels and the accelerations are those of the vehicle.

States V, h, gamma, theta (pitch, alpha = theta - gamma), Q, Phi (fuel-to-air ratio) and its
rate; inputs Phi_c (through a second-order actuator, zeta = 0.7 and w_n = 20 rad/s as for the
seed's engine) and delta_e. The six uncertain parameters are the seed's (m, S, rho0, I_yy, cbar,
c_e), each as (1 + p_i).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from ..model_def import Limit, ModelDefinition, Output, PublishedTrim, Quantity, TrimSpec

FT = 0.3048  # m per ft
SLUG = 14.5939029  # kg per slug
LBF = 4.4482216  # N per lbf
DEG = math.pi / 180  # rad per degree

#: Input limits (the trim's bounds and the envelope say the same). Phi_c: the fuel-to-air ratio
#: of the scramjet, 1 stoichiometric; the sources trim at 0.25 and keep it within [0.05, 1.2]
#: (a flame-out below, thermal choking above). delta_e: the curve fits were made for an elevator
#: within +-20 deg.
PHI_RANGE = (0.05, 1.2)
DELTA_E_MAX = 20 * DEG


@dataclass(frozen=True)
class Aero:
    """Curve-fit coefficients (alpha, delta_e in rad): lift, drag, moment (dimensionless)."""

    CL_alpha: float = 4.6773
    CL_de: float = 7.6224e-1
    CL_0: float = -1.8714e-2
    CD_alpha2: float = 5.8224
    CD_alpha: float = -4.5315e-2
    CD_de2: float = 8.1993e-1
    CD_de: float = 2.7699e-4
    CD_0: float = 1.0131e-2
    CM_alpha2: float = 6.2926
    CM_alpha: float = 2.1335
    CM_0: float = 1.8979e-1
    ce: float = -1.2897  # elevator moment coefficient, 1/rad


@dataclass(frozen=True)
class Thrust:
    """T = (b1 Phi + b2) alpha^3 + (b3 Phi + b4) alpha^2 + (b5 Phi + b6) alpha + (b7 Phi + b8),
    in N/m (the sources' lbf/ft/rad^k times LBF / FT)."""

    b1: float = -3.7693e5 * LBF / FT
    b2: float = -3.7225e4 * LBF / FT
    b3: float = 2.6814e4 * LBF / FT
    b4: float = -1.7277e4 * LBF / FT
    b5: float = 3.5542e4 * LBF / FT
    b6: float = -2.4216e3 * LBF / FT
    b7: float = 6.3785e3 * LBF / FT
    b8: float = -1.0090e2 * LBF / FT


@dataclass(frozen=True)
class ParkerTable:
    """Vehicle, atmosphere, engine and cruise-point constants (SI, per metre of span)."""

    S0: float = 17 * FT**2 / FT  # m^2/m (17 ft^2/ft)
    cbar0: float = 17 * FT  # m (17 ft)
    zT: float = 8.36 * FT  # m, thrust moment arm (8.36 ft)
    m0: float = 300 * SLUG / FT  # kg/m (300 slug/ft)
    Iyy0: float = 5e5 * SLUG * FT**2 / FT  # kg m^2/m (5e5 slug ft^2/ft)
    rho0: float = 6.7429e-5 * SLUG / FT**3  # kg/m^3 at h_ref (6.7429e-5 slug/ft^3)
    h_ref: float = 85000 * FT  # m, where rho = rho0 (85,000 ft)
    h_scale: float = 21358 * FT  # m (21,358 ft, as transcribed)
    g: float = 32.17405 * FT  # m/s^2 (32.17405 ft/s^2)
    zeta: float = 0.7  # engine damping ratio (this project's choice, as for the seed)
    wn: float = 20.0  # engine natural frequency, rad/s (the same)
    V0: float = 7702.08 * FT  # m/s, cruise speed (7,702.08 ft/s: qbar = 2,000 psf)
    h0: float = 85000 * FT  # m, cruise altitude (85,000 ft)
    aero: Aero = field(default_factory=Aero)
    thrust: Thrust = field(default_factory=Thrust)


TABLE = ParkerTable()

STATES = (Quantity("V", "m/s", "velocity"), Quantity("h", "m", "altitude"),
          Quantity("gamma", "rad", "flight-path angle"), Quantity("theta", "rad", "pitch angle"),
          Quantity("Q", "rad/s", "pitch rate"), Quantity("Phi", "-", "fuel-to-air ratio"),
          Quantity("Phi_dot", "1/s", "fuel-to-air ratio rate"))
INPUTS = (Quantity("Phi_c", "-", "fuel-to-air ratio command"),
          Quantity("delta_e", "rad", "elevator"))
PARAMS = tuple(Quantity(n, "-", f"relative error of {what}") for n, what in (
    ("d_m", "the mass"), ("d_S", "the reference area"), ("d_rho", "the air density"),
    ("d_Iyy", "the pitch inertia"), ("d_cbar", "the mean chord"),
    ("d_ce", "the elevator coefficient")))


def vehicle_equations(m: Any, x: Any, u: Any, p: Any, t: ParkerTable, elevator_forces: bool
                      ) -> dict[str, Any]:
    """x' of the 7 states; elevator_forces: delta_e in lift and drag (the plant) or only in the
    moment (the design model)."""
    a, b = t.aero, t.thrust
    mass = t.m0 * (1 + p.d_m)
    S = t.S0 * (1 + p.d_S)
    rho = t.rho0 * m.exp(-(x.h - t.h_ref) / t.h_scale) * (1 + p.d_rho)
    Iyy = t.Iyy0 * (1 + p.d_Iyy)
    cbar = t.cbar0 * (1 + p.d_cbar)
    ce = a.ce * (1 + p.d_ce)
    alpha, de, Phi = x.theta - x.gamma, u.delta_e, x.Phi
    qbar = 0.5 * rho * x.V**2
    CL = a.CL_alpha * alpha + a.CL_0
    CD = a.CD_alpha2 * alpha**2 + a.CD_alpha * alpha + a.CD_0
    if elevator_forces:
        CL = CL + a.CL_de * de
        CD = CD + a.CD_de2 * de**2 + a.CD_de * de
    L, D = qbar * S * CL, qbar * S * CD
    T = ((b.b1 * Phi + b.b2) * alpha**3 + (b.b3 * Phi + b.b4) * alpha**2
         + (b.b5 * Phi + b.b6) * alpha + (b.b7 * Phi + b.b8))
    M = t.zT * T + qbar * S * cbar * (a.CM_alpha2 * alpha**2 + a.CM_alpha * alpha + a.CM_0
                                      + ce * de)
    return {
        "V": (T * m.cos(alpha) - D) / mass - t.g * m.sin(x.gamma),
        "h": x.V * m.sin(x.gamma),
        "gamma": (L + T * m.sin(alpha)) / (mass * x.V) - t.g * m.cos(x.gamma) / x.V,
        "theta": x.Q,
        "Q": M / Iyy,
        "Phi": x.Phi_dot,
        "Phi_dot": -2 * t.zeta * t.wn * x.Phi_dot - t.wn**2 * x.Phi + t.wn**2 * u.Phi_c,
    }


def equations(m: Any, x: Any, u: Any, p: Any, t: ParkerTable) -> dict[str, Any]:
    """Parker et al.'s rigid equations, every term (the elevator in lift, drag and moment)."""
    return vehicle_equations(m, x, u, p, t, elevator_forces=True)


TRIM = TrimSpec(conditions=("V", "h"), unknowns=("theta", "Phi", "delta_e"),
                residual=("V", "gamma", "Q"), tied=(("Phi_c", "Phi"),),
                guess=(0.03, 0.25, 0.2),
                # |alpha| = |theta| beyond 10 deg leaves the range the fits were made over
                # (the thrust's d T / d Phi vanishes at 23.3 deg); Phi and delta_e: the input
                # limits above
                bounds=(10 * DEG, PHI_RANGE[1], DELTA_E_MAX), positive=("V", "Phi"),
                max_iter=50, step_tol=1e-13, what="level-flight trim",
                conditions_label="flight condition", conditions_port="vh")

#: The limits a closed-loop flight of this vehicle stops at (for the design model's loop): V
#: above 0 and within, h within the ranges a scenario gives at run time, and |theta| within the
#: angle of attack the fits are used over (near level flight theta is alpha).
ENVELOPE = (
    Limit("V", "positive", 2, "V <= 0"),
    Limit("V", "range", 4, "V outside envelope", "V_range", "envelope: V min, max [m/s]"),
    Limit("h", "range", 5, "h outside envelope", "h_range", "envelope: h min, max [m]"),
    Limit("theta", "abs", 3, "|theta| above limit", "theta_max", "envelope: |theta| limit [rad]"),
)

#: The transcriptions' trim (Parker et al.'s, probably of the model with its flexible modes),
#: which the rigid equations above do not balance: V' = +0.348 ft/s^2, gamma' = -3.69e-4 rad/s,
#: Q' = +0.0193 rad/s^2 there (tests/test_parker.py).
TRANSCRIBED = PublishedTrim(
    label="the transcribed trim (as the sources print it)",
    values=(("V", TABLE.V0), ("h", TABLE.h0), ("theta", 1.5153 * DEG), ("Phi", 0.2514),
            ("delta_e", 11.4635 * DEG)))

OUTPUTS = (Output("V", 1, "velocity", "v"), Output("h", 2, "altitude", "h"))

MODEL = ModelDefinition(
    name="parker", prefix="parker", summary="Parker et al.'s curve-fit hypersonic vehicle",
    states=STATES, inputs=INPUTS, params=PARAMS, constants=TABLE, equations=equations,
    outputs=OUTPUTS, trim=TRIM, operating_point=(TABLE.V0, TABLE.h0), envelope=ENVELOPE,
    noun="the vehicle", products=(("d_S", "d_rho"),), published_trims=(TRANSCRIBED,))
