"""The numpy reference loop's tables: the emitted Python print of the model (its plant), where
each field sits in xi and P for a structure (Indices), P unpacked (Params), and the RBF features.
No CasADi: a builtin model's print is read from its committed folder."""

from __future__ import annotations

import functools
import importlib.util
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType

import numpy as np

from ..compiled.sources import emitted_folder  # a builtin model's without CasADi
from ..derive.loop_layout import (Structure, actuator_slots, chains, lagged_index, loop_param_layout, loop_state_layout,
                                 net_inputs, net_names, noise_channels, step_metrics)
from ..derive.model_def import ModelDefinition
from ..derive.models import DEFAULT
from ..derive.models import load as load_definition
from ..derive.plant_map import check_plant, state_map_function

#: What the emitted Python model raises where the C would return inf or nan.
ARITHMETIC_FAULTS = (ZeroDivisionError, OverflowError, ValueError)


def load_model_module(definition: ModelDefinition, folder: Path) -> ModuleType:
    """Import <prefix>_model_py.py by path: it is a generated file, not a package module."""
    name = f"{definition.prefix}_model_py"
    path = folder / f"{name}.py"
    spec = importlib.util.spec_from_file_location(name, path)
    if spec is None or spec.loader is None:
        raise ImportError(f"cannot load the emitted Python model {path}")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@dataclass(frozen=True)
class Plant:
    """The emitted Python model of one definition and the sizes and indices the loop reads."""

    definition: ModelDefinition
    dynamics: Callable  # the controller's model (its predictor, its estimator)
    lie: Callable
    jac_p: Callable
    nominal: tuple[float, ...]  # p = 0: all the controller ever sees
    outputs: tuple[int, ...]  # state index of each tracked output
    degrees: tuple[int, ...]  # relative degree of each output: its chain's length
    #: per additive disturbance component, (state index, sign) of the entries it enters
    disturbance: tuple[tuple[tuple[int, float], ...], ...]
    lagged: int  # index of the input behind the actuator lag (the AHV: delta_e)
    slots: tuple[tuple[str, int], ...]  # the actuator state's entries (loop_layout.actuator_slots)
    truth: Callable  # what the plant integrates: dynamics, or the structure's plant model's
    #: the controller's model's state from the plant's, when the plant's states differ (its
    #: state_map, evaluated by CasADi: only on that path); None: the plant's state itself
    read: Callable | None = None

    def design_state(self, x: list[float]) -> list[float]:
        """x, or the design's state the state_map computes from the plant's x."""
        return x if self.read is None else self.read(x).elements()

    @property
    def n_x(self) -> int:
        return self.definition.n_states


@functools.lru_cache(maxsize=None)
def plant_of(model_name: str = DEFAULT, plant_name: str = "") -> Plant:
    d = load_definition(model_name)
    module = load_model_module(d, emitted_folder(model_name))
    functions = {n: getattr(module, f"{d.prefix}_{n}") for n in ("dynamics", "lie",
                                                                 "dynamics_jac_p")}
    truth, read = functions["dynamics"], None
    if plant_name:
        plant = load_definition(plant_name)
        check_plant(d, plant)
        truth = getattr(load_model_module(plant, emitted_folder(plant_name)),
                        f"{plant.prefix}_dynamics")
        if plant.state_names != d.state_names:
            read = state_map_function(d, plant)
    return Plant(d, functions["dynamics"], functions["lie"], functions["dynamics_jac_p"],
                  (0.0,) * d.n_params, d.output_indices, d.channel_sizes,
                  tuple(tuple((d.state_index(n), sign) for n, sign in component)
                        for component in d.loop.disturbance),
                  lagged_index(d), actuator_slots(d), truth, read)


