"""Cross-check the compiled C model against the independent sympy derivation.

The tolerance is RMS-scaled: for every output component, max |C - sympy| over the samples must
stay below 1e-11 times the RMS of the sympy value of that component. Pointwise relative error
would be meaningless for outputs (V', h', ...) that cancel to near zero at some samples.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import fsolve

from ahv_codegen.model import load_model
from sympy_reference import reference_dynamics, reference_jac_p, reference_lie

RTOL_RMS = 1e-11
N_SAMPLES = 600
STATE_NAMES = ("V", "h", "gamma", "alpha", "q", "eta", "eta_dot")
COMPONENTS = {
    "xdot": [f"{s}'" for s in STATE_NAMES],
    "yv": ["V", "V'", "V''"],
    "yh": ["h", "h'", "h''", "h'''"],
    "f": ["f_v", "f_h"],
    "B": ["b11", "b12", "b21", "b22"],
    # the estimator's regressor: sympy's diff of x' in p against CasADi's AD
    "jac_p": [f"d{s}'/d{p}" for s in STATE_NAMES
              for p in ("d_m", "d_S", "d_rho", "d_Iyy", "d_cbar", "d_ce")],
}


@pytest.fixture(scope="module")
def samples() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Random (X, U, P) over the flight envelope; half the etas on each thrust branch."""
    rng = np.random.default_rng(20250101)
    n, half = N_SAMPLES, N_SAMPLES // 2
    eta = np.concatenate([rng.uniform(0.05, 1.0, half), rng.uniform(1.0, 1.5, n - half)])
    X = np.column_stack([
        rng.uniform(4000.0, 5200.0, n),
        rng.uniform(28e3, 38e3, n),
        rng.uniform(-0.1, 0.1, n),
        rng.uniform(-0.1, 0.2, n),
        rng.uniform(-0.2, 0.2, n),
        eta,
        rng.uniform(-2.0, 2.0, n),
    ])
    U = np.column_stack([rng.uniform(0.05, 1.5, n), rng.uniform(-0.35, 0.35, n)])
    P = rng.uniform(-0.3, 0.3, (n, 6))
    return X, U, P


def _outputs(X: np.ndarray, U: np.ndarray, P: np.ndarray) -> tuple[dict, dict]:
    """The same outputs from the C model and the sympy reference, each as (N, k) arrays."""
    model = load_model()
    terms = model.lie(X, P)
    c = {"xdot": model.dynamics(X, U, P), "yv": terms.yv, "yh": terms.yh, "f": terms.f,
         "B": terms.B.reshape(-1, 4), "jac_p": model.jac_p(X, U, P).reshape(-1, 42)}
    ref = reference_lie(X, P)
    ref = {**ref, "B": ref["B"].reshape(-1, 4), "xdot": reference_dynamics(X, U, P),
           "jac_p": reference_jac_p(X, U, P).reshape(-1, 42)}
    return c, ref


def worst_ratio(c: np.ndarray, ref: np.ndarray) -> tuple[float, int]:
    """max |c - ref| / RMS(ref) and the sample where the max occurs (inf if RMS is 0 and c != ref)."""
    err = np.abs(c - ref)
    worst = int(np.argmax(err))
    rms = float(np.sqrt(np.mean(ref**2)))
    if rms == 0.0:
        return (0.0 if err[worst] <= 1e-300 else np.inf), worst
    return float(err[worst] / rms), worst


@pytest.mark.parametrize("group", list(COMPONENTS))
def test_c_matches_sympy(group: str, samples: tuple[np.ndarray, np.ndarray, np.ndarray]) -> None:
    X, U, P = samples
    assert np.sum(X[:, 5] < 1.0) >= 250 and np.sum(X[:, 5] >= 1.0) >= 250
    c, ref = _outputs(X, U, P)
    failures = []
    for k, name in enumerate(COMPONENTS[group]):
        ratio, i = worst_ratio(c[group][:, k], ref[group][:, k])
        if not ratio <= RTOL_RMS:
            failures.append(
                f"{group}[{k}] {name}: max|C - sympy|/RMS = {ratio:.3e} > {RTOL_RMS:.0e} at sample "
                f"{i}: C = {float(c[group][i, k])!r}, sympy = {float(ref[group][i, k])!r}, "
                f"x = {X[i].tolist()}, u = {U[i].tolist()}, p = {P[i].tolist()}")
    assert not failures, "C model disagrees with the sympy reference:\n" + "\n".join(failures)


V0, H0 = 4590.288, 33528.0


def _trim_state(alpha: float, eta: float) -> np.ndarray:
    """The level-flight cruise state (V0, h0, gamma = q = eta' = 0) as one row."""
    return np.array([[V0, H0, 0.0, alpha, 0.0, eta, 0.0]])


def test_reference_reproduces_spec_sanity_point() -> None:
    """The spec's trim and feedback-linearisation numbers follow from the reference equations."""
    p = np.zeros((1, 6))

    def residual(z: np.ndarray) -> np.ndarray:
        alpha, eta, delta_e = z
        xdot = reference_dynamics(_trim_state(alpha, eta), np.array([[eta, delta_e]]), p)[0]
        return xdot[[0, 2, 4]]

    (alpha, eta, delta_e), _, ok, msg = fsolve(residual, [0.05, 0.2, 0.0], xtol=1e-13,
                                                  full_output=True)
    assert ok == 1, msg
    terms = reference_lie(_trim_state(alpha, eta), p)
    got = {"alpha": alpha, "eta": eta, "delta_e": delta_e,
           "f_v": terms["f"][0, 0], "f_h": terms["f"][0, 1],
           "b11": terms["B"][0, 0, 0], "b12": terms["B"][0, 0, 1],
           "b21": terms["B"][0, 1, 0], "b22": terms["B"][0, 1, 1]}
    # Spec values with half a unit of their last printed digit as tolerance.
    spec = {"alpha": (0.04745, 5e-6), "eta": (0.2110, 5e-5), "delta_e": (-0.009537, 5e-7),
            "f_v": (-702.6, 0.05), "f_h": (-26.93, 0.005),
            "b11": (3325.9, 0.05), "b12": (-70.53, 0.005),
            "b21": (157.94, 0.005), "b22": (670.65, 0.005)}
    off = {k: (got[k], v) for k, (v, tol) in spec.items() if abs(got[k] - v) > tol}
    assert not off, f"reference trim point differs from the spec (got, spec): {off}"
