"""The AHV longitudinal model (spec, seed eq. 1-3 and 6) as CasADi SX.

The model is control-affine, x' = f(x, p) + G(x, p) u, and is returned in that split so the
generic Lie-derivative machinery can work on it without knowing anything about hypersonics.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from .model_table import INPUT_NAMES, PARAM_NAMES, STATE_NAMES, ModelTable


@dataclass(frozen=True)
class SymbolicModel:
    """Symbols and the control-affine split of one vehicle model."""

    x: ca.SX
    u: ca.SX
    p: ca.SX
    xdot: ca.SX  # f + G u
    f: ca.SX  # drift, (n, 1)
    G: ca.SX  # input matrix, (n, m)


def forces(x: ca.SX, u: ca.SX, p: ca.SX, t: ModelTable) -> dict[str, ca.SX]:
    """Aerodynamic forces, moment and gravity at (x, u, p)."""
    V, h, gamma, alpha, q, eta, _eta_dot = (x[i] for i in range(7))
    delta_e = u[1]
    d_m, d_S, d_rho, d_Iyy, d_cbar, d_ce = (p[i] for i in range(6))
    a = t.aero
    m = t.m0 * (1 + d_m)
    S = t.S0 * (1 + d_S)
    rho = t.rho_sl * ca.exp(-h / t.h_scale) * (1 + d_rho)
    Iyy = t.Iyy0 * (1 + d_Iyy)
    cbar = t.cbar0 * (1 + d_cbar)
    ce = t.ce0 * (1 + d_ce)
    qbar = 0.5 * rho * V**2
    CL = a.CL_alpha * alpha
    CD = a.CD_alpha2 * alpha**2 + a.CD_alpha * alpha + a.CD_0
    CT = ca.if_else(eta < 1, a.CT_low * eta, a.CT_high0 + a.CT_high1 * eta)
    CM_alpha = a.CM_alpha2 * alpha**2 + a.CM_alpha1 * alpha + a.CM_alpha0
    CM_q = (cbar / (2 * V)) * q * (a.CMq_alpha2 * alpha**2 + a.CMq_alpha1 * alpha + a.CMq_alpha0)
    CM_de = ce * (delta_e - alpha)
    return {
        "m": m,
        "Iyy": Iyy,
        "L": qbar * S * CL,
        "D": qbar * S * CD,
        "T": qbar * S * CT,
        "M": qbar * S * cbar * (CM_alpha + CM_q + CM_de),
        "g": t.mu / (t.Re + h) ** 2,
    }


def build_model(table: ModelTable) -> SymbolicModel:
    """The 7-state model with symbols x (7), u (2), p (6)."""
    x = ca.SX.sym("x", len(STATE_NAMES))
    u = ca.SX.sym("u", len(INPUT_NAMES))
    p = ca.SX.sym("p", len(PARAM_NAMES))
    V, _h, gamma, alpha, q, eta, eta_dot = (x[i] for i in range(7))
    F = forces(x, u, p, table)
    m, g = F["m"], F["g"]
    V_dot = (F["T"] * ca.cos(alpha) - F["D"]) / m - g * ca.sin(gamma)
    h_dot = V * ca.sin(gamma)
    gamma_dot = (F["L"] + F["T"] * ca.sin(alpha)) / (m * V) - g * ca.cos(gamma) / V
    alpha_dot = q - gamma_dot
    q_dot = F["M"] / F["Iyy"]
    wn, zeta = table.wn, table.zeta
    eta_ddot = -2 * zeta * wn * eta_dot - wn**2 * eta + wn**2 * u[0]
    xdot = ca.vertcat(V_dot, h_dot, gamma_dot, alpha_dot, q_dot, eta_dot, eta_ddot)
    G = ca.jacobian(xdot, u)
    f = ca.substitute(xdot, u, ca.SX.zeros(u.shape))
    return SymbolicModel(x=x, u=u, p=p, xdot=xdot, f=f, G=G)
