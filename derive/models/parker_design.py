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

from ..model_def import LoopSpec
from .parker import MODEL as PLANT, ParkerTable, vehicle_equations


def equations(m: Any, x: Any, u: Any, p: Any, t: ParkerTable) -> dict[str, Any]:
    """The plant's equations with delta_e in the moment only."""
    return vehicle_equations(m, x, u, p, t, elevator_forces=False)


#: The closed loop's measurements and disturbances are the seed vehicle's (noise on the five
#: rigid states, additive terms on V', gamma', Q'); the elevator is the lagged input.
LOOP = LoopSpec(noise_states=("V", "h", "gamma", "theta", "Q"),
                disturbance=((("V", 1.0),), (("gamma", 1.0),), (("Q", 1.0),)),
                disturbance_doc="V' [m/s^2], gamma' [rad/s], Q' [rad/s^2]",
                lagged_input="delta_e")

MODEL = replace(PLANT, name="parker-design", prefix="parker_design", loop=LOOP,
                summary="Parker et al.'s curve-fit vehicle, control-design model",
                equations=equations,
                outputs=tuple(replace(o, degree=r) for o, r in zip(PLANT.outputs, (3, 4))))
