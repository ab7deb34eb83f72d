"""Layouts of the closed loop's vectors: loop state, parameter vector, run vector, log row.

Pure data (no CasADi): the SX derivation, the C driver, the numpy reference and the Python
packing of scenarios all read the same field lists from here, so an offset is never typed twice.
Every size, name and doc is a function of the model definition (its outputs, inputs, loop needs
and envelope); the structure (centres per RBF net, logged rows) is what changes the generated
code; every other number is a runtime input in the parameter vector.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import asdict, dataclass

from .model_def import Limit, LoopSpec, ModelDefinition, ModelDefinitionError, Output
from .model_def import output_unit  # noqa: F401 (the loop's emitters import it from here)
from .models import DEFAULT_MODEL

#: The RBF-DSC design flies a square model of 1 to MAX_CHANNELS outputs (u = B^-1 (...)).
MAX_CHANNELS = 3


def no_loop_reason(model: ModelDefinition) -> str:
    """Why a model without a LoopSpec is not flown: its decoupling matrix, when an input enters
    none of the outputs' derivatives at their relative degrees (no loop can exist), else that
    it declares none."""
    from .lie import is_identically_zero  # CasADi: only on this path
    from .terms import derive

    B = derive(model).input_matrix
    absent = [q.name for j, q in enumerate(model.inputs) if is_identically_zero(B[:, j])]
    if absent:
        tops = ", ".join(o.state + "'" * o.degree for o in model.outputs)
        return (f"model {model.name!r} cannot be flown by the RBF-DSC loop: its decoupling matrix "
                f"of ({', '.join(o.state for o in model.outputs)}) is singular, "
                f"{' and '.join(absent)} entering none of {tops}")
    return (f"model {model.name!r} has no loop (LoopSpec): it is emitted and cross-checked, no "
            "closed loop flies it")


def loop_spec(model: ModelDefinition) -> LoopSpec:
    """The model's loop needs, once its shape is the one the RBF-DSC design handles."""
    if model.loop is None:
        raise ModelDefinitionError(no_loop_reason(model))
    n_y, n_u = len(model.outputs), model.n_inputs
    if n_y != n_u or not 1 <= n_y <= MAX_CHANNELS:
        raise ModelDefinitionError(f"the RBF-DSC loop needs as many outputs as inputs (1 to "
                                   f"{MAX_CHANNELS}); model {model.name!r} has {n_y} outputs and "
                                   f"{n_u} inputs")
    total = sum(model.channel_sizes)
    if total > model.n_states:
        raise ModelDefinitionError(f"model {model.name!r}: its relative degrees sum to {total}, "
                                   f"above its {model.n_states} states (no loop can exist)")
    return model.loop


# names of the loop's parts, per model -------------------------------------------------------
def chains(model: ModelDefinition) -> tuple[tuple[int, ...], ...]:
    """Per output, the indices of its channel states y, y', ..., y^(r-1) in z (r: its degree)."""
    out, base = [], 0
    for o in model.outputs:
        out.append(tuple(range(base, base + o.degree)))
        base += o.degree
    return tuple(out)


def net_names(model: ModelDefinition) -> tuple[str, ...]:
    """One RBF net per surface (seed eq. 7): v1, v2, v3, h1, ... (output short name, index)."""
    return tuple(f"{o.short}{k + 1}" for o in model.outputs for k in range(o.degree))


def net_inputs(model: ModelDefinition) -> tuple[tuple[int, ...], ...]:
    """Indices into z of each net's inputs: net 1 of a chain reads its first state, net k >= 2
    states k-2 and k-1 (f_v1(x1), f_v2(x1, x2), ...)."""
    return tuple((c[0],) if k == 0 else (c[k - 1], c[k]) for c in chains(model)
                 for k in range(len(c)))


def net_channels(model: ModelDefinition) -> tuple[int, ...]:
    """The output channel each net belongs to."""
    return tuple(i for i, o in enumerate(model.outputs) for _ in range(o.degree))


def channel_state_names(model: ModelDefinition) -> tuple[str, ...]:
    """z = (V, V_d1, V_d2, h, h_d1, ...): each output and its derivatives up to degree - 1."""
    return tuple(o.state if k == 0 else f"{o.state}_d{k}" for o in model.outputs
                 for k in range(o.degree))


def noise_channels(model: ModelDefinition) -> tuple[str, ...]:
    """Measured states that can carry sensor noise, in the noise vector's order."""
    return loop_spec(model).noise_states


