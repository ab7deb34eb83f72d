"""The seed's vehicle over a curved earth: the Wang-Stengel flight-path equation. One file.

Everything is the seed's model (derive/models/ahv.py) except gamma', which gains the
centrifugal term of flight around a sphere, r = Re + h:

    gamma' = (L + T sin alpha) / (m V) - (mu - V^2 r) cos gamma / (V r^2)

(alpha' = q - gamma' follows it). At Mach 15 the term V^2 / r is about 3.3 m/s^2, a third of g:
the level-flight trim needs less lift, and the Lie terms differ from the flat model's.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

from .ahv import MODEL as FLAT, ModelTable, vehicle_equations


def curved_gamma_dot(m: Any, x: Any, F: dict[str, Any], t: ModelTable) -> Any:
    """Wang & Stengel (2000): gravity less the centrifugal acceleration V^2 / r."""
    r = t.Re + x.h
    return ((F["L"] + F["T"] * m.sin(x.alpha)) / (F["m"] * x.V)
            - (t.mu - x.V**2 * r) * m.cos(x.gamma) / (x.V * r**2))


def equations(m: Any, x: Any, u: Any, p: Any, t: ModelTable) -> dict[str, Any]:
    return vehicle_equations(m, x, u, p, t, gamma_dot_law=curved_gamma_dot)


MODEL = replace(FLAT, name="curved", prefix="ahv_curved",
                summary="the curved-earth AHV model",
                equations=equations)