class Indices:
    """Where each field sits in xi and P for one structure, plus the stacked-RBF bookkeeping.

    All nets are evaluated as one array of centres (the order of the theta blocks), so a step
    costs a handful of numpy calls, not one set per net.
    """

    def __init__(self, structure: Structure, model_name: str) -> None:
        self.plant = plant_of(model_name, structure.plant)
        model = self.plant.definition
        self.net_names, self.net_inputs = net_names(model), net_inputs(model)
        self.n_noise, self.n_metrics = len(noise_channels(model)), len(step_metrics(model))
        xl = loop_state_layout(structure, model=model)
        pl = loop_param_layout(structure, model=model)
        self.n_xi, self.n_p = xl.size, pl.size
        self.x, self.ref, self.act = xl.slice("x"), xl.slice("ref"), xl.slice("act")
        self.delay_meas, self.delay_cmd = structure.delay_measurement, structure.delay_command
        self.noise = structure.noise
        self.meas_buf = xl.slice("meas_buf") if self.delay_meas else slice(0, 0)
        self.cmd_buf = xl.slice("cmd_buf") if self.delay_cmd else slice(0, 0)
        self.u_buf = (xl.slice("u_buf") if structure.estimator and self.delay_meas
                      else slice(0, 0))
        self.filters = tuple(xl.slice(f"filters_{o.short}") for o in model.outputs)
        self.spans = tuple(slice(c[0], c[-1] + 1) for c in chains(model))  # each chain's nets
        self.gain_est = xl.slice("gain_est")
        self.estimator = structure.estimator
        self.p_hat, self.x_hat, self.authority, self.x_obs, self.cmd_last = (
            (xl.slice("p_hat"), xl.slice("x_hat"), xl.slice("authority"), xl.slice("x_obs"),
             xl.slice("cmd_last")) if self.estimator else (slice(0, 0),) * 5)
        self.theta = np.r_[tuple(xl.slice(f"theta_{n}") for n in self.net_names)]  # in order
        self.p = {f.name: pl.slice(f.name) for f in pl.fields}
        counts = np.array(structure.centres)
        self.net_of_row = np.repeat(np.arange(len(self.net_names)), counts)
        self.starts = np.concatenate(([0], np.cumsum(counts)[:-1]))
        # inputs[r, j]: index into the padded normalised state (the n_z channel states, then a 0
        # that pads single-input nets, whose padded centre coordinate is 0 too)
        self.n_z = sum(self.plant.degrees)
        self.n_pad = max(len(ins) for ins in self.net_inputs)
        self.inputs = np.array([ins + (self.n_z,) * (self.n_pad - len(ins))
                                for ins, count in zip(self.net_inputs, structure.centres)
                                for _ in range(count)])


@functools.lru_cache(maxsize=None)
def indices_of(structure: Structure, model_name: str = DEFAULT) -> Indices:
    return Indices(structure, model_name)


@dataclass(frozen=True)
class Params:
    """P unpacked once per run: Python floats for the scalar laws, per-centre arrays for nets."""

    dt: float
    c: list[list[float]]  # per output: its surface gains
    tau: list[list[float]]  # per output: its DSC filter time constants
    damping: list[float]
    use_rbf: float
    z_op: np.ndarray
    z_scale: np.ndarray
    centres: np.ndarray  # (n_centres, n_pad), padded with 0
    two_b2: np.ndarray  # 2 b_i^2, per centre
    u_min: list[float]
    u_max: list[float]
    det_floor: float
    p_true: list[float]
    ref_cmd: list[float]
    a1: float
    a0: float
    dist_amp: list[float]
    dist_freq: list[float]
    noise_sigma: list[float]
    lag_gain: float
    rate_step: list[float]
    grid_edge: float
    net_rate: list[float]  # use_rbf * gamma_i, per net
    net_leak: list[float]
    theta_max: list[float]
    proj_eps: float
    dead_zone: list[float]
    sat_hold: bool
    priority: bool
    kappa_rate: list[float]
    kappa_range: list[float]
    # the estimator and authority schedule (a structure with the estimator; else unused)
    est_rate: float
    est_bandwidth: float
    est_weight: np.ndarray
    est_box: float
    est_gate: float
    authority_ref: float
    authority_law: list[float]
    authority_boost: list[float]
    authority_rate: list[float]
    limit_authority: list[float]
    obs_gain: list[float]
    delay_predict: bool
    cmd_window: list[float]


