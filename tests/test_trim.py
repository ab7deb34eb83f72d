"""Trim at the cruise point reproduces the spec's sanity point; impossible trims are errors."""

from __future__ import annotations

import numpy as np
import pytest

from ahv_codegen.compiled.model import CompiledModel
from ahv_codegen.sim.trim import TrimError, TrimPoint, trim


def residual_rows(model: CompiledModel) -> list[int]:
    """The states whose derivatives vanish at a trim."""
    return [model.definition.state_index(n) for n in model.definition.trim.residual]


def test_cruise_trim_matches_the_spec_sanity_point(cruise: TrimPoint,
                                                   compiled_model: CompiledModel) -> None:
    point, model = cruise, compiled_model
    # spec: alpha = 0.04745 rad, eta = 0.2110, delta_e = -0.009537 rad (to the digits given)
    assert abs(point.alpha - 0.04745) <= 0.5e-5
    assert abs(point.eta - 0.2110) <= 0.5e-4
    assert abs(point.delta_e - -0.009537) <= 0.5e-6
    np.testing.assert_allclose(model.dynamics(point.state, point.input)[residual_rows(model)], 0,
                               atol=1e-12)
    terms = model.lie(point.state)
    assert abs(terms.f[0] - -702.6) <= 0.05 and abs(terms.f[1] - -26.93) <= 0.005
    np.testing.assert_allclose(terms.B, [[3325.9, -70.53], [157.94, 670.65]], atol=0.05, rtol=0)


@pytest.mark.parametrize("V, h, message", [
    (100.0, 33528.0, "no trim at V = 100 m/s"),
    (2000.0, 33528.0, "within the model's validity: eta"),
    (-5.0, 33528.0, "V must be finite and positive"),
    (float("nan"), 33528.0, "must be finite"),
])
def test_trim_far_outside_the_envelope_is_a_clear_error(V: float, h: float, message: str) -> None:
    with pytest.raises(TrimError, match=message):
        trim(V, h)


def test_trim_under_uncertainty_is_a_trim_of_the_true_model(compiled_model: CompiledModel) -> None:
    p = np.array([0.1, -0.1, 0.1, 0.0, 0.0, 0.1])
    point = trim(4700.0, 34000.0, p=p)
    residual = compiled_model.dynamics(point.state, point.input, p)[residual_rows(compiled_model)]
    np.testing.assert_allclose(residual, 0, atol=1e-12)
