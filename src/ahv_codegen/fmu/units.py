"""SI unit strings of the model's tables ("m/s^2", "m/(s^4 rad)", "1/s") as FMI base units.

FMI tools convert and check units through <UnitDefinitions>: each unit a variable names must be
defined there with its exponents of the SI base units, so they are parsed, not typed.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from ..core.errors import InputError

#: Base units FMI 2 and 3 know, in the order of their <BaseUnit> attributes.
BASE_UNITS: tuple[str, ...] = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")
#: How the model tables write "dimensionless".
DIMENSIONLESS = "-"

_FACTOR = re.compile(r"^([A-Za-z]+|1)(?:\^(-?\d+))?$")


class UnitError(InputError):
    """A unit the model's tables write that is not SI (a model file's typo): exit code 2."""


@dataclass(frozen=True)
class Unit:
    """A unit's name as the tables write it and its base-unit exponents (non-zero ones only)."""

    name: str
    exponents: tuple[tuple[str, int], ...]


#: SI derived units by their base-unit exponents (a model may write torque as N*m, volts as V).
DERIVED: dict[str, dict[str, int]] = {
    "N": {"kg": 1, "m": 1, "s": -2}, "J": {"kg": 1, "m": 2, "s": -2},
    "W": {"kg": 1, "m": 2, "s": -3}, "Pa": {"kg": 1, "m": -1, "s": -2},
    "V": {"kg": 1, "m": 2, "s": -3, "A": -1}, "Ohm": {"kg": 1, "m": 2, "s": -3, "A": -2},
    "H": {"kg": 1, "m": 2, "s": -2, "A": -2}, "Hz": {"s": -1},
}


def parse_unit(name: str) -> Unit:
    """"m/(s^4 rad)" or "m/s^4/rad" -> m^1 s^-4 rad^-1: the first group is the numerator, each
    "/" divides; a group may be a product ("N*m", "N m", "kg*m^2", after a "/" in parentheses:
    "(s^2 N m)"), and SI derived units count as their base units."""
    exponents = dict.fromkeys(BASE_UNITS, 0)
    for i, group in enumerate(name.split("/")):
        group = group[1:-1] if i and group.startswith("(") and group.endswith(")") else group
        for factor in group.replace(" ", "*").split("*"):  # "N*m" or "N m", "(s^2 N m)"
            match = _FACTOR.match(factor.strip())
            if not match:
                raise UnitError(f"unit {name!r}: cannot read the factor {factor!r}")
            base, power = match.group(1), int(match.group(2) or 1)
            if base == "1":
                if i != 0 or match.group(2) or "*" in group:
                    raise UnitError(f"unit {name!r}: 1 only as a numerator")
                continue
            if base not in exponents and base not in DERIVED:
                raise UnitError(f"unit {name!r}: {base!r} is not an SI base or derived unit")
            sign = 1 if i == 0 else -1
            for b, e in (DERIVED[base] if base in DERIVED else {base: 1}).items():
                exponents[b] += sign * power * e
    return Unit(name, tuple((b, e) for b, e in exponents.items() if e))


def unit_definitions(names: list[str | None]) -> list[Unit]:
    """The distinct units among names, in first-use order (None and "-" need no definition)."""
    seen: dict[str, Unit] = {}
    for name in names:
        if name and name != DIMENSIONLESS and name not in seen:
            seen[name] = parse_unit(name)
    return list(seen.values())