def params_of(P: np.ndarray, structure: Structure, model_name: str = DEFAULT) -> Params:
    idx = indices_of(structure, model_name)
    P = np.asarray(P, dtype=float)
    if P.shape != (idx.n_p,):
        raise ValueError(f"P must have shape ({idx.n_p},) for {structure}, got {P.shape}")
    field = {name: P[s] for name, s in idx.p.items()}
    centres = np.zeros((len(idx.inputs), idx.n_pad))
    for n, ins, start, count in zip(idx.net_names, idx.net_inputs, idx.starts, structure.centres):
        centres[start:start + count, :len(ins)] = grid_centres(field[f"axes_{n}"], len(ins))
    use_rbf = float(field["use_rbf"][0])
    width = field["width"][idx.net_of_row]
    absent = np.zeros(idx.plant.n_x)  # estimator fields of a structure without one
    est = {name: field.get(name, absent) for name in (
        "est_rate", "est_bandwidth", "est_weight", "est_box", "est_gate", "authority_ref",
        "authority_law", "authority_boost", "authority_rate", "limit_authority", "obs_gain",
        "delay_predict", "cmd_window")}
    return Params(
        dt=float(field["dt"][0]),
        c=[field[f"c_{o.short}"].tolist() for o in idx.plant.definition.outputs],
        tau=[field[f"tau_{o.short}"].tolist() for o in idx.plant.definition.outputs],
        damping=field["damping"].tolist(), use_rbf=use_rbf,
        z_op=field["z_op"].copy(), z_scale=field["z_scale"].copy(), centres=centres,
        two_b2=2.0 * (width * width), u_min=field["u_min"].tolist(),
        u_max=field["u_max"].tolist(), det_floor=float(field["det_floor"][0]),
        p_true=field["p_true"].tolist(), ref_cmd=field["ref_cmd"].tolist(),
        a1=float(field["ref_filter"][0]), a0=float(field["ref_filter"][1]),
        dist_amp=field["dist_amp"].tolist(), dist_freq=field["dist_freq"].tolist(),
        noise_sigma=field["noise_sigma"].tolist(), lag_gain=float(field["lag_gain"][0]),
        rate_step=field["rate_step"].tolist(), grid_edge=float(field["grid_edge"][0]),
        net_rate=(use_rbf * field["gamma"]).tolist(), net_leak=field["leak"].tolist(),
        theta_max=field["theta_max"].tolist(), proj_eps=float(field["proj_eps"][0]),
        dead_zone=field["dead_zone"].tolist(), sat_hold=bool(field["sat_hold"][0] > 0),
        priority=bool(field["priority"][0] > 0), kappa_rate=field["kappa_rate"].tolist(),
        kappa_range=field["kappa_range"].tolist(),
        est_rate=float(est["est_rate"][0]), est_bandwidth=float(est["est_bandwidth"][0]),
        est_weight=est["est_weight"].copy(), est_box=float(est["est_box"][0]),
        est_gate=float(est["est_gate"][0]),
        authority_ref=float(est["authority_ref"][0]),
        authority_law=est["authority_law"][:2].tolist(),
        authority_boost=est["authority_boost"][:2].tolist(),
        authority_rate=est["authority_rate"][:2].tolist(),
        limit_authority=est["limit_authority"][:3].tolist(), obs_gain=est["obs_gain"].tolist(),
        delay_predict=bool(est["delay_predict"][0] > 0),
        cmd_window=est["cmd_window"][:idx.plant.definition.n_inputs].tolist())


def grid_centres(axes: np.ndarray, n_inputs: int) -> np.ndarray:
    """The centres (count, n_inputs) of a tensor grid from its concatenated axes, row-major:
    centre (a, b) = (axis1[a], axis2[b]) is number a * n + b."""
    per_axis = np.split(np.asarray(axes, dtype=float), n_inputs)
    mesh = np.meshgrid(*per_axis, indexing="ij")
    return np.stack([m.ravel() for m in mesh], axis=1)


def normalised(z: Sequence[float], prm: Params) -> np.ndarray:
    """zt (one per channel state) and a padding 0: the RBF inputs."""
    n_z = len(prm.z_op)
    zt = np.zeros(n_z + 1)
    zt[:n_z] = (np.asarray(z) - prm.z_op) / prm.z_scale
    return zt


def features(z: Sequence[float], prm: Params, idx: Indices) -> np.ndarray:
    """phi of all nets, stacked in theta order (seed eq. 9 on the normalised channel states)."""
    d = normalised(z, prm)[idx.inputs] - prm.centres
    return np.exp(-(d * d).sum(axis=1) / prm.two_b2)


def rbf_features(z: Sequence[float], P: np.ndarray, structure: Structure,
                 model_name: str = DEFAULT) -> np.ndarray:
    """phi_i of every net at channel states z, concatenated v1..h4 like the theta blocks."""
    return features(z, params_of(P, structure, model_name), indices_of(structure, model_name))