def lagged_index(model: ModelDefinition) -> int:
    """Index of the input behind the first-order actuator lag."""
    return model.input_names.index(loop_spec(model).lagged_input)


def actuator_slots(model: ModelDefinition) -> tuple[tuple[str, int], ...]:
    """The actuator state's entries: ("last", j) the last input j applied, ("lag", j) the lag
    state of the lagged input, just before its last applied value."""
    lag = lagged_index(model)
    return tuple(slot for j in range(model.n_inputs)
                 for slot in ((("lag", j), ("last", j)) if j == lag else (("last", j),)))


def authority_channel(model: ModelDefinition) -> int:
    """The channel whose gains the robust controller's authority scale sigma multiplies (the
    last: altitude, whose input is the lagged elevator)."""
    return len(model.outputs) - 1


def step_metrics(model: ModelDefinition) -> tuple[str, ...]:
    """Per-step outputs of the step function that the driver accumulates into the metrics.

    u_v, u_h (before allocation and saturation) are finite exactly when the controller state
    the step started from is (every weight and filter reaches them), so the driver checks those
    and the plant and reference states instead of all of the loop state."""
    ys, us = [o.state for o in model.outputs], model.input_names
    return (tuple(f"e_{y}" for y in ys) + us + ("b_guard",) + pseudo_controls(model)
            + tuple(f"{u}_cmd" for u in us) + tuple(f"sat_{u}" for u in us) + ("off_grid",))


def pseudo_controls(model: ModelDefinition) -> tuple[str, ...]:
    return tuple(f"u_{o.short}" for o in model.outputs)


def log_columns(model: ModelDefinition = DEFAULT_MODEL) -> tuple[str, ...]:
    """Columns of one logged row."""
    ys, us, nets = [o.state for o in model.outputs], model.input_names, net_names(model)
    return (("t",) + model.state_names + tuple(f"{y}_ref" for y in ys) + tuple(f"e_{y}" for y in ys)
            + us + tuple(f"{u}_cmd" for u in us) + pseudo_controls(model)
            + tuple(f"rbf_{n}" for n in nets)
            + tuple(f"true_{n}" for n in nets)
            + tuple(f"wnorm_{n}" for n in nets)
            + tuple(f"L_{o.short}" for o in model.outputs)
            + tuple(f"W_{o.short}" for o in model.outputs) + ("b_guard",))


def summary_fields(model: ModelDefinition) -> tuple[str, ...]:
    """Accumulators of the rollout driver over every step (not the log): an input and an
    output, so a run split into chunks (for a progress bar) gives the same numbers as one call.
    The oscillation measure (osc_*) is of the lagged input."""
    ys, us = [o.state for o in model.outputs], model.input_names
    return (("steps_done", "rows", "status", "fail_step")
            + tuple(f"sum_e_{y}2" for y in ys) + tuple(f"sum_e_{y}2_after" for y in ys)
            + ("steps_after",)
            + tuple(f"max_abs_{y}" for y in ys) + tuple(f"max_abs_{y}_after" for y in ys)
            + tuple(f"tv_{u}" for u in us) + ("guard_steps",) + tuple(f"last_{u}" for u in us)
            + tuple(f"sat_{u}_steps" for u in us) + ("off_grid_steps",)
            + tuple(f"max_abs_{y}_final" for y in ys)
            + ("osc_phase", "osc_last", "osc_tv", "osc_count", "osc_max", "osc_windows"))


def envelope_checks(model: ModelDefinition) -> tuple[Limit, ...]:
    """The envelope's limits in the order the driver checks them (their codes)."""
    return tuple(sorted(model.envelope, key=lambda limit: limit.code))


def status_texts(model: ModelDefinition) -> dict[int, str]:
    """Status codes of the driver: 0 ok, 1 non-finite state, then each limit's."""
    return {0: "ok", 1: "non-finite state",
            **{limit.code: limit.status for limit in envelope_checks(model)}}


