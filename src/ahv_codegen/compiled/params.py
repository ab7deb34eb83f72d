"""From a resolved scenario to the flat vectors the compiled loop takes: P, run, structure.

The packing follows the layouts of derive/loop_layout.py, field by field, so an offset is never
typed here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..core import controllers
from ..derive.loop_layout import (DEFAULT_STRUCTURE, Layout, Structure, authority_channel,
                                 axis_points, chains, lagged_index, loop_param_layout, net_inputs,
                                 net_names, noise_channels, run_layout)
from ..derive.model_def import ModelDefinition
from ..derive.plant_map import plant_start
from ..core.design_rules import tuned
from ..core.errors import InputError
from ..core.scenario import model_of


@dataclass(frozen=True)
class RunInputs:
    """Everything one compiled run takes, plus what it needs to report."""

    structure: Structure
    P: np.ndarray
    run: np.ndarray
    x0: np.ndarray  # the plant's start: the trim, or the state a state_map maps onto it
    u0: np.ndarray
    n_steps: int
    log_every: int
    k_switch: int


def pack(layout: Layout, values: dict[str, Any]) -> np.ndarray:
    """A flat vector with each layout field filled from values (all fields required)."""
    missing = [f.name for f in layout.fields if f.name not in values]
    if missing:
        raise KeyError(f"fields without a value: {', '.join(missing)}")
    vector = np.empty(layout.size)
    for f in layout.fields:
        vector[layout.slice(f.name)] = np.broadcast_to(np.asarray(values[f.name], float), (f.size,))
    return vector


def grid_axes(count: int, n_inputs: int, span: float) -> np.ndarray:
    """The axes of a regular grid of count centres over [-span, span]^n_inputs, concatenated."""
    per_axis = axis_points(count, n_inputs)
    axis = np.linspace(-span, span, per_axis) if per_axis > 1 else np.zeros(1)
    return np.tile(axis, n_inputs)


def steps(seconds: float, dt: float) -> int:
    """A duration on the integer step grid (scenario validation makes it a whole number)."""
    return round(seconds / dt)


def step_counts(s: dict[str, Any]) -> tuple[int, int, int]:
    """(n_steps, log_every, k_switch) on the integer step grid."""
    n_steps = steps(s["t_final"], s["dt"])
    log_every = max(1, steps(s["log_interval"], s["dt"]))
    k_switch = steps(s["uncertainty"]["t_switch"], s["dt"])
    return n_steps, log_every, k_switch


def per_output(model: ModelDefinition, values: list[float]) -> list[list[float]]:
    """values (one per channel state, output after output) split into one list per output."""
    return [[values[i] for i in chain] for chain in chains(model)]


def structure_of(s: dict[str, Any]) -> Structure:
    """The compiled structure a scenario needs: its centres, its delays, noise or not (the log
    buffer is the default's: a longer run is rolled out in slices that each fill at most it)."""
    return Structure(centres=tuple(s["rbf"]["centres"]), log_rows=DEFAULT_STRUCTURE.log_rows,
                     delay_measurement=steps(s["delay"]["measurement"], s["dt"]),
                     delay_command=steps(s["delay"]["command"], s["dt"]),
                     noise=any(s["noise"][c] > 0 for c in noise_channels(model_of(s))),
                     estimator=controllers.spec(s["controller"]).estimator,
                     plant=plant_of(s))


def plant_of(s: dict[str, Any]) -> str:
    """The model s's plant integrates when it is not the controller's ("" when it is)."""
    plant = s.get("plant", "")
    return "" if plant == s["model"] else plant


def estimator_values(s: dict[str, Any], x0: np.ndarray) -> dict[str, Any]:
    """The estimator's and the authority schedule's fields of P (rbf-dsc-robust's structure):
    est_weight = 1 / scale^2 per state (0 where the scale is 0), the reference authority (the
    AHV: b22) robust.authority_knee times the nominal one at the initial trim (the last
    channel's gain on the lagged input): the gains are kept while the authority stays above
    that share of the nominal, and scaled by the authority law below it."""
    from .model import load_model  # the compiled model, already loaded for the trim

    r, model = s["robust"], model_of(s)
    scale = np.asarray(r["estimator_scale"], float)
    weight = np.divide(1.0, scale**2, out=np.zeros_like(scale), where=scale > 0)
    B = load_model(s["model"]).lie(x0).B
    return {"est_rate": r["estimator_rate"], "est_gate": estimator_gate(s),
            "est_bandwidth": r["estimator_bandwidth"],
            "est_weight": weight, "est_box": r["estimator_box"],
            "authority_ref": r["authority_knee"]
            * float(B[authority_channel(model), lagged_index(model)]),
            "authority_law": r["authority"], "authority_boost": authority_boost(s),
            "authority_rate": r["authority_rate"],
            "limit_authority": r["limit_authority"],
            "obs_gain": observer_gains(s), "delay_predict": float(r["predict_delay"]),
            "cmd_window": rate_window(s)}


def rate_window(s: dict[str, Any]) -> list[float]:
    """Per input, the largest change per sample the controller gives its own command
    (robust.rate_window): the declared rate limit times dt for an input the actuator reaches
    directly, 0 for the lagged one (its limit acts behind the lag, which its command may
    outrun) and without a declared limit or with the window off."""
    model, act = model_of(s), s["actuators"]
    on = s["robust"]["rate_window"]
    return [act[f"{u}_rate"] * s["dt"] if on and u != model.loop.lagged_input else 0.0
            for u in model.input_names]


def observer_gains(s: dict[str, Any]) -> list[float]:
    """The observer's gain per state: robust.observer's where it is set (> 0), else the
    steady-state Kalman gain of a channel whose robust.process_noise is set, from the sigma its
    sensor declares ([noise]; never the noise realised). Per channel the observer error e' = w - K (e - v): w
    white of intensity Q = process_noise^2 (the model's error), v the sensor's white noise,
    sigma^2 per step of dt, intensity R = sigma^2 dt; Kalman-Bucy's steady state gives
    K = sqrt(Q / R) = process_noise / (sigma sqrt(dt)), capped at 0.5 / dt (forward Euler). A
    sensor declared perfect (sigma 0) is read as it is: K = 0, the perfect-sensor design."""
    r, model, dt = s["robust"], model_of(s), s["dt"]
    gains = []
    for name, given, w in zip(model.state_names, r["observer"], r["process_noise"]):
        sigma = declared_sigma(s, name)
        if given == 0 and w > 0:
            given = min(w / (sigma * math.sqrt(dt)), 0.5 / dt) if sigma > 0 else 0.0
        gains.append(float(given))
    return gains


def declared_sigma(s: dict[str, Any], state: str) -> float:
    """The noise sigma the scenario declares for a state's sensor ([noise], the data sheet), 0
    for a state without a noisy sensor in the model."""
    return s["noise"].get(state, 0.0) if state in noise_channels(model_of(s)) else 0.0


def rate_authority(s: dict[str, Any]) -> float:
    """The scheduled chain's gain factor (the AHV: the altitude loop's c_h and damping) from the
    rate limit the scenario declares for the lagged input (the elevator's data sheet, never its
    motion): min(1, rate / robust.rate_authority), not below robust.rate_floor; 1 without a
    declared limit or with rate_authority 0. A loop asking an amplitude A at a frequency w needs
    a rate A w, so a slower actuator is given a proportionally slower loop from the start rather
    than when it falls behind (limit_authority); but a loop slowed below the floor no longer
    holds the vehicle (the AHV with a 0.5 rad/s elevator: its altitude lost at the factor 0.35,
    flown at 0.5)."""
    share = declared_rate_share(s)
    return 1.0 if share is None else max(s["robust"]["rate_floor"], min(1.0, share))


def estimator_gate(s: dict[str, Any]) -> float:
    """How far the lagged input may fall behind its command before the estimate of p holds
    (robust.estimator_gate), for an input whose declared rate limit (the data sheet, never its
    motion) puts rate_authority's factor at its floor; 0 (never held) for a faster one or
    without a declared limit. At the switch the estimate moves, the model terms of the law move
    with it and the elevator is asked for that step at once: one too slow for it lags, and an
    estimate moving on under the lag moves the command away before the elevator reaches it (the
    AHV with a 0.5 rad/s elevator: the combination from 3000 m/s / 30 km diverges in two
    lift-deficit corners). Faster elevators keep the free estimate: held behind a 1 rad/s one
    the combination's altitude error doubles at the default corner and corner 25 diverges from
    30 km."""
    share = declared_rate_share(s)
    slow = share is not None and share < s["robust"]["rate_floor"]
    return float(s["robust"]["estimator_gate"]) if slow else 0.0


def authority_boost(s: dict[str, Any]) -> list[float]:
    """[ratio, exponent] of the scheduled chain's boost at full authority (robust.authority_boost),
    the ratio bounded by what the scenario declares of the lagged input and of the scheduled
    output's sensor (boost_shares): min(ratio, max(1, the smallest share)). A faster loop needs a
    proportionally faster actuator and passes more of its sensor's noise: an elevator slower
    than rate_authority, one lagging with a bandwidth below lag_boost or an altimeter noisier
    than noise_boost gets no boost, a perfect one the whole of it; a ratio below 1 (a slower
    nominal loop) is kept."""
    ratio, exponent = s["robust"]["authority_boost"]
    shares = boost_shares(s)
    return [min(ratio, max(1.0, min(shares))) if shares else ratio, exponent]


def boost_shares(s: dict[str, Any]) -> list[float]:
    """Each declared imperfection's share of the boost, where it is declared and its key set:
    the lagged input's rate limit over robust.rate_authority, its lag's bandwidth over
    robust.lag_boost, robust.noise_boost over the scheduled output's sensor sigma (the data
    sheet, never the motion or the noise realised)."""
    r, model = s["robust"], model_of(s)
    sigma = declared_sigma(s, model.outputs[authority_channel(model)].state)
    bandwidth = s["actuators"][f"{model.loop.lagged_input}_bandwidth"]
    shares = [declared_rate_share(s),
              bandwidth / r["lag_boost"] if bandwidth > 0 and r["lag_boost"] > 0 else None,
              r["noise_boost"] / sigma if sigma > 0 and r["noise_boost"] > 0 else None]
    return [x for x in shares if x is not None]


def declared_rate_share(s: dict[str, Any]) -> float | None:
    """The lagged input's declared rate limit over robust.rate_authority (what the gains' factor,
    the boost's ratio and the estimator's gate follow); None without a declared limit or with
    rate_authority 0 (nothing bounded)."""
    full = s["robust"]["rate_authority"]
    rate = s["actuators"][f"{model_of(s).loop.lagged_input}_rate"]
    return rate / full if full > 0 and rate > 0 else None


def robust_values(r: dict[str, Any] | None) -> dict[str, Any]:
    """The robust tools' fields of P: the scenario's [robust] keys, or all off (0)."""
    if r is None:
        return {"theta_max": 0.0, "proj_eps": 1.0, "dead_zone": 0.0, "sat_hold": 0.0,
                "priority": 0.0, "kappa_rate": 0.0, "kappa_range": [1.0, 1.0]}
    return {"theta_max": r["theta_max"], "proj_eps": r["proj_eps"], "dead_zone": r["dead_zone"],
            "sat_hold": float(r["sat_hold"]), "priority": float(r["priority"]),
            "kappa_rate": r["kappa_rate"], "kappa_range": r["kappa_range"]}


def rbf_scales(s: dict[str, Any]) -> list[float]:
    """z_scale following the reference: the velocity channel's scales grow with |dV| beyond the
    step the base scales are tuned for (robust.scale_step), the altitude channel's with |dh|, so
    the reference's range spans the same part of the grid whatever the step."""
    z = list(s["rbf"]["z_scale"])
    if not s["robust"]["follow_reference"]:
        return z
    model = model_of(s)
    return [v * max(1.0, abs(s["reference"][f"d{o.state}"]) / step)
            for o, step, chain in zip(model.outputs, s["robust"]["scale_step"],
                                      per_output(model, z))
            for v in chain]


def condition_values(s: dict[str, Any]) -> dict[str, Any]:
    """The sensor and actuator fields of P: noise sigmas, elevator lag, rate limits per step."""
    act, dt, model = s["actuators"], s["dt"], model_of(s)
    bandwidth = act[f"{model.loop.lagged_input}_bandwidth"]
    return {"noise_sigma": [s["noise"][c] for c in noise_channels(model)],
            "lag_gain": -math.expm1(-bandwidth * dt) if bandwidth > 0 else 1.0,
            "rate_step": [act[f"{u}_rate"] * dt for u in model.input_names],
            "grid_edge": s["rbf"]["span"] + max(s["rbf"]["width"])}


def controller_values(s: dict[str, Any], x0: np.ndarray) -> dict[str, Any]:
    """The controller's parameter fields (names of controller_param_layout)."""
    g, rbf, ref, model = s["gains"], s["rbf"], s["reference"], model_of(s)
    c = controllers.spec(s["controller"])
    robust = c.estimator
    scaled = authority_channel(model)
    factor = rate_authority(s) if robust else 1.0
    rho = np.array([r * math.sqrt(factor if i == scaled else 1.0)
                    for i, o in enumerate(model.outputs) for r in tuned(s, f"rho_{o.short}")[1]])
    values: dict[str, Any] = {
        "dt": s["dt"],
        **{f"c_{o.short}": np.asarray(tuned(s, f"c_{o.short}")[1], float)
           * (factor if i == scaled else 1.0) for i, o in enumerate(model.outputs)},
        **{f"tau_{o.short}": tuned(s, f"tau_{o.short}")[1] if o.degree > 1 else []
           for o in model.outputs},
        "damping": rho**2 / (2 * g["epsilon"]) if c.damped else 0.0,
        "use_rbf": 1.0 if c.use_rbf else 0.0,
        "gamma": tuned(s, "gamma")[1], "leak": rbf["leak"],
        # the middle of each output's step, its derivatives 0
        "z_op": [x0[i] + ref[f"d{o.state}"] / 2 if k == 0 else 0.0
                 for o, i in zip(model.outputs, model.output_indices) for k in range(o.degree)],
        "z_scale": rbf_scales(s) if robust else rbf["z_scale"], "width": rbf["width"],
        "u_min": [s["limits"][u][0] for u in model.input_names],
        "u_max": [s["limits"][u][1] for u in model.input_names],
        "det_floor": rbf["det_floor"],
        **robust_values(s["robust"] if robust else None),
        **(estimator_values(s, x0) if robust else {}),
    }
    for name, count, inputs in zip(net_names(model), rbf["centres"], net_inputs(model)):
        values[f"axes_{name}"] = grid_axes(count, len(inputs), rbf["span"])
    return values


def envelope_values(model: ModelDefinition, envelope: dict[str, Any]) -> dict[str, Any]:
    """The run vector's envelope fields from the scenario's [envelope]: a range limit's key is
    its state (envelope.V = [min, max]), an abs limit's its field (envelope.alpha_max)."""
    return {limit.field: envelope[limit.state if limit.kind == "range" else limit.field]
            for limit in model.envelope if limit.field}


def check_decoupling(s: dict[str, Any], x0: np.ndarray) -> None:
    """Refuse a start where the nominal decoupling matrix B is singular (|det B| below 1e-12 of
    the product of its row norms, Hadamard's bound): B^-1 does not exist there, the guard
    would fly on a floored determinant from the first step."""
    from .model import load_model  # the compiled model, already loaded for the trim

    B = np.atleast_2d(load_model(s["model"]).lie(x0).B)
    bound = float(np.prod(np.linalg.norm(B, axis=1)))
    if not abs(np.linalg.det(B)) > 1e-12 * bound:
        model = model_of(s)
        raise InputError(f"model {model.name!r}: its decoupling matrix B of "
                         f"({', '.join(o.state for o in model.outputs)}) is singular at the trim "
                         f"it starts from (det B = {np.linalg.det(B):.3g}): no loop can invert it")


def run_inputs(s: dict[str, Any], x0: np.ndarray, u0: np.ndarray) -> RunInputs:
    """P, run vector and structure for scenario s started at the trim (x0, u0)."""
    check_decoupling(s, x0)
    structure = structure_of(s)
    n_steps, log_every, k_switch = step_counts(s)
    ref, unc, model = s["reference"], s["uncertainty"], model_of(s)
    values = controller_values(s, x0)
    values.update({
        "p_true": unc["delta"] * np.array(unc["signs"]),
        "ref_cmd": [x0[i] + ref[f"d{o.state}"]
                    for o, i in zip(model.outputs, model.output_indices)],
        "ref_filter": [ref["a1"], ref["a0"]],
        "dist_amp": s["unmodeled"]["amplitude"], "dist_freq": s["unmodeled"]["frequency"],
        **condition_values(s),
    })
    track, dt = s["track"], s["dt"]
    osc_sample = steps(track["osc_sample"], dt)
    osc_window = round(track["osc_window"] / track["osc_sample"])
    run = pack(run_layout(model), {"k_start": 0, "k_end": n_steps, "log_end": 1,
                            "log_every": log_every, "k_switch": k_switch,
                            **envelope_values(model, s["envelope"]),
                            "noise_on": 1.0 if any(values["noise_sigma"]) else 0.0,
                            "noise_seed": s["noise"]["seed"],
                            "k_final": max(0, n_steps - steps(track["final_window"], dt)),
                            # the re-trim after the switch is not an oscillation
                            "k_osc": k_switch + steps(track["osc_settle"], dt),
                            "osc_sample": osc_sample, "osc_window": osc_window})
    return RunInputs(structure, pack(loop_param_layout(structure, model=model), values), run,
                     np.asarray(plant_start(model, structure.plant, x0), float),
                     np.asarray(u0, float), n_steps, log_every, k_switch)
