"""The base scenario of a model that is not the paper's vehicle, sized from its definition.

The paper scenario (scenarios/paper.toml) holds the AHV's tuned numbers; another model's
scenario is resolved over this one instead: a step of a tenth of each output's scale, reference
filters of 1 rad/s, surface gains 3 and DSC filters of 20 steps (the error dynamics of a
feedback-linearised chain do not depend on the plant's time scales), input limits the trim's
bounds, the RBF grids scaled to the steps. Every number is overridable by a scenario file.
"""

from __future__ import annotations

from typing import Any

from ..derive.loop_layout import net_inputs, net_names
from ..derive.model_def import ModelDefinition

#: run length, sample time, reference filter (a1, a0: s^2 + 2 s + 1, 1 rad/s, critically damped)
T_FINAL, DT, FILTER = 20.0, 0.001, (2.0, 1.0)
#: the scale of a quantity the trim says nothing about (not a condition, not an unknown)
UNIT_SCALE = 1.0


def scale_of(model: ModelDefinition, name: str) -> float:
    """The size of a state or input at the operating point: its value there for a trim
    condition (when not zero), its trim bound for a trim unknown (or the state an input is
    tied to), else UNIT_SCALE."""
    t = model.trim
    tied = dict(t.tied)
    name = tied.get(name, name)
    if name in t.conditions:
        value = abs(model.operating_point[t.conditions.index(name)])
        if value > 0:
            return value
    if name in t.unknowns:
        return t.bounds[t.unknowns.index(name)]
    return UNIT_SCALE


def _limits(model: ModelDefinition, name: str) -> list[float]:
    bound = scale_of(model, name)
    return [0.0, bound] if name in model.trim.positive else [-bound, bound]


def _envelope(model: ModelDefinition) -> dict[str, Any]:
    out: dict[str, Any] = {}
    conditions = dict(zip(model.trim.conditions, model.operating_point))
    for limit in model.envelope:
        size = 10 * scale_of(model, limit.state)
        if limit.kind == "range":
            middle = conditions.get(limit.state, 0.0)
            out[limit.state] = [middle - size, middle + size]
        elif limit.kind == "abs":
            out[limit.field] = size
    return out


def base_scenario(model: ModelDefinition, key: str) -> dict[str, Any]:
    """The complete scenario of model (key: how the scenario names it, a builtin name or a
    file's path) before any scenario file."""
    ys, nets, lagged = model.outputs, net_names(model), model.loop.lagged_input
    steps = [0.1 * scale_of(model, o.state) for o in ys]
    n_nets, design_r = len(nets), 0.001
    gains: dict[str, Any] = {}
    for o in ys:
        gains[f"c_{o.short}"] = [3.0] * o.degree
    for o in ys:
        if o.degree > 1:
            gains[f"tau_{o.short}"] = [0.02] * (o.degree - 1)
    gains["epsilon"] = 1.0
    for o in ys:
        gains[f"rho_{o.short}"] = [1.0] * o.degree
    gains["design_r"] = design_r
    gamma = 1.0
    centres = [9 if len(ins) == 1 else 25 for ins in net_inputs(model)]
    last = ys[-1]
    return {
        "name": model.name, "model": key, "controller": "rbf-dsc",
        "t_final": T_FINAL, "dt": DT, "log_interval": 0.01,
        "reference": {**{f"d{o.state}": step for o, step in zip(ys, steps)},
                      "a1": FILTER[0], "a0": FILTER[1]},
        "uncertainty": {"delta": 0.0, "t_switch": T_FINAL / 2, "signs": [1.0] * model.n_params},
        "unmodeled": {"amplitude": [0.0] * len(model.loop.disturbance),
                      "frequency": [0.5] * len(model.loop.disturbance)},
        "actuators": {f"{lagged}_bandwidth": 0.0,
                      **{f"{u}_rate": 0.0 for u in model.input_names}},
        "delay": {"measurement": 0.0, "command": 0.0},
        "noise": {"seed": 0, **{n: 0.0 for n in model.loop.noise_states}},
        "track": {**{f"peak_{o.state}": 10 * s for o, s in zip(ys, steps)},
                  **{f"final_{o.state}": 0.05 * s for o, s in zip(ys, steps)},
                  "final_window": T_FINAL / 4, f"osc_{lagged}": scale_of(model, lagged),
                  "osc_line": 30.0, "osc_settle": 2.0, "osc_window": 1.0, "osc_sample": 0.01},
        "limits": {u: _limits(model, u) for u in model.input_names},
        "envelope": _envelope(model),
        "gains": gains,
        "rbf": {"centres": centres, "span": 2.0,
                "width": [0.6 if n == 9 else 0.8 for n in centres], "gamma": [gamma] * n_nets,
                "leak": [2 * design_r / gamma] * n_nets,
                "z_scale": [s for o, s in zip(ys, steps) for _ in range(o.degree)],
                "det_floor": 1e-6},
        "robust": {"theta_max": [50.0] * n_nets, "proj_eps": 0.2, "dead_zone": [0.0] * n_nets,
                   "sat_hold": True, "priority": len(ys) == 2, "follow_reference": True,
                   "scale_step": steps, "kappa_rate": [0.0] * len(ys),
                   "kappa_range": [0.2, 8.0], f"c_{last.short}": gains[f"c_{last.short}"],
                   f"rho_{last.short}": gains[f"rho_{last.short}"], "gamma": [gamma] * n_nets,
                   "estimator_rate": 0.0, "estimator_bandwidth": 10.0,
                   "estimator_scale": [0.0] * model.n_states, "estimator_box": 0.45,
                   "authority": [0.0, 0.2], "authority_boost": [1.0, 2.0],
                   "lag_boost": 0.0, "noise_boost": 0.0, "authority_knee": 1.0,
                   "authority_rate": [20.0, 0.2],
                   "limit_authority": [0.0, 0.0, 0.0], "rate_authority": 0.0,
                   "rate_floor": 0.0, "estimator_gate": 0.0, "rate_window": True,
                   "observer": [0.0] * model.n_states,
                   "process_noise": [0.0] * model.n_states,
                   "predict_delay": True,
                   **{f"tau_{o.short}": gains[f"tau_{o.short}"] for o in ys if o.degree > 1}},
    }