@dataclass(frozen=True)
class Structure:
    """What is compiled into the closed loop: centres per net, the log buffer's rows, the
    lengths of the transport delays in steps (their buffers are part of the loop state),
    whether the measurement carries noise (without, the controller reads the plant state itself,
    and the loop computes exactly what it did before noise existed) and whether the controller
    estimates p online (rbf-dsc-robust: its model terms are evaluated at the estimate, with p as
    an input of the compiled terms; without, they are the nominal terms, p = 0 folded in).
    The centres' defaults are the default model's nets; check_structure(s, model) checks them
    against a model's nets (every layout function does). plant: the model the loop's plant
    integrates when it is not the one the controller is derived from (a builtin name or a model
    file's path, with the design model's states, inputs and parameters); "" for the same."""

    centres: tuple[int, ...] = (9, 25, 25, 9, 25, 25, 25)
    log_rows: int = 4001
    delay_measurement: int = 0
    delay_command: int = 0
    noise: bool = False
    estimator: bool = False
    plant: str = ""

    def __post_init__(self) -> None:
        if not self.centres or min(self.centres) < 1:
            raise ValueError(f"centres must be positive counts, got {self.centres}")
        if self.log_rows < 2:
            raise ValueError(f"log_rows must be at least 2, got {self.log_rows}")
        if min(self.delay_measurement, self.delay_command) < 0:
            raise ValueError("delays must be whole numbers of steps >= 0, got "
                             f"{self.delay_measurement}, {self.delay_command}")

    def digest(self) -> str:
        fields = asdict(self)
        if not self.plant:  # the digest structures had before a plant could differ
            del fields["plant"]
        return hashlib.sha256(json.dumps(fields, sort_keys=True).encode()).hexdigest()


DEFAULT_STRUCTURE = Structure()
#: Centres of a net in the default structure, by its number of inputs: 9 on one axis, 5 x 5.
DEFAULT_CENTRES = {1: 9, 2: 25}


def default_structure(model: ModelDefinition) -> Structure:
    """The default structure of model's nets (DEFAULT_STRUCTURE for the builtin vehicle's)."""
    return Structure(centres=tuple(DEFAULT_CENTRES[len(ins)] for ins in net_inputs(model)))


def check_structure(s: Structure, model: ModelDefinition) -> None:
    """s's centres fit the model's nets: one count per net, a square grid for a two-input net."""
    names, inputs = net_names(model), net_inputs(model)
    if len(s.centres) != len(names):
        raise ValueError(f"centres must be {len(names)} positive counts (the nets of model "
                         f"{model.name!r}), got {s.centres}")
    for name, count, ins in zip(names, s.centres, inputs):
        if len(ins) == 2 and math.isqrt(count) ** 2 != count:
            raise ValueError(f"net {name} has two inputs: its {count} centres must form a "
                             "square grid (a perfect square)")


def axis_points(count: int, n_inputs: int) -> int:
    """Grid points per axis of a net with count centres (a tensor grid over its inputs)."""
    return count if n_inputs == 1 else math.isqrt(count)


@dataclass(frozen=True)
class Field:
    name: str
    size: int
    doc: str


class Layout:
    """An ordered list of named fields packed into one flat vector."""

    def __init__(self, fields: list[Field]) -> None:
        self.fields = tuple(fields)
        self.offsets: dict[str, int] = {}
        offset = 0
        for f in self.fields:
            self.offsets[f.name] = offset
            offset += f.size
        self.size = offset
        self.sizes = {f.name: f.size for f in self.fields}

    def slice(self, name: str) -> slice:
        start = self.offsets[name]
        return slice(start, start + self.sizes[name])


# docs in the paper's notation --------------------------------------------------------------
def _span(names: list[str]) -> str:
    """c1..c3 for a run of more than two symbols, else the symbols listed."""
    return ", ".join(names) if len(names) <= 2 else f"{names[0]}..{names[-1]}"


def _mark(i: int, o: Output, sep: str = "") -> str:
    """The channel letter of channel i's symbols: none for the first (the paper's x2d, c1,
    tau2), the output's short name for the others (h2d, ch1, tau_h2)."""
    return "" if i == 0 else sep + o.short


def _listed(quantities, units: bool = False) -> str:
    return ", ".join(f"{q.name} [{q.unit}]" if units else q.name for q in quantities)


def gain_symbol(model: ModelDefinition, i: int) -> str:
    """b22: the entry of B coupling channel i and its own input (the 2x2 allocation's pairing)."""
    return f"b{i + 1}{i + 1}"


