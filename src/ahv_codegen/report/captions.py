"""The captions of the report's figures, written from the data: every number, and every tuning
value a caption names, is read from the runs and their scenario, so a caption never goes stale."""

from __future__ import annotations

import math

import numpy as np

from ..core import controllers
from .data import (CONTROLLERS, DELTAS, NET_NAMES, DENSE_S, NET_TERMS, SPARSE_ROWS, VARIANT_DELTA,
                   ApproxError, ReportData, Run, approx_errors, run_key)
from .labels import COMPONENTS, DEG, NET_LABEL, NO_RBF, VARIANT_LABELS, paper_row_text, pct

#: Small counts in words, as the captions write them.
NUMBERS = {2: "two", 3: "three", 4: "four", 5: "five", 6: "six", 7: "seven", 8: "eight"}


def _verdict(e: ApproxError) -> str:
    if not e.normalised:
        return "has nothing to follow but zero; what it outputs is its error"
    if e.value <= 0.1:
        return "follows its term closely"
    if e.value <= 0.5:
        return "follows the trend of its term with a visible error"
    return "does not follow its term"


def _err_text(data: ReportData, net: str, end: bool = False) -> str:
    errors = approx_errors(data, nets=(net,), end=end)
    parts = []
    for d in DELTAS:
        e = errors[run_key(controllers.DEFAULT, d), net]
        parts.append(f"{e.value:.3g} at Δ = {pct(d)}" if e.normalised else
                     f"{e.value:.3g} {NET_TERMS[net][1]} (absolute) at Δ = {pct(d)}")
    return ", ".join(parts)


_NET_NOTES = {
    "h1": "For this model the true term is exactly zero: h' = V sin γ holds no uncertain "
          "parameter, so the nominal and the true h' agree and the error cannot be normalised "
          "(the absolute RMS of the output is given instead). What the net outputs it learns "
          "from its tracking surface alone (the net absorbs the DSC filter lag and the "
          "couplings of the channel), and a slow adaptation gain with a strong leakage keeps it "
          "small and pulls it back towards zero. ",
    "h3": "The altitude nets learn slowly by design in this tuning (adaptation gains {slow} "
          "against {fast} for the velocity nets: fast h3/h4 nets chase the short-period motion and "
          "set up an elevator limit cycle in some sign corners). The h3 net is the slowest to "
          "settle: after the switch it overshoots to {overshoot} times the true term (Δ = "
          "{deltas}) and then approaches it over tens of seconds, so over the measuring window "
          "it does not follow its term, and at the end of the run it still differs from it. ",
}


def _span(values: list[float]) -> str:
    """'10' for equal values, '0.1-0.5' for a range."""
    low, high = min(values), max(values)
    return f"{low:g}" if low == high else f"{low:g}-{high:g}"


def _gains(data: ReportData) -> dict[str, str]:
    """The adaptation gains of the altitude (slow) and velocity (fast) nets, as the RBF-DSC runs
    read them from their scenario."""
    gamma = data.run(controllers.DEFAULT, DELTAS[-1]).scenario["rbf"]["gamma"]
    by = {kind: [g for n, g in zip(NET_NAMES, gamma) if n[0] == kind] for kind in "hv"}
    return {"slow": _span(by["h"]), "fast": _span(by["v"])}


def _overshoot(data: ReportData, net: str) -> str:
    """Peak |RBF output| after the switch over |true term| at the end, per Delta."""
    ratios = []
    for d in DELTAS:
        run = data.run(controllers.DEFAULT, d)
        after = run["t"] >= data.t_switch
        final = abs(float(np.mean(run[f"true_{net}"][run["t"] >= data.end_window[0]])))
        peak = float(np.max(np.abs(run[f"rbf_{net}"][after])))
        ratios.append(f"{peak / final:.1f}" if final > 0 else "inf")
    return " / ".join(ratios)


