"""The seed's vehicle: the AHV longitudinal model (spec, seed eq. 1-3 and 6). One file.

Everything the toolchain knows of this vehicle is here: names and units, the constants table,
the equations (written once against a math namespace: CasADi for emission, sympy for the
cross-check), the tracked outputs with their relative degrees, the level-flight trim, the
envelope and the C prefix.

Constants: NASA Langley generic hypersonic vehicle (winged cone) at Mach 15, Wang & Stengel
(JGCD 23(4), 2000), Xu, Mirmirani & Ioannou (JGCD 27(5), 2004); US customary values converted
exactly with 1 ft = 0.3048 m and 1 slug = 14.593902937206364 kg.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from ..model_def import Limit, LoopSpec, ModelDefinition, Output, Quantity, TrimSpec


@dataclass(frozen=True)
class Aero:
    """Aerodynamic and propulsive coefficient fits at Mach 15 (dimensionless, alpha in rad)."""

    CL_alpha: float = 0.6203
    CD_alpha2: float = 0.6450
    CD_alpha: float = 0.0043378
    CD_0: float = 0.003772
    # Thrust coefficient: CT = CT_low * eta below eta = 1, CT_high0 + CT_high1 * eta above.
    CT_low: float = 0.02576
    CT_high0: float = 0.0224
    CT_high1: float = 0.00336
    CM_alpha2: float = -0.035
    CM_alpha1: float = 0.036617
    CM_alpha0: float = 5.3261e-6
    CMq_alpha2: float = -6.796
    CMq_alpha1: float = 0.3015
    CMq_alpha0: float = -0.2289


@dataclass(frozen=True)
class ModelTable:
    """Vehicle, atmosphere, gravity, engine and cruise-point constants (SI)."""

    m0: float = 136817.84003630967  # kg (9375 slug)
    Iyy0: float = 9490725.638319803  # kg m^2 (7e6 slug ft^2)
    S0: float = 334.72965312  # m^2 (3603 ft^2)
    cbar0: float = 24.384  # m (80 ft)
    ce0: float = 0.0292  # elevator moment coefficient (-)
    rho_sl: float = 1.2266015877758067  # kg/m^3, rho0(h) = rho_sl exp(-h / h_scale)
    h_scale: float = 7315.2  # m (24000 ft)
    mu: float = 3.936041676288e14  # m^3/s^2 (1.39e16 ft^3/s^2)
    Re: float = 6371386.8  # m (20903500 ft)
    zeta: float = 0.7  # engine damping ratio (a choice: sources give 0.7 or 0.9)
    wn: float = 20.0  # engine natural frequency, rad/s (a choice: sources give 20 or 10)
    V0: float = 4590.288  # m/s, cruise speed (15060 ft/s, Mach 15)
    h0: float = 33528.0  # m, cruise altitude (110000 ft)
    aero: Aero = field(default_factory=Aero)


TABLE = ModelTable()

STATES = (Quantity("V", "m/s", "velocity"), Quantity("h", "m", "altitude"),
          Quantity("gamma", "rad", "flight-path angle"), Quantity("alpha", "rad", "angle of attack"),
          Quantity("q", "rad/s", "pitch rate"), Quantity("eta", "-", "throttle setting"),
          Quantity("eta_dot", "1/s", "throttle rate"))
INPUTS = (Quantity("eta_c", "-", "throttle command"), Quantity("delta_e", "rad", "elevator"))
PARAMS = tuple(Quantity(n, "-", f"relative error of {what}") for n, what in (
    ("d_m", "the mass"), ("d_S", "the reference area"), ("d_rho", "the air density"),
    ("d_Iyy", "the pitch inertia"), ("d_cbar", "the mean chord"),
    ("d_ce", "the elevator coefficient")))


def forces(m: Any, x: Any, u: Any, p: Any, t: ModelTable) -> dict[str, Any]:
    """Aerodynamic forces, moment and gravity at (x, u, p)."""
    a = t.aero
    mass = t.m0 * (1 + p.d_m)
    S = t.S0 * (1 + p.d_S)
    rho = t.rho_sl * m.exp(-x.h / t.h_scale) * (1 + p.d_rho)
    Iyy = t.Iyy0 * (1 + p.d_Iyy)
    cbar = t.cbar0 * (1 + p.d_cbar)
    ce = t.ce0 * (1 + p.d_ce)
    V, alpha, q, eta = x.V, x.alpha, x.q, x.eta
    qbar = 0.5 * rho * V**2
    CL = a.CL_alpha * alpha
    CD = a.CD_alpha2 * alpha**2 + a.CD_alpha * alpha + a.CD_0
    CT = m.if_else(eta < 1, a.CT_low * eta, a.CT_high0 + a.CT_high1 * eta)
    CM_alpha = a.CM_alpha2 * alpha**2 + a.CM_alpha1 * alpha + a.CM_alpha0
    CM_q = (cbar / (2 * V)) * q * (a.CMq_alpha2 * alpha**2 + a.CMq_alpha1 * alpha + a.CMq_alpha0)
    CM_de = ce * (u.delta_e - alpha)
    return {
        "m": mass,
        "Iyy": Iyy,
        "L": qbar * S * CL,
        "D": qbar * S * CD,
        "T": qbar * S * CT,
        "M": qbar * S * cbar * (CM_alpha + CM_q + CM_de),
        "g": t.mu / (t.Re + x.h) ** 2,
    }


def flat_gamma_dot(m: Any, x: Any, F: dict[str, Any], t: ModelTable) -> Any:
    """gamma' of the seed (eq. 1): lift and thrust against gravity, no centrifugal term."""
    return (F["L"] + F["T"] * m.sin(x.alpha)) / (F["m"] * x.V) - F["g"] * m.cos(x.gamma) / x.V


