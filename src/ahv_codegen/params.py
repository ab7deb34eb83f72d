"""From a resolved scenario to the flat vectors the compiled loop takes: P, run, structure.

The packing follows the layouts of derive/loop_layout.py, field by field, so an offset is never
typed here.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .derive.loop_layout import (DEFAULT_STRUCTURE, NET_INPUTS, NET_NAMES, RUN_LAYOUT, Layout,
                                 Structure, axis_points, loop_param_layout)


@dataclass(frozen=True)
class RunInputs:
    """Everything one compiled run takes, plus what it needs to report."""

    structure: Structure
    P: np.ndarray
    run: np.ndarray
    x0: np.ndarray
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


def step_counts(s: dict[str, Any]) -> tuple[int, int, int]:
    """(n_steps, log_every, k_switch) on the integer step grid."""
    n_steps = round(s["t_final"] / s["dt"])
    log_every = max(1, round(s["log_interval"] / s["dt"]))
    k_switch = round(s["uncertainty"]["t_switch"] / s["dt"])
    return n_steps, log_every, k_switch


def structure_of(s: dict[str, Any]) -> Structure:
    """The compiled structure a scenario needs: its centres, and enough log rows."""
    n_steps, log_every, _ = step_counts(s)
    rows = max(DEFAULT_STRUCTURE.log_rows, n_steps // log_every + 1)
    return Structure(centres=tuple(s["rbf"]["centres"]), log_rows=rows)


def controller_values(s: dict[str, Any], x0: np.ndarray) -> dict[str, Any]:
    """The controller's parameter fields (names of controller_param_layout)."""
    g, rbf, ref = s["gains"], s["rbf"], s["reference"]
    damped = s["controller"] == "rbf-dsc"
    rho = np.array(g["rho_v"] + g["rho_h"])
    values: dict[str, Any] = {
        "dt": s["dt"], "c_v": g["c_v"], "c_h": g["c_h"], "tau_v": g["tau_v"], "tau_h": g["tau_h"],
        "damping": rho**2 / (2 * g["epsilon"]) if damped else 0.0,
        "use_rbf": 0.0 if s["controller"] == "dsc" else 1.0,
        "gamma": rbf["gamma"], "leak": rbf["leak"],
        "z_op": [x0[0] + ref["dV"] / 2, 0, 0, x0[1] + ref["dh"] / 2, 0, 0, 0],
        "z_scale": rbf["z_scale"], "width": rbf["width"],
        "u_min": [s["limits"]["eta_c"][0], s["limits"]["delta_e"][0]],
        "u_max": [s["limits"]["eta_c"][1], s["limits"]["delta_e"][1]],
        "det_floor": rbf["det_floor"],
    }
    for name, count, inputs in zip(NET_NAMES, rbf["centres"], NET_INPUTS):
        values[f"axes_{name}"] = grid_axes(count, len(inputs), rbf["span"])
    return values


def run_inputs(s: dict[str, Any], x0: np.ndarray) -> RunInputs:
    """P, run vector and structure for scenario s started at the trim state x0."""
    structure = structure_of(s)
    n_steps, log_every, k_switch = step_counts(s)
    ref, unc, env = s["reference"], s["uncertainty"], s["envelope"]
    values = controller_values(s, x0)
    values.update({
        "p_true": unc["delta"] * np.array(unc["signs"]),
        "ref_cmd": [x0[0] + ref["dV"], x0[1] + ref["dh"]],
        "ref_filter": [ref["a1"], ref["a0"]],
        "dist_amp": s["unmodeled"]["amplitude"], "dist_freq": s["unmodeled"]["frequency"],
    })
    run = pack(RUN_LAYOUT, {"k_start": 0, "k_end": n_steps, "log_end": 1,
                            "log_every": log_every, "k_switch": k_switch,
                            "V_range": env["V"], "h_range": env["h"],
                            "alpha_max": env["alpha_max"]})
    return RunInputs(structure, pack(loop_param_layout(structure), values), run, x0,
                     n_steps, log_every, k_switch)
