"""The AHV model file's equations against docs/model.md, re-typed (sympy_reference's twin).

The generic sympy cross-check (test_models.py) builds its expressions from the model file's
own equations, so it cannot see a transcription error in them; this twin is typed from
docs/model.md and compared with the compiled default model's x' at random points on both thrust
branches, and its level-flight trim is the sanity point docs/model.md gives.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import fsolve

from ahv_codegen.derive.models import DEFAULT_MODEL
from ahv_codegen.compiled.model import CompiledModel
from sympy_reference import spec_state_derivative

RTOL_RMS = 1e-13
N_SAMPLES = 600


def test_model_file_equations_match_the_spec(compiled_model: CompiledModel) -> None:
    rng = np.random.default_rng(20250101)
    n, half = N_SAMPLES, N_SAMPLES // 2
    eta = np.concatenate([rng.uniform(0.05, 1.0, half), rng.uniform(1.0, 1.5, n - half)])
    X = np.column_stack([rng.uniform(4000.0, 5200.0, n), rng.uniform(28e3, 38e3, n),
                         rng.uniform(-0.1, 0.1, n), rng.uniform(-0.1, 0.2, n),
                         rng.uniform(-0.2, 0.2, n), eta, rng.uniform(-2.0, 2.0, n)])
    U = np.column_stack([rng.uniform(0.05, 1.5, n), rng.uniform(-0.35, 0.35, n)])
    P = rng.uniform(-0.3, 0.3, (n, DEFAULT_MODEL.n_params))
    c, spec = compiled_model.dynamics(X, U, P), spec_state_derivative(X, U, P)
    rms = np.sqrt(np.mean(spec**2, axis=0))
    ratio = np.max(np.abs(c - spec), axis=0) / rms
    off = {DEFAULT_MODEL.state_names[k]: float(r) for k, r in enumerate(ratio) if not r <= RTOL_RMS}
    assert not off, f"x' of the model file differs from the spec's (max error / RMS): {off}"


def test_spec_equations_give_the_spec_sanity_trim() -> None:
    """alpha = 0.04745 rad, eta = 0.2110, delta_e = -0.009537 rad at V0, h0 (the spec's
    digits), from the spec's own equations: the twin is a faithful transcription."""
    V0, h0 = 4590.288, 33528.0  # the spec's cruise point
    p = np.zeros((1, 6))

    def residual(z: np.ndarray) -> np.ndarray:
        alpha, eta, delta_e = z
        x = np.array([[V0, h0, 0.0, alpha, 0.0, eta, 0.0]])
        return spec_state_derivative(x, np.array([[eta, delta_e]]), p)[0][[0, 2, 4]]

    z, _, ok, msg = fsolve(residual, [0.05, 0.2, 0.0], xtol=1e-13, full_output=True)
    assert ok == 1, msg
    spec = np.array([0.04745, 0.2110, -0.009537])
    tolerance = np.array([5e-6, 5e-5, 5e-7])  # half a unit of the last printed digit
    assert np.all(np.abs(z - spec) <= tolerance), (z, spec)
