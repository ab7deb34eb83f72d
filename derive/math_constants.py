"""Constants of the closed loop's own exp, sin and cos (templates/fast_math.c.j2).

Why not libm alone: in the compiled loop, libm's scalar exp, sin and cos were about half of a
step's time. The RBF features (~70 exponentials a step) use a branch-free exp the compiler
vectorises: x = k ln2 + r with k = round(x / ln2), e^r by its Taylor polynomial, 2^k by exponent
bits. sin and cos of the small angles the model sees (|x| <= pi/4) are Taylor polynomials
inlined into the step; larger or non-finite arguments still go to libm. Every constant is
computed here with the standard library's exact arithmetic (decimal, fractions) and printed as
a C99 hex float, so it is exact by construction and the generated text is deterministic.
"""

from __future__ import annotations

from dataclasses import dataclass
from decimal import Context, Decimal
from fractions import Fraction
from math import factorial

#: Degree of the Taylor polynomial of e^r on |r| <= ln2 / 2: the remainder
#: (ln2 / 2)^14 / 14! ~ 4e-18 is below 2^-56 of e^r.
EXP_DEGREE = 13
#: Coefficients of e^r's polynomial (from the constant one) that Estrin's evaluation leaves to
#: Horner's rule, so that it stays within 1 ulp (see estrin_with_head).
EXP_HORNER_HEAD = 3
#: Significant bits of ln2_hi: k ln2_hi is exact for |k| < 2^21, far beyond the |k| <= 1076
#: of the clamped range, so x - k ln2_hi loses nothing.
LN2_HI_BITS = 32
#: Highest odd power of sin's and even power of cos's Taylor polynomials on |x| <= pi/4:
#: the remainders (pi/4)^19 / 19! and (pi/4)^18 / 18! are below 2^-60.
SIN_DEGREE, COS_DEGREE = 17, 16
#: pi to 60 digits
PI = "3.14159265358979323846264338327950288419716939937510582097494"


@dataclass(frozen=True)
class MathConstants:
    """C99 hex-float literals: 1/ln2, ln2 = hi + lo, the Taylor coefficients of e^x (1/j!,
    j = 0..), of sin from x^3 on and of cos from x^4 on, and the largest double <= pi/4 (the end
    of the polynomials' range)."""

    inv_ln2: str
    ln2_hi: str
    ln2_lo: str
    exp_taylor: tuple[str, ...]
    sin_taylor: tuple[str, ...]
    cos_taylor: tuple[str, ...]
    pi_4: str
    exp_estrin: tuple[tuple[str, str, str, str], ...]  # e^r's polynomial by Estrin (see estrin)
    exp_estrin_result: str


def _taylor(power: int) -> Fraction:
    """The coefficient of x^power in sin (odd powers) or cos (even powers)."""
    return Fraction((-1) ** (power // 2), factorial(power))


def estrin(coefficients: tuple[str, ...], x: str = "r") -> tuple[tuple[tuple[str, str, str, str], ...], str]:
    """The polynomial sum c_j x^j by Estrin's scheme: pairs c_2i + c_2i+1 x, then pairs of those
    with x^2, x^4, ...: a chain of about log2(degree) fused multiply-adds where Horner's is as
    long as the degree (the scalar step waits on this exp; the features' many exps are
    throughput-bound and keep Horner's). Steps (t, a, b, c): t = fma(a, b, c), or t = a * b
    when c is empty; operands are earlier targets, x or the coefficients' literals. Also the
    name of the result."""
    steps, terms, power, level = [], list(coefficients), x, 0
    while len(terms) > 1:
        paired = []
        for i in range(0, len(terms), 2):
            if i + 1 < len(terms):
                steps.append((f"e{level}_{i // 2}", terms[i + 1], power, terms[i]))
                paired.append(f"e{level}_{i // 2}")
            else:
                paired.append(terms[i])
        if len(paired) > 1:
            steps.append((f"{x}{2 ** (level + 1)}", power, power, ""))
            power = f"{x}{2 ** (level + 1)}"
        terms, level = paired, level + 1
    return tuple(steps), terms[0]


def estrin_with_head(coefficients: tuple[str, ...], head: int,
                     x: str = "r") -> tuple[tuple[tuple[str, str, str, str], ...], str]:
    """As estrin, but the lowest `head` coefficients by Horner's rule after the rest: the last
    operations then each add a term at least |x| times the ones before, so the rounding errors
    of the shorter chain shrink before the result (Estrin's scheme alone rounds near the
    result's magnitude several times and loses up to 2 ulp of e^x)."""
    steps, value = estrin(coefficients[head:], x)
    steps = list(steps)
    for j in range(head - 1, -1, -1):
        steps.append((f"h{j}", value, x, coefficients[j]))
        value = f"h{j}"
    return tuple(steps), value


def math_constants() -> MathConstants:
    ln2 = Fraction(Decimal(2).ln(Context(prec=80)))  # 80 digits, ~2^-266
    hi = Fraction(int(ln2 * 2**LN2_HI_BITS), 2**LN2_HI_BITS)  # 1/2 < ln2 < 1: 32 bits
    quarter_pi = Fraction(Decimal(PI)) / 4
    pi_4 = float(quarter_pi)
    if Fraction(pi_4) > quarter_pi:  # round down: every double the polynomials take is <= pi/4
        pi_4 -= 2.0**-53
    exp_taylor = tuple(float(Fraction(1, factorial(j))).hex() for j in range(EXP_DEGREE + 1))
    exp_estrin, exp_estrin_result = estrin_with_head(exp_taylor, EXP_HORNER_HEAD)
    return MathConstants(
        inv_ln2=float(1 / ln2).hex(), ln2_hi=float(hi).hex(), ln2_lo=float(ln2 - hi).hex(),
        exp_taylor=exp_taylor, exp_estrin=exp_estrin, exp_estrin_result=exp_estrin_result,
        sin_taylor=tuple(float(_taylor(j)).hex() for j in range(3, SIN_DEGREE + 1, 2)),
        cos_taylor=tuple(float(_taylor(j)).hex() for j in range(4, COS_DEGREE + 1, 2)),
        pi_4=pi_4.hex())
