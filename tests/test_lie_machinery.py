"""The generic Lie machinery on its own: an output whose input appears two orders early, and a
hand-built SX model (every model's declared degrees are verified in test_models.py)."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from ahv_codegen.derive.symbolic import build_model
from ahv_codegen.derive.lie import RelativeDegreeError, lie_tower
from ahv_codegen.derive.models import DEFAULT_MODEL


@pytest.fixture(scope="module")
def ahv():
    return build_model(DEFAULT_MODEL)


def test_pitch_rate_is_rejected_as_an_output_of_degree_three(ahv) -> None:
    q = ahv.x[DEFAULT_MODEL.state_index("q")]
    with pytest.raises(RelativeDegreeError, match=r"'q' has relative degree 1, not 3"):
        lie_tower("q", q, ahv.x, ahv.f, ahv.G, 3)


def test_a_second_model_reuses_the_machinery() -> None:
    """A pendulum on a cart-free pivot, x = (theta, omega), u = torque: y = theta has degree 2."""
    x = ca.SX.sym("x", 2)
    f = ca.vertcat(x[1], -9.81 * ca.sin(x[0]) - 0.1 * x[1])
    G = ca.vertcat(0, 2.0)
    tower = lie_tower("theta", x[0], x, f, G, 2)
    value = ca.Function("t", [x], [tower.drift_term, tower.input_row])
    drift, row = value(ca.DM([0.3, -0.2]))
    assert float(drift) == pytest.approx(-9.81 * np.sin(0.3) + 0.02)
    assert float(row) == pytest.approx(2.0)
    with pytest.raises(RelativeDegreeError, match="relative degree 2, not 3"):
        lie_tower("theta", x[0], x, f, G, 3)