@dataclass(frozen=True)
class LoopNames:
    """Every name the closed loop's files give one model: what the runtime loads."""

    prefix: str  # "ahv": of every C identifier
    PREFIX: str  # "AHV": of every macro
    closed_loop: str  # basename of the closed loop's .c/.h: "ahv_closed_loop"
    controller: str  # basename of the controller's .c/.h: "ahv_controller"
    batch: str  # basename of the lane-batched rollout: "ahv_closed_loop_batch"
    step: str  # "ahv_cl_step"
    log: str  # "ahv_cl_log"
    init: str  # "ahv_cl_init"
    terms: str  # "ahv_cl_terms"
    rollout: str  # "ahv_cl_rollout"
    ctrl_step: str  # "ahv_ctrl_step"
    ctrl_init: str  # "ahv_ctrl_init"
    batch_rollout: str  # "ahv_clb_rollout"


def loop_names(model: ModelDefinition = DEFAULT_MODEL) -> LoopNames:
    """The basenames and function names the closed-loop emission gives model."""
    p = model.prefix
    return LoopNames(prefix=p, PREFIX=p.upper(), closed_loop=f"{p}_closed_loop",
                     controller=f"{p}_controller", batch=f"{p}_closed_loop_batch",
                     step=f"{p}_cl_step", log=f"{p}_cl_log", init=f"{p}_cl_init",
                     terms=f"{p}_cl_terms", rollout=f"{p}_cl_rollout",
                     ctrl_step=f"{p}_ctrl_step", ctrl_init=f"{p}_ctrl_init",
                     batch_rollout=f"{p}_clb_rollout")


# layouts -----------------------------------------------------------------------------------
def controller_state_layout(s: Structure, *, model: ModelDefinition = DEFAULT_MODEL) -> Layout:
    """The controller's own state: DSC filter outputs, estimates, RBF weights."""
    loop_spec(model)
    check_structure(s, model)
    ys = model.outputs
    fields = [Field(f"filters_{o.short}", o.degree - 1, "DSC filter outputs " + ", ".join(
        f"{_mark(i, o) or 'x'}{k}d" for k in range(2, o.degree + 1)) + f" ({o.label} channel)")
        for i, o in enumerate(ys)]
    fields.append(Field("gain_est", len(ys), "input-gain estimates "
                        + ", ".join(f"kappa_{o.short}" for o in ys) + " (1 = the nominal B)"))
    if s.estimator:
        a = ys[authority_channel(model)]
        fields += [Field("p_hat", model.n_params, f"online estimate of p ({_listed(model.params)})"),
                   Field("x_hat", model.n_states, "the estimator's state predictor (units of x)"),
                   Field("authority", 1, f"{a.label} gain scale sigma_{a.short} in (0, 1] (1: the "
                                         "tuned gains)"),
                   Field("x_obs", model.n_states, "the observer's state: what the law reads where "
                                                  "obs_gain is on"),
                   Field("cmd_last", model.n_inputs, "the commands of the last sample (the "
                                                     "centre of the rate window, cmd_window)")]
    fields += [Field(f"theta_{n}", c, f"RBF weights of net {n}")
               for n, c in zip(net_names(model), s.centres)]
    return Layout(fields)


def loop_state_layout(s: Structure, *, model: ModelDefinition = DEFAULT_MODEL) -> Layout:
    """The whole loop's state: plant, reference filters, then the controller state."""
    n_x, n_u = model.n_states, model.n_inputs
    lag = model.inputs[lagged_index(model)]
    act = [f"{lag.doc} lag state" if kind == "lag" else f"last {model.input_names[j]} applied"
           for kind, j in actuator_slots(model)]
    fields = [Field("x", n_x, "plant state " + ", ".join(model.state_names)),
              Field("ref", 2 * len(model.outputs), "filtered reference "
                    + ", ".join(f"{o.state}_d, {o.state}_d'" for o in model.outputs)),
              Field("act", len(act), "actuators: " + ", ".join(act))]
    if s.delay_measurement:
        fields.append(Field("meas_buf", n_x * s.delay_measurement,
                            "true plant states of the last steps, newest first (measurement delay)"))
    if s.delay_command:
        fields.append(Field("cmd_buf", n_u * s.delay_command,
                            "commands of the last steps, newest first (command delay)"))
    if s.estimator and s.delay_measurement:
        fields.append(Field("u_buf", n_u * s.delay_measurement,
                            "plant inputs of the last steps, newest first: the estimator pairs "
                            "the delayed measurement with the input applied then"))
    return Layout(fields + list(controller_state_layout(s, model=model).fields))