def caption_net(data: ReportData, net: str) -> str:
    errors = approx_errors(data, nets=(net,))
    worst = max((errors[run_key(controllers.DEFAULT, d), net] for d in DELTAS), key=lambda e: e.value)
    term, unit = NET_TERMS[net]
    return (f"Output of the RBF net {NET_LABEL[net]} (dashed) against the exact term it "
            f"approximates (black): the true minus the nominal {term} along the trajectory, in "
            f"{unit}, zero until the uncertainty switches on at t = {data.t_switch:g} s. "
            f"Top Δ = {pct(DELTAS[0])}, bottom Δ = {pct(DELTAS[1])}; left the whole run, "
            f"right the window after convergence (t ≥ {data.window[0]:g} s) with its own y "
            "scale, so that even a small offset is visible. Before the switch the net already "
            "outputs something: during the initial transient it learns whatever reduces its "
            "tracking surface, which includes the DSC filter lag. "
            + _NET_NOTES.get(net, "").format(overshoot=_overshoot(data, net), **_gains(data),
                                             deltas=" / ".join(pct(d) for d in DELTAS))
            + f"After convergence the net {_verdict(worst)}: "
            + (f"RMS(RBF − true) / RMS(true) over t in [{data.window[0]:g}, {data.window[1]:g}] "
               f"s is {_err_text(data, net)}; over the last "
               f"{data.end_window[1] - data.end_window[0]:g} s (same denominator) "
               if worst.normalised else
               f"RMS(RBF − true) over t in [{data.window[0]:g}, {data.window[1]:g}] s is "
               f"{_err_text(data, net)}; over the last "
               f"{data.end_window[1] - data.end_window[0]:g} s ")
            + f"{_err_text(data, net, end=True)}.")


def caption_weights(data: ReportData, net: str) -> str:
    big = data.run(controllers.DEFAULT, DELTAS[-1])
    n = len(big.final_weights(net))
    shape = ("a line of centres over the normalised input" if big.centre_coords(net).shape[1] == 1
             else f"a {math.isqrt(n)} x {math.isqrt(n)} grid over its two normalised inputs "
                  "(colour and number: the weight)")
    t = big["t"]
    start = np.searchsorted(t, data.window[0])
    norm = big[f"wnorm_{net}"]
    i = NET_NAMES.index(net)
    gamma, leak = big.scenario["rbf"]["gamma"][i], big.scenario["rbf"]["leak"][i]
    every = big.scenario["log_interval"]
    drift = (f"Over t in [{data.window[0]:g}, {data.window[1]:g}] s the norm goes from "
             f"{norm[start]:.3g} to {norm[-1]:.3g} at Δ = {pct(DELTAS[-1])}: the weights are "
             "not constant there but drift slowly under the σ-modification leakage (time "
             f"constant 1 / (γ · leak) = {1 / (gamma * leak):.0f} s), while the net's output "
             "stays on the true term (Figures 5-7): the trajectory visits a small part of the "
             "input space, so many weight vectors give the same output along it.")
    return (f"The {n} adaptive weights θ of the velocity net {NET_LABEL[net]} (dimensionless) "
            "in the RBF-DSC runs. (a) Their norm |θ|, logged with the run. (b) The "
            f"{COMPONENTS} components largest at the end of the Δ = {pct(DELTAS[-1])} run, "
            f"over time, solid Δ = {pct(DELTAS[-1])} and dotted Δ = {pct(DELTAS[0])} (the "
            "two runs are identical before the switch); the legend gives each component's "
            "centre in normalised input units, the input on panel (c)'s x axis first. The "
            "log holds only the norm, so the components come from a replay of the same run "
            "in short chunks: the compiled driver carries its whole state across calls, so the "
            "trajectory is the same, and the weights are "
            f"read between chunks (every {every:g} s for {DENSE_S:g} s after the start and "
            f"after the switch, every {every * SPARSE_ROWS:g} s elsewhere). (c) The weights at "
            f"the end of the run per centre, {shape}. Notice the fast transient in the first "
            f"seconds and right after the switch at t = {data.t_switch:g} s, which settles "
            "within a few seconds. " + drift)