def vehicle_equations(m: Any, x: Any, u: Any, p: Any, t: ModelTable, gamma_dot_law=flat_gamma_dot
                      ) -> dict[str, Any]:
    """x' of the 7 states, with the flight-path equation given by gamma_dot_law."""
    F = forces(m, x, u, p, t)
    gamma_dot = gamma_dot_law(m, x, F, t)
    return {
        "V": (F["T"] * m.cos(x.alpha) - F["D"]) / F["m"] - F["g"] * m.sin(x.gamma),
        "h": x.V * m.sin(x.gamma),
        "gamma": gamma_dot,
        "alpha": x.q - gamma_dot,
        "q": F["M"] / F["Iyy"],
        "eta": x.eta_dot,
        "eta_dot": -2 * t.zeta * t.wn * x.eta_dot - t.wn**2 * x.eta + t.wn**2 * u.eta_c,
    }


def equations(m: Any, x: Any, u: Any, p: Any, t: ModelTable) -> dict[str, Any]:
    """The seed's equations of motion (eq. 1-3 with the eq. 6 uncertainties)."""
    return vehicle_equations(m, x, u, p, t)


TRIM = TrimSpec(conditions=("V", "h"), unknowns=("alpha", "eta", "delta_e"),
                residual=("V", "gamma", "q"), tied=(("eta_c", "eta"),),
                guess=(0.05, 0.2, 0.0),
                # |alpha| beyond 0.35 rad leaves the aerodynamic fits (~20 deg); a throttle
                # beyond 2 is not an engine setting
                bounds=(0.35, 2.0, 0.35), positive=("V", "eta"), max_iter=50, step_tol=1e-13,
                what="level-flight trim", conditions_label="flight condition",
                conditions_port="vh")

ENVELOPE = (
    Limit("V", "positive", 2, "V <= 0"),
    Limit("V", "range", 4, "V outside envelope", "V_range", "envelope: V min, max [m/s]"),
    Limit("h", "range", 5, "h outside envelope", "h_range", "envelope: h min, max [m]"),
    Limit("alpha", "abs", 3, "|alpha| above limit", "alpha_max", "envelope: |alpha| limit [rad]"),
)

LOOP = LoopSpec(noise_states=("V", "h", "gamma", "alpha", "q"),
                disturbance=((("V", 1.0),), (("gamma", 1.0), ("alpha", -1.0)), (("q", 1.0),)),
                disturbance_doc="V' [m/s^2], gamma' [rad/s], q' [rad/s^2]",
                lagged_input="delta_e")

OUTPUTS = (Output("V", 3, "velocity", "v"), Output("h", 4, "altitude", "h"))

MODEL = ModelDefinition(
    name="ahv", prefix="ahv", summary="the AHV model",
    states=STATES, inputs=INPUTS, params=PARAMS, constants=TABLE, equations=equations,
    outputs=OUTPUTS, trim=TRIM, operating_point=(TABLE.V0, TABLE.h0), envelope=ENVELOPE,
    loop=LOOP, noun="the vehicle", products=(("d_S", "d_rho"),))
