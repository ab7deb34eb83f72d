"""The paper's parameter design rules (seed section 3.3), checked for a scenario's gains.

With the design margin r (scenario key gains.design_r), the proof of Theorem 1 needs
  c1 >= 3/2 + r, c2 >= 2 + r, c3 >= 1 + r                       (velocity, three surfaces)
  1/tau_i >= 1/2 + M_i^2 / (2 eps) + r                           (DSC filters)
  eta_i >= 2 r lambda_max(Gamma_i^-1) = 2 r / gamma_i            (sigma-modification)
For the altitude channel's four surfaces the same Young's-inequality bookkeeping gives
  ch1 >= 3/2 + r, ch2 >= 2 + r, ch3 >= 2 + r, ch4 >= 1 + r.
M_i bounds the filter-error dynamics on the compact set of the proof and is not known before a
run, so the filter rule is checked in its necessary part 1/tau_i >= 1/2 + r. The rules are
sufficient conditions: breaking one is a warning, not an error (`ahv sim` prints it); a tune can
be held to them (a space's design_rules = true, tune/rules.py).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

from . import controllers
from ..derive.loop_layout import net_names
from .scenario import model_of


def robust_own(s: dict[str, Any]) -> tuple[str, ...]:
    """The gains, filters and rates a controller with the estimator (rbf-dsc-robust) reads from
    its own [robust] section instead: the scheduled (last) channel's surface and damping gains,
    every channel's filters, the adaptation gains (the AHV: c_h, rho_h, tau_v, tau_h, gamma)."""
    ys = model_of(s).outputs
    return (f"c_{ys[-1].short}", f"rho_{ys[-1].short}",
            *(f"tau_{o.short}" for o in ys if o.degree > 1), "gamma")


def tuned(s: dict[str, Any], key: str) -> tuple[str, Any]:
    """(the scenario key the controller reads for gains.KEY or rbf.KEY, its value), so the
    packing and the design-rule check read the same one."""
    if controllers.spec(s["controller"]).estimator and key in robust_own(s):
        return f"robust.{key}", s["robust"][key]
    section = "rbf" if key == "gamma" else "gains"
    return f"{section}.{key}", s[section][key]


def surface_offsets(n: int) -> tuple[float, ...]:
    """The floors of a chain of n surfaces' gains before + r: 3/2, then 2, the last 1 (one
    surface: 1)."""
    return (1.0,) if n == 1 else (1.5,) + (2.0,) * (n - 2) + (1.0,)


@dataclass(frozen=True)
class Rule:
    """One design rule at one scenario's gains. keys: every scenario key it reads (an entry as
    "gains.c_h[0]"), each with the end ("low" or "high") towards which the rule breaks: each rule
    is monotone in each of its keys, so a box of values keeps it iff its worst corner does
    (`ahv tune` with a space's design_rules = true checks that corner)."""

    keys: Mapping[str, str]
    holds: bool
    broken: str  # the sentence saying how it breaks (read when it does not hold)


def rules(s: dict[str, Any]) -> list[Rule]:
    """Every design rule of the scenario's controller, in a fixed order (the same keys for
    every scenario of one controller and model)."""
    g, rbf = s["gains"], s["rbf"]
    r, margin = g["design_r"], {"gains.design_r": "high"}
    ys = model_of(s).outputs
    out = []
    for key, offsets, symbol in ((f"c_{o.short}", surface_offsets(o.degree),
                                  "c" + ("" if i == 0 else o.short)) for i, o in enumerate(ys)):
        name, gains = tuned(s, key)  # the gains the controller runs with
        for i, (c, offset) in enumerate(zip(gains, offsets)):
            out.append(Rule({f"{name}[{i}]": "low", **margin}, c >= offset + r,
                            f"{name}[{i}] ({symbol}{i + 1}) = {c:g} breaks "
                            f"c >= {offset:g} + r = {offset + r:g}"))
    for key, symbol in ((f"tau_{o.short}", "tau" + ("" if i == 0 else f"_{o.short}"))
                        for i, o in enumerate(ys) if o.degree > 1):
        name, taus = tuned(s, key)  # the filters the controller runs with
        for i, tau in enumerate(taus):
            out.append(Rule({f"{name}[{i}]": "high", **margin}, 1 / tau >= 0.5 + r,
                            f"{name}[{i}] ({symbol}{i + 2}) = {tau:g} breaks "
                            f"1/tau >= 1/2 + r = {0.5 + r:g}"))
    if controllers.spec(s["controller"]).use_rbf:
        gamma_name, gammas = tuned(s, "gamma")
        for i, (name, gamma, leak) in enumerate(zip(net_names(model_of(s)), gammas, rbf["leak"])):
            # a net that does not adapt (gamma 0) has no rule; just above 0 it needs any leak
            out.append(Rule({f"rbf.leak[{i}]": "low", f"{gamma_name}[{i}]": "low", **margin},
                            gamma <= 0 or leak >= 2 * r / gamma,
                            f"rbf.leak[{i}] (net {name}) = {leak:g} breaks eta >= 2 r / gamma = "
                            + (f"{2 * r / gamma:g}" if gamma > 0 else "inf")))
    return out


def broken_rules(s: dict[str, Any]) -> list[str]:
    """One sentence per rule the scenario's gains break (empty: all hold)."""
    return [rule.broken for rule in rules(s) if not rule.holds]
