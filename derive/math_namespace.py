"""The math namespaces a model's equations are written against: CasADi SX, or sympy.

An equations function calls `m.exp`, `m.sin`, `m.if_else(cond, a, b)` and so on on its first
argument and never imports an algebra itself, so one function text builds both the SX the
toolchain emits and the sympy expression the cross-check differentiates independently.

sympy's `if_else` does not build a Piecewise (four derivatives of one swell badly): the
namespace takes the branch of each `if_else` from a tuple of choices, in call order, and
records the conditions it met; `sympy_branches` enumerates every combination, so a cross-check
derives each smooth branch once and picks, per sample point, the one its conditions select.
"""

from __future__ import annotations

import itertools
from types import SimpleNamespace
from typing import Any

import casadi as ca

def casadi_namespace() -> SimpleNamespace:
    """The SX math an equations function builds the emitted model with."""
    return SimpleNamespace(exp=ca.exp, log=ca.log, sqrt=ca.sqrt, sin=ca.sin, cos=ca.cos,
                           tan=ca.tan, atan=ca.atan, atan2=ca.atan2, tanh=ca.tanh, fabs=ca.fabs,
                           fmin=ca.fmin, fmax=ca.fmax, if_else=ca.if_else, pi=ca.pi)


class SympyNamespace(SimpleNamespace):
    """sympy's math, with if_else resolved by `choices` (True: the first branch)."""

    def __init__(self, choices: tuple[bool, ...] = ()) -> None:
        import sympy as sp  # a test-time dependency: never imported on the emission path

        super().__init__(exp=sp.exp, log=sp.log, sqrt=sp.sqrt, sin=sp.sin, cos=sp.cos,
                         tan=sp.tan, atan=sp.atan, atan2=sp.atan2, tanh=sp.tanh, fabs=sp.Abs,
                         fmin=sp.Min, fmax=sp.Max, pi=sp.pi)
        self.choices = choices
        self.conditions: list[Any] = []

    def if_else(self, condition: Any, when_true: Any, when_false: Any) -> Any:
        k = len(self.conditions)
        self.conditions.append(condition)
        take = self.choices[k] if k < len(self.choices) else True
        return when_true if take else when_false


def sympy_branches(build: Any) -> list[tuple[tuple[bool, ...], list[Any], Any]]:
    """Every smooth branch of build(namespace): (choices, conditions met, build's result).

    build is called once with the first branches everywhere to count the if_else calls, then
    once per combination of them (2^k calls for k conditions).
    """
    probe = SympyNamespace()
    build(probe)
    out = []
    for choices in itertools.product((True, False), repeat=len(probe.conditions)):
        ns = SympyNamespace(choices)
        result = build(ns)
        out.append((choices, list(ns.conditions), result))
    return out