def controller_param_layout(s: Structure, *, model: ModelDefinition = DEFAULT_MODEL) -> Layout:
    """Runtime inputs of the controller: gains, RBF centres and widths, limits."""
    loop_spec(model)
    check_structure(s, model)
    ys, names, n_z = model.outputs, net_names(model), len(channel_state_names(model))
    fields = [Field("dt", 1, "controller sample time [s] (Euler step of filters and weights)")]
    fields += [Field(f"c_{o.short}", o.degree, "surface gains " + _span(
        [f"c{_mark(i, o)}{k}" for k in range(1, o.degree + 1)])) for i, o in enumerate(ys)]
    fields += [Field(f"tau_{o.short}", o.degree - 1, "DSC filter time constants " + _span(
        [f"tau{_mark(i, o, '_')}{k}" for k in range(2, o.degree + 1)]) + " [s]")
        for i, o in enumerate(ys)]
    fields += [
        Field("damping", len(names), "nonlinear damping gains rho_i^2 / (2 eps), per surface"),
        Field("use_rbf", 1, "1: RBF terms and adaptation on; 0: off (traditional DSC)"),
        Field("gamma", len(names), "adaptation gains Gamma_i (Gamma_i = gamma_i I)"),
        Field("leak", len(names), "sigma-modification eta_i of the adaptive laws"),
        Field("z_op", n_z, "operating point of the channel states (RBF input normalisation)"),
        Field("z_scale", n_z, "scale of the channel states (RBF input normalisation)"),
        Field("width", len(names), "Gaussian widths b_i (normalised units)"),
    ]
    # Centres form a tensor grid per net: centre (a, b) of a two-input net is (axis1[a], axis2[b]),
    # numbered a * n + b. The Gaussian then factors per axis, exp(-|z - c|^2 / 2b^2) =
    # exp(-(z1 - c1)^2 / 2b^2) exp(-(z2 - c2)^2 / 2b^2): 2 n exponentials instead of n^2.
    fields += [Field(f"axes_{n}", axis_points(c, len(ins)) * len(ins),
                     f"grid axes of net {n}: the coordinates of axis 1, then of axis 2")
               for n, c, ins in zip(names, s.centres, net_inputs(model))]
    inputs = _listed(model.inputs, units=True)
    fields += [
        Field("u_min", model.n_inputs, f"lower input limits {inputs}"),
        Field("u_max", model.n_inputs, f"upper input limits {inputs}"),
        Field("det_floor", 1, "B guard: |det B| is floored at det_floor * ||B||_F^2"),
        # the robust controller's tools (docs/closed-loop.md, "Robust adaptation"); all off = 0
        Field("theta_max", len(names), "weight norm bounds of the smooth projection; 0: none"),
        Field("proj_eps", 1, "projection band: it acts from |theta| = theta_max / sqrt(1 + eps)"),
        Field("dead_zone", len(names), "no adaptation of net i while |s_i| < dead_zone[i]"),
        Field("sat_hold", 1, "1: a channel's nets do not adapt while its input is at a limit"),
        Field("priority", 1, "1: with one input at a limit, the other is solved from its own row"),
        Field("kappa_rate", len(ys), "adaptation rates of the input-gain estimates; 0: kappa "
                                     "stays 1"),
        Field("kappa_range", 2, "projection of both input-gain estimates onto [min, max]"),
    ]
    if s.estimator:
        i = authority_channel(model)
        a, b, lag = ys[i], gain_symbol(model, i), model.inputs[lagged_index(model)]
        sigma = f"sigma_{a.short}"
        fields += [
            Field("est_rate", 1, "adaptation gain of the p estimate [1/s]; 0: p_hat stays 0"),
            Field("est_bandwidth", 1, "gain of the state predictor's correction [rad/s]"),
            Field("est_weight", model.n_states, "weight of each state's prediction error "
                                                "(1/scale^2; 0: unused)"),
            Field("est_box", 1, "projection of the estimate onto |p_hat_i| <= est_box"),
            Field("est_gate", 1, f"p_hat holds while the {lag.doc}'s input differs from its "
                                 f"command by more than this [{lag.unit}]; 0: never"),
            Field("authority_ref", 1, f"{b} the {a.label} gains are tuned for (nominal, at the "
                                      f"initial trim) [{output_unit(model, i, a.degree)}/"
                                      f"{model.inputs[i].unit}]"),
            Field("authority_law", 2, f"{sigma} target = clip(({b}(p_hat) / ref)^exponent, "
                                      "floor, 1): exponent (0: off), floor"),
            Field("authority_boost", 2, f"the {a.label} gains times 1 + (ratio - 1) w^exponent "
                                        f"over {sigma}'s, w = ({sigma} - floor) / (1 - floor) "
                                        "in [0, 1]: ratio (1: off), exponent"),
            Field("authority_rate", 2, f"rates at which {sigma} moves to its target, down, up "
                                       "[1/s]"),
            Field("limit_authority", 3, f"{sigma} target <= [0] while the {lag.doc} command is "
                                        f"at a position limit, <= [2] while the {lag.doc}'s "
                                        "input differs from its command by more than [1] "
                                        f"{lag.unit} (0: off)"),
            Field("obs_gain", model.n_states, "observer gain per state [rad/s]; 0: the law reads "
                                              "the measurement of that state"),
            Field("delay_predict", 1, "1: the law reads the state carried over the measurement "
                                      "delay by the model (with a delay in the structure)"),
            Field("cmd_window", model.n_inputs, "largest change per sample of each command "
                                                "(a rate limit the allocation treats as a moving "
                                                "position limit around cmd_last); 0: none"),
        ]
    return Layout(fields)


