"""A model definition's equations as CasADi SX, in the control-affine split.

x' = f(x, p) + G(x, p) u: the generic Lie-derivative machinery works on (f, G) and knows
nothing of the model behind them.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from .math_namespace import casadi_namespace
from .model_def import ModelDefinition, ModelDefinitionError, state_derivative


@dataclass(frozen=True)
class SymbolicModel:
    """Symbols and the control-affine split of one model."""

    definition: ModelDefinition
    x: ca.SX
    u: ca.SX
    p: ca.SX
    xdot: ca.SX  # f + G u
    f: ca.SX  # drift, (n, 1)
    G: ca.SX  # input matrix, (n, m)


def build_model(model: ModelDefinition) -> SymbolicModel:
    """Symbols x, u, p sized by the definition, and its equations over them."""
    x = ca.SX.sym("x", model.n_states)
    u = ca.SX.sym("u", model.n_inputs)
    p = ca.SX.sym("p", model.n_params)
    xdot = ca.vertcat(*state_derivative(model, casadi_namespace(), x, u, p))
    G = ca.jacobian(xdot, u)
    f = ca.substitute(xdot, u, ca.SX.zeros(u.shape))
    if ca.depends_on(G, u):
        raise ModelDefinitionError(f"model {model.name!r} is not control-affine: "
                                   "G(x, p) = d x' / d u depends on u")
    return SymbolicModel(definition=model, x=x, u=u, p=p, xdot=xdot, f=f, G=G)
