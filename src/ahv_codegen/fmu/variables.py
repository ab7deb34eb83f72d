"""The FMI variables of an FMU and the model structure between them, as plain data.

The templates of modelDescription.xml and of the C wrapper both read this one list, so a value
reference, a start value or a range is never written twice.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field

from .units import DIMENSIONLESS, Unit, unit_definitions

#: "name [unit]" or "name = formula [unit]" in the port documentation of derive/terms.py.
_NAMED_UNIT = re.compile(r"([A-Za-z_][\w']*)\s+(?:=[^\[\],]*?)?\[([^\[\]]+)\]")


def named_units(doc: str) -> list[tuple[str, str]]:
    """The (name, unit) pairs a port's documentation lists, in order."""
    return [(m.group(1), m.group(2).strip()) for m in _NAMED_UNIT.finditer(doc)]


@dataclass(frozen=True)
class Variable:
    """One FMI scalar Real variable; vr is its value reference, its index in the C value array."""

    name: str
    vr: int
    causality: str
    variability: str
    initial: str | None
    description: str
    unit: str | None = None
    start: float | None = None
    derivative_of: int | None = None  # value reference of the state this is the derivative of
    min: float | None = None
    max: float | None = None
    kind: str = "output"  # how the C wrapper treats it: state, derivative, input, tunable, fixed, output, time

    @property
    def index(self) -> int:
        """FMI 2's 1-based index in ModelVariables (ModelStructure refers to variables by it)."""
        return self.vr + 1

    @property
    def fmi_unit(self) -> str | None:
        return None if self.unit in (None, DIMENSIONLESS) else self.unit


@dataclass(frozen=True)
class Unknown:
    """A ModelStructure entry: a variable and the value references of what it depends on."""

    vr: int
    depends_on: tuple[int, ...]


@dataclass
class VariableTable:
    """Variables in value-reference order, with named groups (first vr, count) for the C code."""

    variables: list[Variable] = field(default_factory=list)
    groups: dict[str, tuple[int, int]] = field(default_factory=dict)

    def add_group(self, group: str, items: list[dict]) -> list[Variable]:
        """Append one variable per item (keyword arguments of Variable without vr)."""
        first = len(self.variables)
        added = [Variable(vr=first + i, **item) for i, item in enumerate(items)]
        self.variables.extend(added)
        self.groups[group] = (first, len(added))
        return added

    def group(self, name: str) -> list[Variable]:
        first, count = self.groups[name]
        return self.variables[first:first + count]

    def vrs(self, name: str) -> list[int]:
        return [v.vr for v in self.group(name)]

    def add_time(self) -> None:
        """The independent variable time (FMI 3 requires one), as the last variable."""
        self.add_group("time", [dict(name="time", causality="independent", variability="continuous",
                                     initial=None, unit="s", kind="time", description="simulation time")])

    def units(self) -> list[Unit]:
        return unit_definitions([v.unit for v in self.variables])


def c_double(value: float | None, missing: float) -> str:
    """A C double literal that reads back exactly (repr round-trips), infinities as HUGE_VAL."""
    value = missing if value is None else value
    if math.isinf(value):
        return "HUGE_VAL" if value > 0 else "-HUGE_VAL"
    return repr(float(value))
