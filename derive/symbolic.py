"""A model definition's equations as CasADi SX, in the control-affine split.

x' = f(x, p) + G(x, p) u: the generic Lie-derivative machinery works on (f, G) and knows
nothing of the model behind them. A model whose x' is not affine in u (Parker's plant: drag
quadratic in the elevator) has f = x' at u = 0 and G = d x' / d u depending on u; its relative
degrees are still verified structurally with that G, and its emitted input rows are taken at
u = 0 (derive/terms.py).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from .math_namespace import casadi_namespace
from .model_def import ModelDefinition, state_derivative


@dataclass(frozen=True)
class SymbolicModel:
    """Symbols and the control-affine split of one model."""

    definition: ModelDefinition
    x: ca.SX
    u: ca.SX
    p: ca.SX
    xdot: ca.SX  # f + G u
    f: ca.SX  # drift, (n, 1)
    G: ca.SX  # input matrix, (n, m); depends on u when the model is not control-affine

    @property
    def affine(self) -> bool:
        """x' = f + G u exactly (G does not depend on u)."""
        return not ca.depends_on(self.G, self.u)


def build_model(model: ModelDefinition) -> SymbolicModel:
    """Symbols x, u, p sized by the definition, and its equations over them."""
    x = ca.SX.sym("x", model.n_states)
    u = ca.SX.sym("u", model.n_inputs)
    p = ca.SX.sym("p", model.n_params)
    xdot = ca.vertcat(*state_derivative(model, casadi_namespace(), x, u, p))
    G = ca.jacobian(xdot, u)
    f = ca.substitute(xdot, u, ca.SX.zeros(u.shape))
    return SymbolicModel(definition=model, x=x, u=u, p=p, xdot=xdot, f=f, G=G)
