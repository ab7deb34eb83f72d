"""The model table: every physical constant of the AHV, once, in SI units.

Nothing else in the project types a physical number. The derivation reads this table when it
builds the symbolic model, the runtime reads it for the cruise point, and its hash keys the
generated code, so a changed constant always means regenerated C.

Sources: NASA Langley generic hypersonic vehicle (winged cone) at Mach 15, Wang & Stengel
(JGCD 23(4), 2000), Xu, Mirmirani & Ioannou (JGCD 27(5), 2004); US customary values converted
exactly with 1 ft = 0.3048 m and 1 slug = 14.593902937206364 kg.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, field

#: Names and units of the state, input and uncertainty vectors, in the one order used everywhere.
STATE_NAMES: tuple[str, ...] = ("V", "h", "gamma", "alpha", "q", "eta", "eta_dot")
STATE_UNITS: tuple[str, ...] = ("m/s", "m", "rad", "rad", "rad/s", "-", "1/s")
INPUT_NAMES: tuple[str, ...] = ("eta_c", "delta_e")
PARAM_NAMES: tuple[str, ...] = ("d_m", "d_S", "d_rho", "d_Iyy", "d_cbar", "d_ce")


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

    def to_dict(self) -> dict:
        return asdict(self)

    def digest(self) -> str:
        """sha256 of the table's values: part of every generated file's cache key."""
        text = json.dumps(self.to_dict(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()


DEFAULT_TABLE = ModelTable()
