"""SI unit strings of the model's tables ("m/s^2", "m/s^4/rad", "1/s") as FMI base units.

FMI tools convert and check units through <UnitDefinitions>: each unit a variable names must be
defined there with its exponents of the SI base units, so they are parsed, not typed.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

#: Base units FMI 2 and 3 know, in the order of their <BaseUnit> attributes.
BASE_UNITS: tuple[str, ...] = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")
#: How the model tables write "dimensionless".
DIMENSIONLESS = "-"

_FACTOR = re.compile(r"^([A-Za-z]+|1)(?:\^(-?\d+))?$")


@dataclass(frozen=True)
class Unit:
    """A unit's name as the tables write it and its base-unit exponents (non-zero ones only)."""

    name: str
    exponents: tuple[tuple[str, int], ...]


def parse_unit(name: str) -> Unit:
    """"m/s^4/rad" -> m^1 s^-4 rad^-1: the first factor is the numerator, each "/" divides."""
    exponents = dict.fromkeys(BASE_UNITS, 0)
    for i, factor in enumerate(name.split("/")):
        match = _FACTOR.match(factor.strip())
        if not match:
            raise ValueError(f"unit {name!r}: cannot read the factor {factor!r}")
        base, power = match.group(1), int(match.group(2) or 1)
        if base == "1":
            if i != 0 or match.group(2):
                raise ValueError(f"unit {name!r}: 1 only as a numerator")
            continue
        if base not in exponents:
            raise ValueError(f"unit {name!r}: {base!r} is not an SI base unit")
        exponents[base] += power if i == 0 else -power
    return Unit(name, tuple((b, e) for b, e in exponents.items() if e))


def unit_definitions(names: list[str | None]) -> list[Unit]:
    """The distinct units among names, in first-use order (None and "-" need no definition)."""
    seen: dict[str, Unit] = {}
    for name in names:
        if name and name != DIMENSIONLESS and name not in seen:
            seen[name] = parse_unit(name)
    return list(seen.values())
