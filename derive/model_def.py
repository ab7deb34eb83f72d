"""What a model is to the toolchain: one ModelDefinition, from which everything else is derived.

A model file (derive/models/<name>.py, or any file given by path) defines `MODEL`, a
ModelDefinition: the names and units of its states, inputs and uncertain parameters, its
constants table, its equations written once against a math namespace (so the same function
builds CasADi SX for emission and sympy expressions for the independent cross-check), its
outputs with their relative degrees, its trim specification, its envelope and its C prefix.
Sizes, ports, layouts, offsets, header docs and envelope checks are computed from it; no other
file types a state index or a vector length.
"""

from __future__ import annotations

import hashlib
import json
import traceback
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field, is_dataclass
from pathlib import Path
from types import SimpleNamespace
from typing import Any

from ..core.errors import InputError


class ModelDefinitionError(InputError):
    """A model definition is inconsistent (an unknown name, a duplicate, a missing equation)."""


@dataclass(frozen=True)
class Quantity:
    """One entry of the state, input or parameter vector."""

    name: str
    unit: str  # "-" for dimensionless
    doc: str = ""  # what it is, in a few words (headers print it beside the name)


@dataclass(frozen=True)
class Output:
    """A tracked output y = x[state] and the relative degree the derivation must verify."""

    state: str
    degree: int
    label: str  # "velocity": how headers and docs name the channel
    short: str  # "v": suffix of the channel's port names (yv, f_v, dv)


@dataclass(frozen=True)
class TrimSpec:
    """An equilibrium as a square root-finding problem.

    The trim point has every state zero except the `conditions` (given: the flight condition)
    and the `unknowns` (solved for, states or inputs); an input in `tied` equals the unknown
    state it names. `residual` names the states whose derivatives must vanish; the solve is
    Newton's from `guess`, and a solution counts only within `bounds` (|value| <= bound, or
    0 < value <= bound for a name in `positive`; a condition in `positive` must be above 0).
    """

    conditions: tuple[str, ...]
    unknowns: tuple[str, ...]
    residual: tuple[str, ...]
    tied: tuple[tuple[str, str], ...] = ()
    guess: tuple[float, ...] = ()
    bounds: tuple[float, ...] = ()
    positive: tuple[str, ...] = ()
    max_iter: int = 50
    step_tol: float = 1e-13
    what: str = "trim"  # how docs name it: "level-flight trim"
    conditions_label: str = "condition"  # how docs name the given values: "flight condition"
    conditions_port: str = "c"  # the given values' port of the emitted trim functions: "vh"


@dataclass(frozen=True)
class Limit:
    """One envelope check of the closed loop: a run leaving it stops with status `code`.

    kind "positive": the state must stay above 0 (no runtime value); "range": within
    [min, max] given at run time in the run vector's field `field` (2 values); "abs":
    |state| <= the run vector's `field` (1 value). The checks run in the order of their codes.
    """

    state: str
    kind: str  # "positive", "range" or "abs"
    code: int  # status code (1 is "non-finite state", 0 "ok")
    status: str  # the status text, e.g. "V outside envelope"
    field: str = ""  # run-vector field of the runtime limit values ("" for "positive")
    doc: str = ""  # the run-vector field's doc


@dataclass(frozen=True)
class PublishedTrim:
    """A trim the sources print, shown beside the model's own (ahv cruise) with the residuals
    the model's equations leave there: a check of the transcription, and a sign of what the
    model leaves out when they are not zero. values: (name, value) for the trim's conditions
    and unknowns (SI; a tied input follows its state)."""

    label: str
    values: tuple[tuple[str, float], ...]


@dataclass(frozen=True)
class LoopSpec:
    """What the RBF-DSC closed loop needs beyond the equations (None: the model is emitted and
    cross-checked, not flown)."""

    noise_states: tuple[str, ...]  # measured states that can carry sensor noise, in order
    #: per additive disturbance component (amplitude a_k, frequency w_k: a_k sin(w_k t)), the
    #: states it enters and with which sign
    disturbance: tuple[tuple[tuple[str, float], ...], ...]
    disturbance_doc: str  # "V' [m/s^2], gamma' [rad/s], q' [rad/s^2]"
    lagged_input: str  # the input behind a first-order actuator lag
    #: (m, x, c) -> {state name: its value from a plant's states x.<name>}: how the controller
    #: reads this model's states off a plant whose states differ (scenario key plant); None:
    #: only a plant with this model's states
    state_map: Callable[..., dict[str, Any]] | None = None


