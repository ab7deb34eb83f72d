"""Lie derivatives of an output along a control-affine vector field, for any SX model.

Nothing here knows the vehicle: give it a drift f, an input matrix G, the state x and an
output y, and it returns L_f^k y for k = 0..r and the input row L_G L_f^(r-1) y. The relative
degree is verified, not assumed: every L_G L_f^k y for k < r-1 must be identically zero, and the
check is structural (CasADi's sparsity of the exact derivative), so a nonzero entry can never be
lost to rounding.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from ..core.errors import InputError


class RelativeDegreeError(InputError):
    """The output does not have the relative degree the caller asked for."""


@dataclass(frozen=True)
class LieTower:
    """L_f^k y for k = 0..r (r + 1 entries) and the input row L_G L_f^(r-1) y (1 x m)."""

    name: str
    relative_degree: int
    derivatives: tuple[ca.SX, ...]
    input_row: ca.SX

    @property
    def channel_states(self) -> ca.SX:
        """(y, y', ..., y^(r-1)): the strict-feedback channel states."""
        return ca.vertcat(*self.derivatives[:-1])

    @property
    def drift_term(self) -> ca.SX:
        """L_f^r y: the part of y^(r) that does not multiply the input."""
        return self.derivatives[-1]


def lie_derivative(expr: ca.SX, x: ca.SX, field: ca.SX) -> ca.SX:
    """L_field expr = (d expr / d x) field, with common subexpressions eliminated."""
    return ca.cse(ca.mtimes(ca.jacobian(expr, x), field))


def is_identically_zero(expr: ca.SX) -> bool:
    """True when every entry of expr is a structural or constant zero."""
    return all(expr.nz[k].is_zero() for k in range(expr.nnz()))


def lie_tower(name: str, y: ca.SX, x: ca.SX, f: ca.SX, G: ca.SX, relative_degree: int) -> LieTower:
    """Differentiate the scalar output y along f until the input appears, at relative_degree.

    Raises RelativeDegreeError, naming the order, when the input appears earlier or not at all.
    """
    if y.numel() != 1:
        raise ValueError(f"output {name!r} must be scalar, got shape {y.shape}")
    if relative_degree < 1:
        raise ValueError(f"relative degree of {name!r} must be at least 1, got {relative_degree}")
    derivatives = [y]
    for k in range(relative_degree):
        row = lie_derivative(derivatives[-1], x, G)
        appears = not is_identically_zero(row)
        if appears and k < relative_degree - 1:
            raise RelativeDegreeError(
                f"output {name!r} has relative degree {k + 1}, not {relative_degree}: "
                f"L_G L_f^{k} {name} is not identically zero"
            )
        if not appears and k == relative_degree - 1:
            raise RelativeDegreeError(
                f"output {name!r} has relative degree above {relative_degree}: "
                f"L_G L_f^{k} {name} is identically zero"
            )
        derivatives.append(lie_derivative(derivatives[-1], x, f))
    return LieTower(name=name, relative_degree=relative_degree, derivatives=tuple(derivatives),
                    input_row=row)