def caption_variants(data: ReportData, net: str) -> str:
    v = data.variants
    i = NET_NAMES.index(net)
    errors = approx_errors(data, nets=(net,),
                           keys=[run_key(controllers.DEFAULT, VARIANT_DELTA, name) for name in v]
                           + [run_key(controllers.DEFAULT, VARIANT_DELTA)])
    default = errors[run_key(controllers.DEFAULT, VARIANT_DELTA), net]
    text = "; ".join(
        f"{VARIANT_LABELS[name]} ({v[name]['centres'][i]} centres, "
        f"width {v[name]['width'][i]:.3g}): "
        f"{errors[run_key(controllers.DEFAULT, VARIANT_DELTA, name), net].value:.3g}" for name in v)
    base_run = data.run(controllers.DEFAULT, VARIANT_DELTA)
    return (f"The velocity net {NET_LABEL[net]} at Δ = {pct(VARIANT_DELTA)} with the paper's "
            "structural perturbations, applied to the three velocity nets (the altitude nets "
            "keep their default): (a) Gaussian width −30 % with 30 % more centres, (b) width "
            "+30 % with 30 % fewer centres. Centre counts are rounded to what a net admits: "
            "1-D nets round(factor · N), 2-D nets the nearest square grid round(sqrt(factor · "
            "N))² (9 → 12 / 6 centres, 25 = 5 x 5 → 36 = 6 x 6 / 16 = 4 x 4); the centres "
            "always span the same range. Top: true term (black), default net (dashed) and the "
            f"variant (dotted), whole run, in {NET_TERMS[net][1]}; bottom: each net's "
            f"approximation error after convergence (t ≥ {data.window[0]:g} s). Normalised RMS "
            f"error there: default ({base_run.scenario['rbf']['centres'][i]} centres, width "
            f"{base_run.scenario['rbf']['width'][i]:g}) {default.value:.3g}; {text}. Unlike the "
            "paper, which reports distortion (a) and oscillation (b), both variants stay close "
            "to the default here: since the spacing of the centres changes roughly as the "
            "width does, the overlap of neighbouring Gaussians barely changes.")


def caption_lyapunov(data: ReportData) -> str:
    parts = []
    for column in ("L_v", "L_h"):
        values = []
        for d in DELTAS:
            run = data.run(controllers.DEFAULT, d)
            values.append(float(np.max(run[column][run["t"] >= data.window[0]])))
        parts.append(f"max {column} = " + " / ".join(f"{x:.2g}" for x in values))
    return ("The computable part of the Lyapunov function of seed eq. 30 for each channel of "
            "the RBF-DSC runs, on a log scale: L_v = ½ (s1² + s2² + s3² + y2² + y3²) with the "
            "tracking surfaces s_i and the DSC filter errors y_i, and L_h likewise with the four "
            "altitude surfaces and three filter errors; mixed SI units (s1 in m/s, s2 in m/s², "
            "...). The weight term of eq. 30 needs the unknown ideal weights and is left out. L "
            "starts at zero (up to rounding; the y axis starts a decade below its smallest later "
            "value), jumps with the reference steps, decays by orders of magnitude, jumps again "
            f"at the switch (t = {data.t_switch:g} s, dotted) and settles into a small bounded "
            "set, as the theorem states. It does not decay to zero after the switch: the nets "
            f"leave a small residual. Over t in [{data.window[0]:g}, {data.window[1]:g}] s, at "
            f"Δ = {' / '.join(pct(d) for d in DELTAS)}: " + "; ".join(parts) + ".")


def _steady(run: Run, column: str, data: ReportData) -> float:
    t = run["t"]
    return float(np.mean(run[column][t >= data.end_window[0]]))