@dataclass(frozen=True, eq=False)
class ModelDefinition:
    """A control-affine model x' = f(x, p) + G(x, p) u and everything the toolchain needs.

    Compared and hashed by identity (eq=False): a definition is loaded once per name or file
    (derive.models.load caches it), and its constants need not be hashable.
    """

    name: str
    prefix: str  # C prefix of every emitted symbol and file: prefix_dynamics, prefix_model.c
    summary: str  # "the AHV model": what the model header says it holds
    states: tuple[Quantity, ...]
    inputs: tuple[Quantity, ...]
    params: tuple[Quantity, ...]
    constants: Any  # a frozen dataclass of numbers (nested dataclasses allowed)
    equations: Callable[..., dict[str, Any]]  # (math, x, u, p, c) -> {state name: x'}
    outputs: tuple[Output, ...]
    trim: TrimSpec
    operating_point: tuple[float, ...]  # values of trim.conditions: the nominal operating point
    envelope: tuple[Limit, ...] = ()
    loop: LoopSpec | None = None
    noun: str = "the model"  # how prose names the system: "the vehicle"
    source: str = "derive/ (model table, Lie derivatives) and templates/"
    notes: tuple[str, ...] = field(default=())
    #: pairs of parameters that enter the equations only as the product (1 + a)(1 + b): runs
    #: that differ by swapping them fly one model (a campaign counts them as one)
    products: tuple[tuple[str, str], ...] = ()
    published_trims: tuple[PublishedTrim, ...] = ()
    #: s, how long a run of a model no loop flies lasts by default (its plant FMU's default
    #: experiment); a flown model's runs last its scenario's t_final
    stop_time: float = 10.0

    def __post_init__(self) -> None:
        names = [q.name for q in self.states + self.inputs + self.params]
        duplicates = sorted({n for n in names if names.count(n) > 1})
        if duplicates:
            raise ModelDefinitionError(f"model {self.name!r}: names used twice: {duplicates}")
        if not self.prefix.isidentifier():
            raise ModelDefinitionError(f"model {self.name!r}: prefix {self.prefix!r} is not a "
                                       "C identifier")
        if not (is_dataclass(self.constants) or isinstance(self.constants, Mapping)):
            raise ModelDefinitionError(f"model {self.name!r}: constants must be a dataclass or "
                                       f"a mapping of numbers, got {type(self.constants).__name__}")
        shorts = [o.short for o in self.outputs]
        if len(set(shorts)) != len(shorts) or not all(s.isidentifier() for s in shorts):
            raise ModelDefinitionError(f"model {self.name!r}: outputs need distinct short names "
                                       f"that are identifiers (they name ports), got {shorts}")
        for o in self.outputs:
            self.state_index(o.state)
            if o.degree < 1:
                raise ModelDefinitionError(f"model {self.name!r}: output {o.state} needs a "
                                           f"relative degree >= 1, got {o.degree}")
        t = self.trim
        for n in t.conditions + t.unknowns:
            self.index_of(n)
        for n in t.residual:
            self.state_index(n)
        for given, source in t.tied:
            if given not in self.input_names or source not in t.unknowns + t.conditions:
                raise ModelDefinitionError(f"model {self.name!r}: trim tie ({given!r}, {source!r}) "
                                           "must pair an input with a trim unknown or condition")
        if not t.conditions_port.isidentifier() or t.conditions_port in ("z", "p"):
            raise ModelDefinitionError(f"model {self.name!r}: trim conditions_port "
                                       f"{t.conditions_port!r} must be an identifier other "
                                       "than z and p (the trim functions' other ports)")
        if len(t.unknowns) != len(t.residual):
            raise ModelDefinitionError(f"model {self.name!r}: trim has {len(t.unknowns)} "
                                       f"unknowns but {len(t.residual)} residuals")
        if len(t.guess) != len(t.unknowns) or len(t.bounds) != len(t.unknowns):
            raise ModelDefinitionError(f"model {self.name!r}: trim guess and bounds need one "
                                       "value per unknown")
        if len(self.operating_point) != len(t.conditions):
            raise ModelDefinitionError(f"model {self.name!r}: operating_point needs one value "
                                       "per trim condition")
        if self.loop is not None:
            for n in self.loop.noise_states:
                self.state_index(n)
            for component in self.loop.disturbance:
                for n, _sign in component:
                    self.state_index(n)
            if self.loop.lagged_input not in self.input_names:
                raise ModelDefinitionError(f"model {self.name!r} has no input "
                                           f"{self.loop.lagged_input!r} (loop.lagged_input)")
        for published in self.published_trims:
            names = sorted(n for n, _ in published.values)
            needed = sorted(t.conditions + t.unknowns)
            if names != needed:
                raise ModelDefinitionError(f"model {self.name!r}: published trim "
                                           f"{published.label!r} gives {names}, not {needed}")
        if not self.stop_time > 0:
            raise ModelDefinitionError(f"model {self.name!r}: stop_time must be above 0 s, "
                                       f"got {self.stop_time!r}")
        for limit in self.envelope:
            self.state_index(limit.state)
            if limit.kind not in ("positive", "range", "abs") or limit.code < 2:
                raise ModelDefinitionError(f"model {self.name!r}: envelope limit on "
                                           f"{limit.state} has kind {limit.kind!r} and code "
                                           f"{limit.code} (kinds positive, range, abs; codes >= 2)")

    # sizes and names ------------------------------------------------------------------------
    @property
    def n_states(self) -> int:
        return len(self.states)

    @property
    def n_inputs(self) -> int:
        return len(self.inputs)

    @property
    def n_params(self) -> int:
        return len(self.params)

    @property
    def state_names(self) -> tuple[str, ...]:
        return tuple(q.name for q in self.states)

    @property
    def input_names(self) -> tuple[str, ...]:
        return tuple(q.name for q in self.inputs)

    @property
    def param_names(self) -> tuple[str, ...]:
        return tuple(q.name for q in self.params)

    def state_index(self, name: str) -> int:
        try:
            return self.state_names.index(name)
        except ValueError:
            raise ModelDefinitionError(f"model {self.name!r} has no state {name!r} "
                                       f"(states: {', '.join(self.state_names)})") from None

    def unit_of(self, name: str) -> str:
        """The unit of a state, input or parameter."""
        for q in self.states + self.inputs + self.params:
            if q.name == name:
                return q.unit
        raise ModelDefinitionError(f"model {self.name!r} has no state, input or parameter {name!r}")

    def index_of(self, name: str) -> tuple[str, int]:
        """("state", i) or ("input", j) for a state or input name."""
        if name in self.state_names:
            return "state", self.state_names.index(name)
        if name in self.input_names:
            return "input", self.input_names.index(name)
        raise ModelDefinitionError(f"model {self.name!r} has no state or input {name!r}")

    @property
    def output_indices(self) -> tuple[int, ...]:
        return tuple(self.state_index(o.state) for o in self.outputs)

    @property
    def channel_sizes(self) -> tuple[int, ...]:
        """Relative degree of each output: the length of its channel-state chain."""
        return tuple(o.degree for o in self.outputs)

    # identity -------------------------------------------------------------------------------
    def constants_dict(self) -> dict:
        return asdict(self.constants) if is_dataclass(self.constants) else dict(self.constants)

    def table_digest(self) -> str:
        """sha256 of the constants' values (printed in every generated file's preamble)."""
        text = json.dumps(self.constants_dict(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()


def variables(quantities: Sequence[Quantity], vector: Any) -> SimpleNamespace:
    """vector's entries by name (x.V, u.delta_e): what an equations function reads."""
    return SimpleNamespace(**{q.name: vector[i] for i, q in enumerate(quantities)})


#: What CasADi's RuntimeError says when Python asks a symbol for its truth value.
TRUTH_VALUE = "Cannot compute the truth value"


def _where(model: ModelDefinition, exc: BaseException) -> str:
    """' (gimbal.py line 47)': the last line of the equations' file the error passed, or ''."""
    code = getattr(model.equations, "__code__", None)
    frames = [f for f in traceback.extract_tb(exc.__traceback__)
              if code is not None and f.filename == code.co_filename]
    return f" ({Path(frames[-1].filename).name} line {frames[-1].lineno})" if frames else ""


def state_derivative(model: ModelDefinition, math: Any, x: Any, u: Any, p: Any) -> list:
    """The equations' right-hand sides in state order, for vectors x, u, p of any algebra."""
    try:
        rhs = model.equations(math, variables(model.states, x), variables(model.inputs, u),
                              variables(model.params, p), model.constants)
    except RuntimeError as exc:
        if TRUTH_VALUE not in str(exc):
            raise
        # CasADi's 40-line traceback says only that a symbol has no truth value
        raise ModelDefinitionError(
            f"model {model.name!r}: its equations{_where(model, exc)} branch in Python on a "
            "state, input or parameter (an `if`, `and`/`or`, `bool()`, `min`/`max`); a symbol "
            "has no truth value: write m.if_else(condition, when_true, when_false) "
            "(m.fmin, m.fmax for min, max)") from None
    except (AttributeError, KeyError, NameError, TypeError, ValueError, ZeroDivisionError) as exc:
        # a mistake in a model file's equations (a misspelt name, a wrong call): one line
        raise ModelDefinitionError(f"model {model.name!r}: its equations raised "
                                   f"{type(exc).__name__}{_where(model, exc)}: {exc}") from None
    if not isinstance(rhs, Mapping):
        raise ModelDefinitionError(f"model {model.name!r}: equations must return a dict "
                                   f"{{state name: derivative}}, got {type(rhs).__name__}")
    missing = [n for n in model.state_names if n not in rhs]
    extra = [n for n in rhs if n not in model.state_names]
    if missing or extra:
        raise ModelDefinitionError(f"model {model.name!r}: equations must give one derivative per "
                                   f"state; missing {missing}, unknown {extra}")
    return [rhs[n] for n in model.state_names]


def mapped_states(design: ModelDefinition, plant: ModelDefinition, math: Any, x: Any) -> list:
    """design's states in order from the plant's states x (a vector of any algebra), by the
    design's LoopSpec.state_map."""
    spec = design.loop
    try:
        values = spec.state_map(math, variables(plant.states, x), design.constants)
    except AttributeError as exc:
        if exc.name is None or exc.name.startswith("_") or exc.obj is design.constants:
            raise ModelDefinitionError(f"model {design.name!r}: its state_map raised "
                                       f"AttributeError: {exc}") from None
        raise ModelDefinitionError(
            f"model {design.name!r}: its state_map reads state {exc.name!r}, which plant "
            f"{plant.name!r} does not have (its states: {', '.join(plant.state_names)})") from None
    except (KeyError, NameError, TypeError, ValueError, ZeroDivisionError) as exc:
        raise ModelDefinitionError(f"model {design.name!r}: its state_map raised "
                                   f"{type(exc).__name__}: {exc}") from None
    if not isinstance(values, Mapping) or set(values) != set(design.state_names):
        raise ModelDefinitionError(f"model {design.name!r}: state_map must return a dict with "
                                   f"one entry per state ({', '.join(design.state_names)})")
    return [values[n] for n in design.state_names]


def unit_suffix(model: ModelDefinition, name: str) -> str:
    """' <unit>' to print after a value of name; '' for a dimensionless one ('-')."""
    unit = model.unit_of(name)
    return "" if unit == "-" else f" {unit}"


def output_unit(model: ModelDefinition, i: int, order: int = 0) -> str:
    """The unit of output i's order-th derivative."""
    return derivative_unit(model.states[model.output_indices[i]].unit, order)


def derivative_unit(unit: str, order: int) -> str:
    """The unit of a quantity's order-th time derivative: m, 3 -> m/s^3."""
    for _ in range(order):
        unit = rate_unit(unit)
    return unit


def rate_unit(unit: str) -> str:
    """The unit of a quantity's time derivative: m -> m/s, m/s -> m/s^2, rad/s^2 -> rad/s^3."""
    if unit == "-":
        return "1/s"
    if unit.endswith("/s"):
        return unit + "^2"
    head, sep, power = unit.rpartition("/s^")
    if sep and power.isdigit():
        return f"{head}/s^{int(power) + 1}"
    return unit + "/s"
