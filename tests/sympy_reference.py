"""Independent sympy derivation of the AHV model in the project's model spec (shared/model-spec.md).

Nothing here is imported from the project (``ahv_codegen`` / ``derive``): the constants and
equations are re-typed from the spec so that a cross-check against the compiled C also checks
the project's transcription of them. The thrust coefficient has two smooth branches
(eta < 1 and eta >= 1); each is derived separately and the branch is chosen per sample point,
because differentiating a sympy Piecewise four times is slow and brings nothing.
"""

from __future__ import annotations

import functools
from collections.abc import Callable

import numpy as np
import sympy as sp

# State, input and parameter symbols, in the spec's order.
V, h, gamma, alpha, q, eta, eta_dot = STATE = sp.symbols("V h gamma alpha q eta eta_dot")
eta_c, delta_e = INPUT = sp.symbols("eta_c delta_e")
d_m, d_S, d_rho, d_Iyy, d_cbar, d_ce = PARAM = sp.symbols("d_m d_S d_rho d_Iyy d_cbar d_ce")

# Constants (SI), transcribed from the spec's table.
M0 = 136817.84003630967  # kg
IYY0 = 9490725.638319803  # kg m^2
S0 = 334.72965312  # m^2
CBAR0 = 24.384  # m
CE0 = 0.0292
RHO_SEA = 1.2266015877758067  # kg/m^3
H_SCALE = 7315.2  # m
MU = 3.936041676288e14  # m^3/s^2
RE = 6371386.8  # m
ZETA = 0.7
WN = 20.0  # rad/s

Branch = str  # "low" (eta < 1) or "high" (eta >= 1)
BRANCHES: tuple[Branch, ...] = ("low", "high")


def thrust_coefficient(branch: Branch) -> sp.Expr:
    """One smooth branch of CT(eta); the two meet at eta = 1."""
    return 0.02576 * eta if branch == "low" else 0.0224 + 0.00336 * eta


def state_derivative(branch: Branch) -> sp.Matrix:
    """x' = f(x, p) + G(x, p) u (seed eq. 1-3 with the eq. 6 uncertainties), one CT branch."""
    m = M0 * (1 + d_m)
    S = S0 * (1 + d_S)
    rho = RHO_SEA * sp.exp(-h / H_SCALE) * (1 + d_rho)
    Iyy = IYY0 * (1 + d_Iyy)
    cbar = CBAR0 * (1 + d_cbar)
    ce = CE0 * (1 + d_ce)

    qbar = rho * V**2 / 2
    g = MU / (RE + h) ** 2
    CL = 0.6203 * alpha
    CD = 0.6450 * alpha**2 + 0.0043378 * alpha + 0.003772
    CT = thrust_coefficient(branch)
    CM = (-0.035 * alpha**2 + 0.036617 * alpha + 5.3261e-6
          + cbar / (2 * V) * q * (-6.796 * alpha**2 + 0.3015 * alpha - 0.2289)
          + ce * (delta_e - alpha))
    L, D, T = qbar * S * CL, qbar * S * CD, qbar * S * CT
    M = qbar * S * cbar * CM

    gamma_dot = (L + T * sp.sin(alpha)) / (m * V) - g * sp.cos(gamma) / V
    return sp.Matrix([
        (T * sp.cos(alpha) - D) / m - g * sp.sin(gamma),
        V * sp.sin(gamma),
        gamma_dot,
        q - gamma_dot,
        M / Iyy,
        eta_dot,
        -2 * ZETA * WN * eta_dot - WN**2 * eta + WN**2 * eta_c,
    ])


def lie_derivative(y: sp.Expr, field: sp.Matrix) -> sp.Expr:
    """L_field y = grad(y) . field, differentiating only in the states y depends on."""
    return sp.Add(*(sp.diff(y, x) * fx for x, fx in zip(STATE, field) if y.has(x)))


def lie_terms(branch: Branch) -> list[sp.Expr]:
    """(V, V', V'', h, h', h'', h''', f_v, f_h, b11, b12, b21, b22) for one CT branch.

    No simplify: it costs far more than the expression swell it would remove, and the
    lambdified code is shortened by common-subexpression elimination instead.
    """
    xdot = state_derivative(branch)
    drift = xdot.subs({u: 0 for u in INPUT})
    G = xdot.jacobian(INPUT)
    yv, yh = [V], [h]
    for _ in range(3):
        yv.append(lie_derivative(yv[-1], drift))
        yh.append(lie_derivative(yh[-1], drift))
    yh.append(lie_derivative(yh[-1], drift))
    b_v = [lie_derivative(yv[2], G[:, j]) for j in range(2)]
    b_h = [lie_derivative(yh[3], G[:, j]) for j in range(2)]
    return [*yv[:3], *yh[:4], yv[3], yh[4], *b_v, *b_h]


@functools.lru_cache(maxsize=None)
def _compiled(kind: str, branch: Branch) -> Callable[..., list]:
    """Vectorised numpy function of (x, [u,] p) for 'dynamics' or 'lie'; derived once."""
    if kind == "dynamics":
        exprs, args = list(state_derivative(branch)), [*STATE, *INPUT, *PARAM]
    elif kind == "jac_p":  # row-major: d xdot_i / d p_j at i * 6 + j
        exprs = list(state_derivative(branch).jacobian(sp.Matrix(PARAM)))
        args = [*STATE, *INPUT, *PARAM]
    else:
        exprs, args = lie_terms(branch), [*STATE, *PARAM]
    return sp.lambdify(args, exprs, modules="numpy", cse=True)


def _evaluate(kind: str, columns: np.ndarray) -> np.ndarray:
    """Evaluate both CT branches on all rows and keep, per row, the one its eta selects."""
    n = columns.shape[0]
    low_thrust = columns[:, STATE.index(eta)] < 1.0
    out = {}
    for branch in BRANCHES:
        values = _compiled(kind, branch)(*columns.T)
        out[branch] = np.stack([np.broadcast_to(np.asarray(v, dtype=float), (n,)) for v in values],
                               axis=1)
    return np.where(low_thrust[:, None], out["low"], out["high"])


def reference_dynamics(X: np.ndarray, U: np.ndarray, P: np.ndarray) -> np.ndarray:
    """x' (N, 7) at states X (N, 7), inputs U (N, 2), uncertainties P (N, 6)."""
    return _evaluate("dynamics", np.hstack([np.atleast_2d(X), np.atleast_2d(U),
                                            np.atleast_2d(P)]))


def reference_jac_p(X: np.ndarray, U: np.ndarray, P: np.ndarray) -> np.ndarray:
    """d x' / d p (N, 7, 6) at states X (N, 7), inputs U (N, 2), uncertainties P (N, 6)."""
    columns = np.hstack([np.atleast_2d(X), np.atleast_2d(U), np.atleast_2d(P)])
    return _evaluate("jac_p", columns).reshape(-1, 7, 6)


def reference_lie(X: np.ndarray, P: np.ndarray) -> dict[str, np.ndarray]:
    """Channel states and feedback-linearisation terms at states X (N, 7), P (N, 6).

    Returns yv (N, 3) = (V, V', V''), yh (N, 4) = (h, h', h'', h'''), f (N, 2) = (f_v, f_h)
    and B (N, 2, 2) = [[b11, b12], [b21, b22]].
    """
    values = _evaluate("lie", np.hstack([np.atleast_2d(X), np.atleast_2d(P)]))
    return {"yv": values[:, 0:3], "yh": values[:, 3:7], "f": values[:, 7:9],
            "B": values[:, 9:13].reshape(-1, 2, 2)}
