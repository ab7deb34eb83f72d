"""Layouts of the closed loop's vectors: loop state, parameter vector, run vector, log row.

Pure data (no CasADi): the SX derivation, the C driver, the numpy reference and the Python
packing of scenarios all read the same field lists from here, so an offset is never typed twice.
The structure (centres per RBF net, logged rows) is what changes the generated code; every
other number is a runtime input in the parameter vector.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import asdict, dataclass

#: The seven RBF nets, their inputs (indices into the 7 nominal channel states
#: z = (V, V', V'', h, h', h'', h''')), as in seed eq. 7: f_v1(x1), f_v2(x1, x2), ...
NET_NAMES: tuple[str, ...] = ("v1", "v2", "v3", "h1", "h2", "h3", "h4")
NET_INPUTS: tuple[tuple[int, ...], ...] = ((0,), (0, 1), (1, 2), (3,), (3, 4), (4, 5), (5, 6))
CHANNEL_STATE_NAMES: tuple[str, ...] = ("V", "V_d1", "V_d2", "h", "h_d1", "h_d2", "h_d3")
VELOCITY_SURFACES, ALTITUDE_SURFACES = 3, 4
#: Measured channels that can carry sensor noise (the first five plant states, in this order).
NOISE_CHANNELS: tuple[str, ...] = ("V", "h", "gamma", "alpha", "q")


@dataclass(frozen=True)
class Structure:
    """What is compiled into the closed loop: centres per net, the log buffer's rows, the
    lengths of the transport delays in steps (their buffers are part of the loop state),
    whether the measurement carries noise (without, the controller reads the plant state itself,
    and the loop computes exactly what it did before noise existed) and whether the controller
    estimates p online (rbf-dsc-robust: its model terms are evaluated at the estimate, with p as
    an input of the compiled terms; without, they are the nominal terms, p = 0 folded in)."""

    centres: tuple[int, ...] = (9, 25, 25, 9, 25, 25, 25)
    log_rows: int = 4001
    delay_measurement: int = 0
    delay_command: int = 0
    noise: bool = False
    estimator: bool = False

    def __post_init__(self) -> None:
        if len(self.centres) != len(NET_NAMES) or min(self.centres) < 1:
            raise ValueError(f"centres must be {len(NET_NAMES)} positive counts, got {self.centres}")
        for name, count, inputs in zip(NET_NAMES, self.centres, NET_INPUTS):
            if len(inputs) == 2 and math.isqrt(count) ** 2 != count:
                raise ValueError(f"net {name} has two inputs: its {count} centres must form a "
                                 "square grid (a perfect square)")
        if self.log_rows < 2:
            raise ValueError(f"log_rows must be at least 2, got {self.log_rows}")
        if min(self.delay_measurement, self.delay_command) < 0:
            raise ValueError("delays must be whole numbers of steps >= 0, got "
                             f"{self.delay_measurement}, {self.delay_command}")

    def digest(self) -> str:
        return hashlib.sha256(json.dumps(asdict(self), sort_keys=True).encode()).hexdigest()


DEFAULT_STRUCTURE = Structure()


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


def controller_state_layout(s: Structure) -> Layout:
    """The controller's own state: DSC filter outputs, estimates, RBF weights."""
    fields = [Field("filters_v", 2, "DSC filter outputs x2d, x3d (velocity channel)"),
              Field("filters_h", 3, "DSC filter outputs h2d, h3d, h4d (altitude channel)"),
              Field("gain_est", 2, "input-gain estimates kappa_v, kappa_h (1 = the nominal B)")]
    if s.estimator:
        fields += [Field("p_hat", 6, "online estimate of p (d_m, d_S, d_rho, d_Iyy, d_cbar, d_ce)"),
                   Field("x_hat", 7, "the estimator's state predictor (units of x)"),
                   Field("authority", 1, "altitude gain scale sigma_h in (0, 1] (1: the tuned "
                                         "gains)"),
                   Field("x_obs", 7, "the observer's state: what the law reads where obs_gain "
                                     "is on")]
    fields += [Field(f"theta_{n}", c, f"RBF weights of net {n}") for n, c in zip(NET_NAMES, s.centres)]
    return Layout(fields)


def loop_state_layout(s: Structure) -> Layout:
    """The whole loop's state: plant, reference filters, then the controller state."""
    fields = [Field("x", 7, "plant state V, h, gamma, alpha, q, eta, eta_dot"),
              Field("ref", 4, "filtered reference V_d, V_d', h_d, h_d'"),
              Field("act", 3, "actuators: last eta_c applied, elevator lag state, last delta_e "
                              "applied")]
    if s.delay_measurement:
        fields.append(Field("meas_buf", 7 * s.delay_measurement,
                            "true plant states of the last steps, newest first (measurement delay)"))
    if s.delay_command:
        fields.append(Field("cmd_buf", 2 * s.delay_command,
                            "commands of the last steps, newest first (command delay)"))
    if s.estimator and s.delay_measurement:
        fields.append(Field("u_buf", 2 * s.delay_measurement,
                            "plant inputs of the last steps, newest first: the estimator pairs "
                            "the delayed measurement with the input applied then"))
    return Layout(fields + list(controller_state_layout(s).fields))


