"""The controllers the closed loop can fly, once: name, what it switches on, how it is drawn,
and the paper's row for it.

Every command, table and figure reads this registry instead of typing the names again: a new
controller is one entry here (and its parameter packing in params.py).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class PaperRow:
    """What the paper calls a controller and its Table 5 RMS errors at Delta = 20 %."""

    name: str
    rms_V: float  # m/s
    rms_h: float  # m
    #: False: our controller only stands beside the paper's row, it is not the scheme the row
    #: names (rbf-dsc-nodamp is RBF-DSC without the damping terms; ref. [22]'s design is not
    #: available), so no table or caption may call it that scheme
    same_scheme: bool = True


@dataclass(frozen=True)
class ControllerSpec:
    """One controller of the closed loop (docs/closed-loop.md)."""

    name: str
    label: str  # figure legends
    colour: str  # matplotlib colour
    use_rbf: bool  # RBF nets and their adaptation on
    damped: bool  # the nonlinear damping terms on
    estimator: bool  # its own compiled structure: the online estimate of p and its tools
    paper: PaperRow | None = None  # None: not in the paper


CONTROLLERS: tuple[ControllerSpec, ...] = (
    ControllerSpec("dsc", "DSC (no RBF)", "tab:gray", use_rbf=False, damped=False,
                   estimator=False, paper=PaperRow("traditional DSC", 0.089, 0.052)),
    ControllerSpec("rbf-dsc-nodamp", "RBF-DSC without damping", "tab:orange", use_rbf=True,
                   damped=False, estimator=False, paper=PaperRow("RBF + DSC of ref. [22]", 0.078,
                                                                 0.044, same_scheme=False)),
    ControllerSpec("rbf-dsc", "RBF-DSC (the paper's)", "tab:green", use_rbf=True, damped=True,
                   estimator=False, paper=PaperRow("the paper's RBF-DSC", 0.074, 0.038)),
    ControllerSpec("rbf-dsc-robust", "RBF-DSC robust (online p estimate)", "tab:purple",
                   use_rbf=True, damped=True, estimator=True),
)
BY_NAME: dict[str, ControllerSpec] = {c.name: c for c in CONTROLLERS}
NAMES: tuple[str, ...] = tuple(BY_NAME)
#: the paper's controller: a scenario's default
DEFAULT = "rbf-dsc"
#: the controllers of the paper's Table 5, in its order
PAPER: tuple[str, ...] = tuple(c.name for c in CONTROLLERS if c.paper is not None)
#: The paper's Table 5 (Delta = 20 %), RMS tracking errors: V [m/s], h [m], and its names.
PAPER_TABLE5 = {c.name: (c.paper.rms_V, c.paper.rms_h) for c in CONTROLLERS if c.paper}
PAPER_NAMES = {c.name: c.paper.name for c in CONTROLLERS if c.paper}


def spec(name: str) -> ControllerSpec:
    """The registry entry of name (a KeyError names the known ones)."""
    try:
        return BY_NAME[name]
    except KeyError:
        raise KeyError(f"unknown controller {name!r} (known: {', '.join(NAMES)})") from None
