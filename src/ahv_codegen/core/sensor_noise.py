"""The sensor noise of the closed loop, in Python: the definition the rollout driver's C follows.

Counter-based, so step k's samples depend on the seed and k alone (the same in one call or in
chunks, in C and here): with n noisy channels and s = n rounded up to even, uniform j of step k
is SplitMix64's output mix(key + (s k + j + 1) G) with key = mix(seed + G); pairs of uniforms
go through Box-Muller.
"""

from __future__ import annotations

import math

_MASK = (1 << 64) - 1
_GOLDEN = 0x9E3779B97F4A7C15
_TWO_PI = 6.283185307179586
_ULP = 2.0 ** -53


def mix(z: int) -> int:
    """SplitMix64's output function (a bijection of 64-bit words)."""
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & _MASK
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & _MASK
    return z ^ (z >> 31)


def noise_key(seed: int) -> int:
    return mix((seed + _GOLDEN) & _MASK)


def standard_normals(key: int, k: int, n: int) -> list[float]:
    """The n standard normal samples of step k (n: the model's noisy channels)."""
    out: list[float] = []
    base = (n + n % 2) * k
    for i in range((n + 1) // 2):
        b1 = mix((key + (base + 2 * i + 1) * _GOLDEN) & _MASK)
        b2 = mix((key + (base + 2 * i + 2) * _GOLDEN) & _MASK)
        u1 = ((b1 >> 11) + 1) * _ULP  # in (0, 1]
        u2 = (b2 >> 11) * _ULP
        r = math.sqrt(-2 * math.log(u1))
        a = _TWO_PI * u2
        out += [r * math.cos(a), r * math.sin(a)]
    return out[:n]