def controller_param_layout(s: Structure) -> Layout:
    """Runtime inputs of the controller: gains, RBF centres and widths, limits."""
    fields = [
        Field("dt", 1, "controller sample time [s] (Euler step of filters and weights)"),
        Field("c_v", VELOCITY_SURFACES, "surface gains c1..c3"),
        Field("c_h", ALTITUDE_SURFACES, "surface gains ch1..ch4"),
        Field("tau_v", VELOCITY_SURFACES - 1, "DSC filter time constants tau2, tau3 [s]"),
        Field("tau_h", ALTITUDE_SURFACES - 1, "DSC filter time constants tau_h2..tau_h4 [s]"),
        Field("damping", len(NET_NAMES), "nonlinear damping gains rho_i^2 / (2 eps), per surface"),
        Field("use_rbf", 1, "1: RBF terms and adaptation on; 0: off (traditional DSC)"),
        Field("gamma", len(NET_NAMES), "adaptation gains Gamma_i (Gamma_i = gamma_i I)"),
        Field("leak", len(NET_NAMES), "sigma-modification eta_i of the adaptive laws"),
        Field("z_op", 7, "operating point of the channel states (RBF input normalisation)"),
        Field("z_scale", 7, "scale of the channel states (RBF input normalisation)"),
        Field("width", len(NET_NAMES), "Gaussian widths b_i (normalised units)"),
    ]
    # Centres form a tensor grid per net: centre (a, b) of a two-input net is (axis1[a], axis2[b]),
    # numbered a * n + b. The Gaussian then factors per axis, exp(-|z - c|^2 / 2b^2) =
    # exp(-(z1 - c1)^2 / 2b^2) exp(-(z2 - c2)^2 / 2b^2): 2 n exponentials instead of n^2.
    fields += [Field(f"axes_{n}", axis_points(c, len(ins)) * len(ins),
                     f"grid axes of net {n}: the coordinates of axis 1, then of axis 2")
               for n, c, ins in zip(NET_NAMES, s.centres, NET_INPUTS)]
    fields += [
        Field("u_min", 2, "lower input limits eta_c [-], delta_e [rad]"),
        Field("u_max", 2, "upper input limits eta_c [-], delta_e [rad]"),
        Field("det_floor", 1, "B guard: |det B| is floored at det_floor * ||B||_F^2"),
        # the robust controller's tools (docs/closed-loop.md, "Robust adaptation"); all off = 0
        Field("theta_max", len(NET_NAMES), "weight norm bounds of the smooth projection; 0: none"),
        Field("proj_eps", 1, "projection band: it acts from |theta| = theta_max / sqrt(1 + eps)"),
        Field("dead_zone", len(NET_NAMES), "no adaptation of net i while |s_i| < dead_zone[i]"),
        Field("sat_hold", 1, "1: a channel's nets do not adapt while its input is at a limit"),
        Field("priority", 1, "1: with one input at a limit, the other is solved from its own row"),
        Field("kappa_rate", 2, "adaptation rates of the input-gain estimates; 0: kappa stays 1"),
        Field("kappa_range", 2, "projection of both input-gain estimates onto [min, max]"),
    ]
    if s.estimator:
        fields += [
            Field("est_rate", 1, "adaptation gain of the p estimate [1/s]; 0: p_hat stays 0"),
            Field("est_bandwidth", 1, "gain of the state predictor's correction [rad/s]"),
            Field("est_weight", 7, "weight of each state's prediction error (1/scale^2; 0: unused)"),
            Field("est_box", 1, "projection of the estimate onto |p_hat_i| <= est_box"),
            Field("authority_ref", 1, "b22 the altitude gains are tuned for (nominal, at the "
                                      "initial trim) [m/s^4/rad]"),
            Field("authority_law", 2, "sigma_h target = clip((b22(p_hat) / ref)^exponent, floor, "
                                      "1): exponent (0: off), floor"),
            Field("authority_rate", 2, "rates at which sigma_h moves to its target, down, up [1/s]"),
            Field("limit_authority", 3, "sigma_h target <= [0] while the elevator command is at "
                                        "a position limit, <= [2] while the elevator's input "
                                        "differs from its command by more than [1] rad (0: off)"),
            Field("obs_gain", 7, "observer gain per state [rad/s]; 0: the law reads the "
                                 "measurement of that state"),
            Field("delay_predict", 1, "1: the law reads the state carried over the measurement "
                                      "delay by the model (with a delay in the structure)"),
        ]
    return Layout(fields)