def loop_param_layout(s: Structure, *, model: ModelDefinition = DEFAULT_MODEL) -> Layout:
    """Runtime inputs of the whole loop: the controller's, then plant and reference."""
    spec = loop_spec(model)
    lag = model.inputs[lagged_index(model)]
    commanded = " and ".join(f"{o.state} [{output_unit(model, i)}]"
                             for i, o in enumerate(model.outputs))
    fields = list(controller_param_layout(s, model=model).fields) + [
        Field("p_true", model.n_params, f"true uncertainty once switched on "
                                        f"({_listed(model.params)})"),
        Field("ref_cmd", len(model.outputs), f"commanded {commanded} (step inputs of the "
                                             "reference filters)"),
        Field("ref_filter", 2, "reference filter y'' + a1 y' + a0 y = a0 cmd: a1 [1/s], a0 [1/s^2]"),
        Field("dist_amp", len(spec.disturbance), "unmodeled additive terms on "
                                                 + spec.disturbance_doc),
        Field("dist_freq", len(spec.disturbance), "their angular frequencies [rad/s]"),
        Field("noise_sigma", len(spec.noise_states), "standard deviations of the measurement "
                                                     "noise on " + ", ".join(spec.noise_states)
                                                     + " (SI)"),
        Field("lag_gain", 1, f"{lag.doc} lag per step 1 - exp(-bandwidth dt); 1: no lag"),
        Field("rate_step", model.n_inputs, "largest change per step of "
                                           f"{', '.join(model.input_names)}; 0: no rate limit"),
        Field("grid_edge", 1, "|zt_j| beyond this counts as an RBF input off its grid"),
    ]
    return Layout(fields)


def terms_layout(model: ModelDefinition = DEFAULT_MODEL) -> Layout:
    """The nominal terms the law reads at x: z, the drift per channel, B column-major."""
    n_y = len(model.outputs)
    return Layout([Field("z", len(channel_state_names(model)), "channel states"),
                   Field("f", n_y, "drift terms " + ", ".join(f"f_{o.short}" for o in model.outputs)),
                   Field("B", n_y * model.n_inputs, "input matrix, column-major")])


def run_layout(model: ModelDefinition = DEFAULT_MODEL) -> Layout:
    """The run vector of the compiled rollout (what the driver, not the step, needs): the
    envelope's runtime limits among the counts, in the envelope's order; the oscillation
    measure samples the lagged input."""
    envelope = [Field(limit.field, 2 if limit.kind == "range" else 1, limit.doc)
                for limit in model.envelope if limit.kind != "positive"]
    return Layout([
        Field("k_start", 1, "first step of this call (0, or where the previous chunk stopped)"),
        Field("k_end", 1, "step at which this call stops"),
        Field("log_end", 1, "1: also log the row at k_end (the last chunk of a run)"),
        Field("log_every", 1, "log one row every this many steps (row 0 is the initial state)"),
        Field("k_switch", 1, "first step at which p_true applies"),
        *envelope,
        Field("noise_on", 1, "1: draw measurement noise each step (0: the noise input is zero)"),
        Field("noise_seed", 1, "seed of the noise, a whole number in [0, 2^53]"),
        Field("k_final", 1, "first step of the final window (lost-track check)"),
        Field("k_osc", 1, "first step of the oscillation windows (after the switch)"),
        Field("osc_sample", 1, f"steps between samples of {loop_spec(model).lagged_input} in "
                               "the oscillation measure"),
        Field("osc_window", 1, "samples per oscillation window"),
    ])
