"""The Lie terms against finite differences of simulated trajectories, independent of any formula.

RK4 integrates ahv_dynamics under smooth inputs; V''' and h'''' are taken from 10th-order central
differences of the sampled V(t) and h(t) and compared with f + B u from ahv_lie at the same
points. The state is integrated as a deviation from its start so that the samples of h (~3e4 m)
do not carry 1e-12 m rounding, which a fourth difference would amplify past any useful bound.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from ahv_codegen.model import load_model
from ahv_codegen.trim import trim

DT = 1e-3  # RK4 step, s
SPACING = 20  # samples per difference step: H = 0.02 s
HALF_WIDTH = 5  # stencil -5..5: 10th-order accurate


def fd_weights(order: int, offsets: np.ndarray) -> np.ndarray:
    """Weights w with sum w_j y(t + offsets_j H) = H^order y^(order)(t) + O(H^len)."""
    vander = np.vander(offsets, increasing=True).T
    rhs = np.zeros(len(offsets))
    rhs[order] = math.factorial(order)
    return np.linalg.solve(vander, rhs)


def integrate(x0: np.ndarray, inputs, p: np.ndarray, steps: int) -> np.ndarray:
    """RK4 of ahv_dynamics from x0 with inputs(t); returns the deviations x(t_k) - x0."""
    dynamics = load_model().function("ahv_dynamics")

    def field(dx: np.ndarray, t: float) -> np.ndarray:
        return np.asarray(dynamics(x0 + dx, inputs(t), p)).ravel()

    dx = np.zeros(7)
    out = [dx]
    for k in range(steps):
        t = k * DT
        k1 = field(dx, t)
        k2 = field(dx + DT / 2 * k1, t + DT / 2)
        k3 = field(dx + DT / 2 * k2, t + DT / 2)
        k4 = field(dx + DT * k3, t + DT)
        dx = dx + DT / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        out.append(dx)
    return np.array(out)


CASES = {
    # name: (eta offset of start and input, input amplitudes, p)
    "nominal, eta < 1": (0.0, (0.03, 0.002), np.zeros(6)),
    "uncertain, eta < 1": (0.0, (0.03, 0.002), np.array([0.1, -0.05, 0.08, -0.1, 0.05, -0.07])),
    "uncertain, eta > 1": (1.0, (0.05, 0.001), np.array([-0.2, 0.1, -0.15, 0.2, -0.1, 0.25])),
}


@pytest.mark.parametrize("case", CASES)
def test_lie_terms_match_finite_differences(case: str) -> None:
    eta_offset, (a_eta, a_de), p = CASES[case]
    point = trim(4590.288, 33528.0)
    x0 = point.state + np.array([0, 0, 0, 0, 0, eta_offset, 0])

    def inputs(t: float) -> np.ndarray:
        return np.array([point.eta + eta_offset + a_eta * np.sin(0.7 * t),
                         point.delta_e + a_de * np.sin(1.3 * t + 0.4)])

    steps = 6000
    dx = integrate(x0, inputs, p, steps)
    assert np.all(np.isfinite(dx))
    if eta_offset:
        assert np.all(x0[5] + dx[:, 5] > 1.0), "trajectory left the eta >= 1 thrust branch"
    else:
        assert np.all(x0[5] + dx[:, 5] < 1.0), "trajectory left the eta < 1 thrust branch"
    offsets = np.arange(-HALF_WIDTH, HALF_WIDTH + 1)
    H = SPACING * DT
    # skip the first 1.5 s: the engine's fast mode (wn = 20 rad/s) is excited at the start
    ks = np.arange(1500, steps - HALF_WIDTH * SPACING, 25)
    window = ks[:, None] + offsets[None, :] * SPACING
    terms = load_model().lie(x0 + dx[ks], p)
    u = np.array([inputs(k * DT) for k in ks])
    exact = terms.f + np.einsum("nij,nj->ni", terms.B, u)
    for channel, (state, order, tolerance) in enumerate(((0, 3, 1e-6), (1, 4, 1e-4))):
        fd = dx[window, state] @ fd_weights(order, offsets.astype(float)) / H**order
        err = np.abs(fd - exact[:, channel])
        rms = np.sqrt(np.mean(exact[:, channel] ** 2))
        worst = int(np.argmax(err))
        assert err[worst] <= tolerance * rms, (
            f"{case}: {'V' if state == 0 else 'h'}^({order}) from differences differs from "
            f"f + B u by {err[worst]:.3g} at t = {ks[worst] * DT:.3f} s (RMS {rms:.3g})")


def test_channel_chain_matches_finite_differences() -> None:
    """Each channel state's derivative along the trajectory is the next channel state."""
    point = trim(4590.288, 33528.0)
    p = np.zeros(6)
    dx = integrate(point.state, lambda t: point.input + np.array([0.02 * np.sin(t), 0]), p, 3000)
    offsets = np.arange(-HALF_WIDTH, HALF_WIDTH + 1)
    ks = np.arange(1500, 3000 - HALF_WIDTH * SPACING, 50)
    w1 = fd_weights(1, offsets.astype(float)) / (SPACING * DT)
    chain = np.array([np.concatenate([t.yv, t.yh]) for t in
                      (load_model().lie(point.state + dx[k], p) for k in range(len(dx)))])
    for lower, upper in ((0, 1), (1, 2), (3, 4), (4, 5), (5, 6)):
        fd = chain[ks[:, None] + offsets[None, :] * SPACING, lower] @ w1
        scale = np.sqrt(np.mean(chain[ks, upper] ** 2)) + 1e-12
        assert np.max(np.abs(fd - chain[ks, upper])) <= 1e-5 * scale, (lower, upper)
