"""Parker et al.'s vehicle as control design sees it: the elevator only in the moment. One file.

Everything is the plant's (derive/models/parker.py) except lift and drag, which lose their
elevator terms (C_L^de, C_D^de, C_D^de2): the standard simplification of this vehicle's
control design (ideal canard ganging, negligible elevator drag). Then V has relative degree 3
(through Phi_c, the thrust) and h 4 (through delta_e, the moment), 7 = the state dimension, no
zero dynamics; the decoupling determinant vanishes only where d T / d Phi = 0 (alpha about
23.3 deg), qbar = 0 or cos gamma = 0. The loop's controller is derived from this model to fly
the plant, whose elevator lift it leaves out.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

from .parker import MODEL as PLANT, ParkerTable, vehicle_equations


def equations(m: Any, x: Any, u: Any, p: Any, t: ParkerTable) -> dict[str, Any]:
    """The plant's equations with delta_e in the moment only."""
    return vehicle_equations(m, x, u, p, t, elevator_forces=False)


MODEL = replace(PLANT, name="parker-design", prefix="parker_design",
                summary="Parker et al.'s curve-fit vehicle, control-design model",
                equations=equations,
                outputs=tuple(replace(o, degree=r) for o, r in zip(PLANT.outputs, (3, 4))))