def loop_param_layout(s: Structure) -> Layout:
    """Runtime inputs of the whole loop: the controller's, then plant and reference."""
    fields = list(controller_param_layout(s).fields) + [
        Field("p_true", 6, "true uncertainty once switched on (d_m, d_S, d_rho, d_Iyy, d_cbar, d_ce)"),
        Field("ref_cmd", 2, "commanded V [m/s] and h [m] (step inputs of the reference filters)"),
        Field("ref_filter", 2, "reference filter y'' + a1 y' + a0 y = a0 cmd: a1 [1/s], a0 [1/s^2]"),
        Field("dist_amp", 3, "unmodeled additive terms on V' [m/s^2], gamma' [rad/s], q' [rad/s^2]"),
        Field("dist_freq", 3, "their angular frequencies [rad/s]"),
        Field("noise_sigma", len(NOISE_CHANNELS), "standard deviations of the measurement noise "
                                                  "on V, h, gamma, alpha, q (SI)"),
        Field("lag_gain", 1, "elevator lag per step 1 - exp(-bandwidth dt); 1: no lag"),
        Field("rate_step", 2, "largest change per step of eta_c, delta_e; 0: no rate limit"),
        Field("grid_edge", 1, "|zt_j| beyond this counts as an RBF input off its grid"),
    ]
    return Layout(fields)


#: The run vector of the compiled rollout (what the driver, not the step, needs).
RUN_LAYOUT = Layout([
    Field("k_start", 1, "first step of this call (0, or where the previous chunk stopped)"),
    Field("k_end", 1, "step at which this call stops"),
    Field("log_end", 1, "1: also log the row at k_end (the last chunk of a run)"),
    Field("log_every", 1, "log one row every this many steps (row 0 is the initial state)"),
    Field("k_switch", 1, "first step at which p_true applies"),
    Field("V_range", 2, "envelope: V min, max [m/s]"),
    Field("h_range", 2, "envelope: h min, max [m]"),
    Field("alpha_max", 1, "envelope: |alpha| limit [rad]"),
    Field("noise_on", 1, "1: draw measurement noise each step (0: the noise input is zero)"),
    Field("noise_seed", 1, "seed of the noise, a whole number in [0, 2^53]"),
    Field("k_final", 1, "first step of the final window (lost-track check)"),
    Field("k_osc", 1, "first step of the oscillation windows (after the switch)"),
    Field("osc_sample", 1, "steps between samples of delta_e in the oscillation measure"),
    Field("osc_window", 1, "samples per oscillation window"),
])

#: Per-step outputs of the step function that the driver accumulates into the metrics.
#: u_v, u_h (before allocation and saturation) are finite exactly when the controller state the
#: step started from is (every weight and filter reaches them), so the driver checks those two
#: and the plant and reference states instead of all of the loop state.
STEP_METRICS: tuple[str, ...] = ("e_V", "e_h", "eta_c", "delta_e", "b_guard", "u_v", "u_h",
                                 "eta_c_cmd", "delta_e_cmd", "sat_eta_c", "sat_delta_e",
                                 "off_grid")


def log_columns() -> tuple[str, ...]:
    """Columns of one logged row."""
    return (("t", "V", "h", "gamma", "alpha", "q", "eta", "eta_dot", "V_ref", "h_ref", "e_V", "e_h",
             "eta_c", "delta_e", "eta_c_cmd", "delta_e_cmd", "u_v", "u_h")
            + tuple(f"rbf_{n}" for n in NET_NAMES)
            + tuple(f"true_{n}" for n in NET_NAMES)
            + tuple(f"wnorm_{n}" for n in NET_NAMES)
            + ("L_v", "L_h", "W_v", "W_h", "b_guard"))


#: Accumulators of the rollout driver over every step (not the log): an input and an output,
#: so a run split into chunks (for a progress bar) gives the same numbers as one call.
SUMMARY_FIELDS: tuple[str, ...] = (
    "steps_done", "rows", "status", "fail_step",
    "sum_e_V2", "sum_e_h2", "sum_e_V2_after", "sum_e_h2_after", "steps_after",
    "max_abs_V", "max_abs_h", "max_abs_V_after", "max_abs_h_after",
    "tv_eta_c", "tv_delta_e", "guard_steps", "last_eta_c", "last_delta_e",
    "sat_eta_c_steps", "sat_delta_e_steps", "off_grid_steps", "max_abs_V_final", "max_abs_h_final",
    "osc_phase", "osc_last", "osc_tv", "osc_count", "osc_max", "osc_windows",
)
#: status codes of the driver
STATUS = {0: "ok", 1: "non-finite state", 2: "V <= 0", 3: "|alpha| above limit",
          4: "V outside envelope", 5: "h outside envelope"}