def caption_controllers(data: ReportData, zoom: bool) -> str:
    last = data.end_window[1] - data.end_window[0]
    steady = "; ".join(
        f"Δ = {pct(d)}: " + ", ".join(
            f"{c} {_steady(data.run(c, d), 'e_V', data):.2g} m/s / "
            f"{_steady(data.run(c, d), 'e_h', data):.2g} m" for c in (NO_RBF, controllers.DEFAULT))
        for d in DELTAS)
    m = {c: data.run(c, DELTAS[-1]).metrics for c in CONTROLLERS}
    after = ", ".join(f"{c} {m[c]['rms_V_after']:.2g} m/s / {m[c]['rms_h_after']:.2g} m"
                      for c in CONTROLLERS)
    start = (f"The tracking errors of Figure 19 from t = {data.zoom_from:g} s, just before the "
             "parameter switch, to the end, with the y axes scaled to this window."
             if zoom else
             "The tracking errors e_V [m/s] (top) and e_h [m] (bottom) of the three "
             "controllers: traditional DSC (`dsc`, no RBF nets), RBF-DSC without the nonlinear "
             "damping terms (`rbf-dsc-nodamp`: the paper's controller with the damping switched "
             "off; Table 5 sets it beside "
             f"{paper_row_text('rbf-dsc-nodamp')}) and the paper's RBF-DSC (`rbf-dsc`); left Δ = "
             f"{pct(DELTAS[0])}, right Δ = {pct(DELTAS[1])}.")
    return (start + " After the switch DSC keeps steady errors (the means below), which the "
            "RBF nets remove, and the damping terms shrink the oscillating transients of the "
            f"undamped RBF-DSC. Mean error over the last {last:g} s (V / h): {steady}. RMS "
            f"error after the switch at Δ = {pct(DELTAS[-1])} (V / h): {after}.")


def caption_rbf_error(data: ReportData) -> str:
    return ("For each net of the RBF-DSC runs, the RMS of (RBF output − true term) over t in "
            f"[{data.window[0]:g}, {data.window[1]:g}] s (after convergence), divided by the RMS "
            "of the true term there, on a log scale (value on each bar); 1 (dashed) means an "
            "error as large as the term. A net whose true term is identically zero (h1 for "
            "this model) cannot be normalised: it is left out of the bars and its absolute RMS "
            "output is given under the axis. " + _groups(data)
            + " The numbers are also in the table at the top.")


def _groups(data: ReportData) -> str:
    """Which nets follow their terms, in words, from the errors at the larger Delta."""
    errors = approx_errors(data)
    key = run_key(controllers.DEFAULT, DELTAS[-1])
    groups: dict[str, list[str]] = {}
    for net in NET_NAMES:
        e = errors[key, net]
        if e.normalised:
            groups.setdefault(_verdict(e), []).append(NET_LABEL[net])
    def plural(verdict: str, count: int) -> str:
        if count == 1:
            return verdict
        return (verdict.replace("follows", "follow").replace("does not follow", "do not follow")
                .replace("its term", "their terms"))

    return (f"At Δ = {pct(DELTAS[-1])}: "
            + "; ".join(f"{', '.join(nets)} {plural(verdict, len(nets))}"
                        for verdict, nets in groups.items()) + ".")


def _settled(run: Run, column: str, t0: float, t1: float) -> float:
    t = run["t"]
    return float(np.mean(run[column][(t >= t0) & (t < t1)]))


def _limits(data: ReportData) -> str:
    low, high = data.run(controllers.DEFAULT, DELTAS[-1]).scenario["limits"]["delta_e"]
    return f"[{low * DEG:.3g}, {high * DEG:.3g}]"


def _all_up(data: ReportData) -> bool:
    """Whether every parameter moves by +Delta (the paper scenario's default signs)."""
    return all(x == 1.0 for x in data.run(controllers.DEFAULT, DELTAS[-1]).scenario["uncertainty"]["signs"])


