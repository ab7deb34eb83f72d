"""The ports of a generated CasADi function as its header documents them, and their checks.

The FMU wrappers call the emitted functions by port position; the positions and sizes are read
from the generated header's documentation and checked against derive/loop_layout.py, so a
wrapper is never rendered for a function generated from other layouts.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from ..compiled.build import BuildError

_PORT = re.compile(r"^\s*\*\s+(in|out)\s+(\w+)\[(\d+)(?:x(\d+))?\]:(.*)$", re.M)


@dataclass(frozen=True)
class Port:
    """One port of a generated function as its header documents it (first doc line only)."""

    direction: str
    name: str
    size: int
    doc: str


def header_ports(header: str, function: str) -> tuple[Port, ...]:
    """The documented ports of one function in a generated header, in order."""
    block = re.search(rf"^ \* {function}: .*?(?=^ \*\s*$|^ \*/)", header, re.S | re.M)
    if not block:
        raise BuildError(f"the generated header documents no function {function}")
    return tuple(Port(d, n, int(r) * int(c or 1), doc.strip()) for d, n, r, c, doc in _PORT.findall(block.group(0)))


def port_indices(ports: tuple[Port, ...], direction: str) -> dict[str, int]:
    """Position of each input (or output) port in the CasADi arg (or res) array."""
    return {p.name: i for i, p in enumerate(q for q in ports if q.direction == direction)}


def check_port_sizes(ports: tuple[Port, ...], expected: dict[str, int], function: str) -> None:
    """A BuildError naming every port whose documented size is not the layout's."""
    have = {p.name: p.size for p in ports}
    wrong = {n: (have.get(n), size) for n, size in expected.items() if have.get(n) != size}
    if wrong:
        detail = ", ".join(f"{n} has {h} entries, the layout {e}" for n, (h, e) in wrong.items())
        raise BuildError(f"the generated {function} does not match derive/loop_layout.py ({detail}); "
                         "regenerate it")