def caption_response(data: ReportData, what: str) -> str:
    m = {d: data.run(controllers.DEFAULT, d).metrics for d in DELTAS}
    before = (max(0.0, data.t_switch - 5.0), data.t_switch)
    end = data.end_window

    def moved(column: str, scale: float = 1.0, unit: str = "") -> str:
        first = _settled(data.run(controllers.DEFAULT, DELTAS[0]), column, *before) * scale
        lasts = [_settled(data.run(controllers.DEFAULT, d), column, *end) * scale for d in DELTAS]
        return (f"from {first:.3g}{unit} before the switch to "
                + " / ".join(f"{x:.3g}" for x in lasts) + f"{unit} at the end")

    def swing(column: str, t0: float) -> str:
        """The extremes of column over every step in [t0, t0 + 1] s, per Delta, with times."""
        parts = []
        for d in DELTAS:
            rows = data.run(controllers.DEFAULT, d).peaks[column]
            part = rows[(rows[:, 0] >= t0) & (rows[:, 0] <= t0 + 1.0)]
            lo, hi = part[np.argmin(part[:, 1])], part[np.argmax(part[:, 1])]
            parts.append(f"{lo[1] * DEG:.3g} deg at t = {lo[0]:.4g} s and "
                         f"{hi[1] * DEG:+.3g} deg at t = {hi[0]:.4g} s (Δ = {pct(d)})")
        return "; ".join(parts)

    deltas = " / ".join(pct(d) for d in DELTAS)
    s = data.run(controllers.DEFAULT, DELTAS[-1]).scenario
    ref, n_params = s["reference"], len(s["uncertainty"]["signs"])
    texts = {
        "fig01": ("Velocity V [m/s] (top) and altitude h [m] (bottom) of the RBF-DSC closed loop "
                  f"at Δ = {pct(DELTAS[0])} and {pct(DELTAS[1])}, with the filtered references "
                  f"(dashed): {ref['dV']:g} m/s and {ref['dh']:g} m steps through "
                  f"{ref['a0']:g} / (s² + {ref['a1']:g} s + {ref['a0']:g}), from trim "
                  f"at Mach 15. The uncertainty switches on at t = {data.t_switch:g} s (dotted "
                  "line). At this scale the responses lie on the reference, without overshoot; "
                  "Figure 2 shows the differences."),
        "fig02": ("Tracking errors e_V = V − V_ref [m/s] (top) and e_h = h − h_ref [m] (bottom) "
                  "of RBF-DSC; the runs are identical before the switch (the curves coincide). "
                  "Peak |e| over the whole run: "
                  + "; ".join(f"Δ = {pct(d)}: {m[d]['max_abs_V']:.2g} m/s and "
                              f"{m[d]['max_abs_h']:.2g} m" for d in DELTAS)
                  + "; after the switch: "
                  + "; ".join(f"Δ = {pct(d)}: {m[d]['max_abs_V_after']:.2g} m/s and "
                              f"{m[d]['max_abs_h_after']:.2g} m" for d in DELTAS)
                  + " (the paper: at Δ = 10 %, |e_V| below 0.05 m/s and |e_h| below 0.02 m; "
                  "at Δ = 20 %, below 0.08 m/s and 0.05 m). "
                  "The velocity error is largest with the start of the reference step and "
                  "after the switch; the altitude error is largest right after the switch and "
                  "decays over some 40 s as the slow altitude nets learn."),
        "fig03": ("Throttle command η_c [–] (top) and elevator δ_e [deg] (bottom) of RBF-DSC. "
                  "Both are drawn from every step of the run: the log samples every "
                  f"{s['log_interval']:g} s, so each curve passes through the smallest and the "
                  "largest value of each log interval, and no short swing is lost. "
                  f"The switch is a step in all {NUMBERS.get(n_params, n_params)} parameters at "
                  "once; the elevator answers with a swing lasting a few tenths of a second: "
                  f"in the second after the switch it reaches {swing('delta_e', data.t_switch)}"
                  f" (limits {_limits(data)} deg). In the first second of the run, as the "
                  f"reference steps start, it reaches {swing('delta_e', 0.0)}. Otherwise both "
                  "commands move smoothly, "
                  "without high-frequency oscillation. The loop settles at a new trim: η_c "
                  f"{moved('eta_c')} (Δ = {deltas}), δ_e {moved('delta_e', DEG, ' deg')}. "
                  "Total variation per second: "
                  + "; ".join(f"Δ = {pct(d)}: {m[d]['tv_eta_c']:.3g} /s (η_c), "
                              f"{m[d]['tv_delta_e'] * DEG:.3g} deg/s (δ_e)" for d in DELTAS)
                  + "."),
        "fig04": ("Angle of attack α [deg] (top) and flight-path angle γ [deg] (bottom) of "
                  "RBF-DSC. γ rises with the climb of the altitude step and returns to zero. "
                  f"After the switch α moves to a new trim, {moved('alpha', DEG, ' deg')} (Δ = "
                  f"{deltas})" + (": with the wing area and the air density both +Δ and the "
                                  "mass +Δ, the lift per unit mass grows by the factor (1 + Δ), "
                                  "so less α holds level flight." if _all_up(data) else ".")),
    }
    return texts[what]
