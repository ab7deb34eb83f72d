"""Scenarios: TOML data (never code), validated field by field, resolved over the paper's.

A scenario file lists only what it changes; everything else comes from the shipped `paper`
scenario (src/ahv_codegen/scenarios/paper.toml), the one place the tuned numbers live. Every
key is checked against its type and allowed range, unknown keys are errors, and a ScenarioError
message names the key.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import tomli_w

from ..derive.model_def import ModelDefinition
from ..derive.loop_layout import loop_spec, net_inputs, net_names, no_loop_reason
from ..derive.plant_map import check_plant
from ..derive.models import DEFAULT, DEFAULT_MODEL, is_builtin
from ..derive.models import load as load_definition
from . import controllers
from .errors import InputError, cut, shown

#: The longest string a scenario takes (a name: it names the results folder too).
MAX_STRING = 255
#: What a scenario nested deeper than its tables of keys and lists of numbers is told.
TOO_DEEP = "nesting deeper than the schema allows (tables of keys, lists of numbers)"



class ScenarioError(InputError):
    """An invalid scenario: the message names the key and what it allows."""


@dataclass(frozen=True)
class Rule:
    """What one key accepts: a number (or a list of `length` numbers) in [lo, hi], or a choice."""

    kind: str  # "float", "int", "str", "bool"
    lo: float = -math.inf
    hi: float = math.inf
    length: int = 0  # 0: a scalar; n: a list of n
    choices: tuple[str, ...] = ()
    positive: bool = False  # lo is exclusive

    def describe(self) -> str:
        if self.kind == "str":
            if not self.choices:
                return f"a string of 1 to {MAX_STRING} characters"
            return "one of " + ", ".join(repr(c) for c in self.choices)
        if self.kind == "bool":
            return "true or false"
        low = "(" if self.positive else "["
        span = f"{low}{self.lo:g}, {self.hi:g}]"
        what = "an integer" if self.kind == "int" else "a number"
        if self.length:
            what = f"a list of {self.length} {'integers' if self.kind == 'int' else 'numbers'}"
            return f"{what}, each in {span}"
        return f"{what} in {span}"


def _f(lo: float, hi: float, n: int = 0, positive: bool = False) -> Rule:
    return Rule("float", lo, hi, n, positive=positive)


#: The ranges the paper's vehicle validates its keys with (keys of that name in any model);
#: a key of another name takes the generic range of its kind (NAMED_DEFAULT).
NAMED: dict[str, dict[str, Rule]] = {
    "reference": {"dV": _f(-500, 500), "dh": _f(-2000, 2000)},
    "limits": {"eta_c": _f(0, 5, 2), "delta_e": _f(-1, 1, 2)},
    "envelope": {"V": _f(0, 1e5, 2), "h": _f(-1e4, 1e6, 2),
                 "alpha_max": _f(0, 1.5, positive=True)},
    "initial": {"V": _f(0, 1e5, positive=True), "h": _f(-1e4, 1e6)},
    "actuators": {"delta_e_bandwidth": _f(0, 1e6), "delta_e_rate": _f(0, 1e3),
                  "eta_c_rate": _f(0, 1e3)},
    "noise": {"V": _f(0, 100), "h": _f(0, 1e3), "gamma": _f(0, 0.1), "alpha": _f(0, 0.1),
              "q": _f(0, 1)},
    "track": {"peak_V": _f(0, 1e5, positive=True), "peak_h": _f(0, 1e6, positive=True),
              "final_V": _f(0, 1e5, positive=True), "final_h": _f(0, 1e6, positive=True),
              "osc_delta_e": _f(0, 100, positive=True)},
}
#: The range of a key the paper's vehicle does not have, by its section.
NAMED_DEFAULT: dict[str, Rule] = {
    "reference": _f(-1e6, 1e6), "limits": _f(-1e9, 1e9, 2), "envelope": _f(-1e9, 1e9, 2),
    "initial": _f(-1e9, 1e9), "actuators": _f(0, 1e6), "noise": _f(0, 1e6),
    "track": _f(0, 1e9, positive=True)}


def _named(section: str, key: str, rule: Rule | None = None) -> Rule:
    return NAMED.get(section, {}).get(key, rule or NAMED_DEFAULT[section])


def _chain_lists(outputs, prefix: str, lo: float, hi: float, filters: bool = False,
                 positive: bool = False) -> list[tuple[str, Rule]]:
    """One list per output (prefix_<short>): its surfaces', or its DSC filters' (one fewer;
    none for an output of degree 1)."""
    return [(f"{prefix}_{o.short}", _f(lo, hi, o.degree - filters, positive=positive))
            for o in outputs if o.degree - filters > 0]


def _table(model: ModelDefinition, section: str, pairs: list[tuple[str, Rule]]) -> dict[str, Rule]:
    """A section's keys; a key made twice (an output named like a reserved key: `window` makes
    track.final_window) refuses the model."""
    keys = [k for k, _ in pairs]
    twice = sorted({k for k in keys if keys.count(k) > 1})
    if twice:
        raise ScenarioError(f"model {model.name!r}: its names make the scenario key "
                            f"{section}.{twice[0]} twice (an output, input or state named like "
                            "a reserved key): rename it")
    return dict(pairs)


def schema(model: ModelDefinition = DEFAULT_MODEL) -> dict[str, dict[str, Rule] | Rule]:
    """What each key accepts for model: lists one per parameter, net, state or surface; keys
    per output (reference.d<state>, gains.c_<short>, track.peak_<state>), per input
    (limits.<input>), per noise state, per envelope limit and per trim condition (initial)."""
    n_p, n_x, n_nets = model.n_params, model.n_states, len(net_names(model))
    ys, n_y = model.outputs, len(model.outputs)
    n_dist = len(model.loop.disturbance) if model.loop else 0
    lagged = model.loop.lagged_input if model.loop else ""
    authority = ys[-1:]  # the channel the robust controller schedules (loop_layout)
    envelope = [((limit.state if limit.kind == "range" else limit.field),
                 _named("envelope", limit.state if limit.kind == "range" else limit.field,
                        _f(0, 1e9, positive=True) if limit.kind == "abs" else None))
                for limit in model.envelope if limit.field]
    positive = model.trim.positive
    tables = {
        "reference": [(f"d{o.state}", _named("reference", f"d{o.state}")) for o in ys]
        + [("a1", _f(0, 100, positive=True)), ("a0", _f(0, 100, positive=True))],
        "uncertainty": [("delta", _f(0, 0.5)), ("t_switch", _f(0, 1e5)),
                        ("signs", _f(-1, 1, n_p))],
        "unmodeled": [("amplitude", _f(-1, 1, n_dist)), ("frequency", _f(0, 1e3, n_dist))],
        "limits": [(u, _named("limits", u)) for u in model.input_names],
        "envelope": envelope,
        "gains": _chain_lists(ys, "c", 0, 1e4) + _chain_lists(ys, "tau", 0, 10, True, True)
        + [("epsilon", _f(0, 1e6, positive=True))] + _chain_lists(ys, "rho", 0, 1e4)
        + [("design_r", _f(0, 1e4, positive=True))],
        "initial": [(c, _named("initial", c, _f(0, 1e9, positive=True) if c in positive
                               else None)) for c in model.trim.conditions],
        "actuators": [(f"{u}_{what}", _named("actuators", f"{u}_{what}"))
                      for u, what in ([(lagged, "bandwidth"), (lagged, "rate")] if lagged else [])
                      + [(u, "rate") for u in model.input_names if u != lagged]],
        "delay": [("measurement", _f(0, 1)), ("command", _f(0, 1))],
        "noise": [("seed", Rule("int", 0, 2**53))]
        + [(n, _named("noise", n)) for n in (model.loop.noise_states if model.loop else ())],
        "track": [(f"peak_{o.state}", _named("track", f"peak_{o.state}")) for o in ys]
        + [(f"final_{o.state}", _named("track", f"final_{o.state}")) for o in ys]
        + [("final_window", _f(0, 1e5, positive=True)),
           (f"osc_{lagged}", _named("track", f"osc_{lagged}")),
           ("osc_line", _f(0, 1e12, positive=True)), ("osc_settle", _f(0, 1e5)),
           ("osc_window", _f(0, 1e4, positive=True)), ("osc_sample", _f(0, 100, positive=True))],
        "robust": [("theta_max", _f(0, 1e6, n_nets)), ("proj_eps", _f(0, 10, positive=True)),
                   ("dead_zone", _f(0, 1e6, n_nets)), ("sat_hold", Rule("bool")),
                   ("priority", Rule("bool")), ("follow_reference", Rule("bool")),
                   ("scale_step", _f(0, 1e4, n_y, positive=True)),
                   ("kappa_rate", _f(0, 1e6, n_y)), ("kappa_range", _f(0, 1e3, 2, positive=True))]
        + _chain_lists(authority, "c", 0, 1e4) + _chain_lists(authority, "rho", 0, 1e4)
        + [("gamma", _f(0, 1e8, n_nets)), ("estimator_rate", _f(0, 1e6)),
           ("estimator_bandwidth", _f(0, 1e4)), ("estimator_scale", _f(0, 1e6, n_x)),
           ("estimator_box", _f(0, 0.9, positive=True)), ("authority", _f(0, 4, 2)),
           ("authority_boost", _f(0, 10, 2)), ("lag_boost", _f(0, 1e6)),
           ("noise_boost", _f(0, 1e6)),
           ("authority_knee", _f(0, 1, positive=True)),
           ("authority_rate", _f(0, 1e4, 2)), ("limit_authority", _f(0, 1, 3)),
           ("rate_authority", _f(0, 1e4)), ("rate_floor", _f(0, 1)),
           ("estimator_gate", _f(0, 1)),
           ("rate_window", Rule("bool")),
           ("observer", _f(0, 1e4, n_x)), ("process_noise", _f(0, 1e6, n_x)),
           ("predict_delay", Rule("bool"))]
        + _chain_lists(ys, "tau", 0, 10, True, True),
        "rbf": [("centres", Rule("int", 1, 400, n_nets)), ("span", _f(0, 100, positive=True)),
                ("width", _f(0, 100, n_nets, positive=True)), ("gamma", _f(0, 1e8, n_nets)),
                ("leak", _f(0, 1e4, n_nets)), ("z_scale", _f(0, 1e9, n_nets, positive=True)),
                ("det_floor", _f(0, 1, positive=True))],
    }
    top = {"name": Rule("str", choices=()), "model": Rule("str", choices=()),
           "plant": Rule("str", choices=()),
           "controller": Rule("str", choices=controllers.NAMES),
           "t_final": _f(0, 1e5, positive=True), "dt": _f(1e-5, 0.05),
           "log_interval": _f(1e-5, 1e4)}
    order = ("reference", "uncertainty", "unmodeled", "limits", "envelope", "gains", "initial",
             "actuators", "delay", "noise", "track", "robust", "rbf")
    return {**top, **{section: _table(model, section, tables[section]) for section in order}}


#: The default model's schema (what the FMUs and the tests read).
SCHEMA = schema()


def _check_value(key: str, rule: Rule, value: Any) -> Any:
    def bad(detail: str) -> ScenarioError:
        return ScenarioError(f"{key}: {detail}; expected {rule.describe()}")

    if rule.kind == "bool":
        if not isinstance(value, bool):
            raise bad(f"got {type(value).__name__} {shown(value)}")
        return value
    if rule.kind == "str":
        if not isinstance(value, str):
            raise bad(f"got {type(value).__name__}")
        if len(value) > MAX_STRING:
            raise bad(f"got a string of {len(value)} characters")
        if rule.choices and value not in rule.choices:
            raise bad(f"got {shown(value)}")
        if not value.strip():
            raise bad("got an empty string")
        return value
    items = value if rule.length else [value]
    if rule.length and (not isinstance(value, list) or len(value) != rule.length):
        raise bad(f"got {type(value).__name__}" + (f" of length {len(value)}"
                                                   if isinstance(value, list) else ""))
    out = []
    for item in items:
        if isinstance(item, bool) or not isinstance(item, (int, float)):
            raise bad(f"got {type(item).__name__} {shown(item)}")
        if rule.kind == "int" and not isinstance(item, int):
            raise bad(f"got non-integer {shown(item)}")
        if not math.isfinite(item):
            raise bad(f"got non-finite {item!r}")
        low_ok = item > rule.lo if rule.positive else item >= rule.lo
        if not (low_ok and item <= rule.hi):
            raise bad(f"got {shown(item)}")
        out.append(int(item) if rule.kind == "int" else float(item))
    return out if rule.length else out[0]


def model_of(data: dict[str, Any], default: str = DEFAULT) -> ModelDefinition:
    """The model data's `model` key names, a builtin name or a model file's path (default
    when it has none)."""
    name = data.get("model", default) if isinstance(data, dict) else default
    try:
        return load_definition(_check_value("model", SCHEMA["model"], name))
    except ScenarioError:
        raise
    except InputError as exc:  # an unknown name, a model file with a mistake: one line
        raise ScenarioError(f"model: {exc}") from None


def same_vehicle(model: ModelDefinition) -> bool:
    """model is the paper's vehicle or a variant of it (the same states, inputs, parameters
    and outputs, as curved): the paper scenario is its base."""
    def names(d: ModelDefinition) -> tuple:
        return (d.state_names, d.input_names, d.param_names,
                tuple((o.state, o.degree, o.short) for o in d.outputs))

    return names(model) == names(DEFAULT_MODEL)


def validate(data: dict[str, Any], model: ModelDefinition | None = None) -> dict[str, Any]:
    """A copy of data with every key checked against the schema of model (default: the one
    data's `model` key names) and numbers normalised; raises ScenarioError."""
    if not isinstance(data, dict):
        raise ScenarioError("a scenario must be a TOML table")
    rules = schema(model or model_of(data))
    clean: dict[str, Any] = {}
    for key, value in data.items():
        if key not in rules:
            raise ScenarioError(f"{cut(key)}: unknown key; allowed: {', '.join(rules)}")
        rule = rules[key]
        if isinstance(rule, dict):
            if not isinstance(value, dict):
                raise ScenarioError(f"{key}: expected a table [{key}], got {type(value).__name__}")
            section = {}
            for sub, sub_value in value.items():
                if sub not in rule:
                    raise ScenarioError(f"{key}.{cut(sub)}: unknown key; allowed in [{key}]: "
                                        f"{', '.join(rule)}")
                section[sub] = _check_value(f"{key}.{sub}", rule[sub], sub_value)
            clean[key] = section
        else:
            clean[key] = _check_value(key, rule, value)
    return clean


def _cross_check(s: dict[str, Any]) -> None:
    """Constraints between keys."""
    def ordered(key: str, pair: list[float]) -> None:
        if not pair[0] < pair[1]:
            raise ScenarioError(f"{key}: lower limit {pair[0]!r} must be below upper {pair[1]!r}")

    model = model_of(s)
    for u, pair in s["limits"].items():
        ordered(f"limits.{u}", pair)
    ranged = [limit.state for limit in model.envelope if limit.kind == "range"]
    for axis in ranged:
        ordered(f"envelope.{axis}", s["envelope"][axis])
    low, high = s["robust"]["kappa_range"]
    if not low <= 1 <= high:
        raise ScenarioError(f"robust.kappa_range: [{low!r}, {high!r}] must hold 1 (the nominal "
                            "B, where the estimates start)")
    floor = s["robust"]["authority"][1]
    if not 0 < floor <= 1:
        raise ScenarioError(f"robust.authority: floor {floor!r} must be in (0, 1] (the share of "
                            "the tuned altitude gains kept at the least elevator authority)")
    for key, rate in (("robust.estimator_bandwidth", s["robust"]["estimator_bandwidth"]),
                      ("robust.observer", max(s["robust"]["observer"])),
                      ("robust.authority_rate", max(s["robust"]["authority_rate"]))):
        if rate * s["dt"] >= 1:
            raise ScenarioError(f"{key}: {rate!r} times dt {s['dt']!r} must be below 1 (the "
                                "forward-Euler step would overshoot)")
    if s["dt"] >= s["t_final"]:
        raise ScenarioError(f"dt: {s['dt']!r} must be below t_final {s['t_final']!r}")
    if s["log_interval"] < s["dt"]:
        raise ScenarioError(f"log_interval: {s['log_interval']!r} must be at least dt {s['dt']!r}")
    for key, value in (("t_final", s["t_final"]), ("log_interval", s["log_interval"]),
                       ("delay.measurement", s["delay"]["measurement"]),
                       ("delay.command", s["delay"]["command"]),
                       ("track.osc_sample", s["track"]["osc_sample"]),
                       ("track.osc_settle", s["track"]["osc_settle"])):
        _whole_multiple(key, value, s["dt"], "dt", "steps")
    _whole_multiple("track.osc_window", s["track"]["osc_window"], s["track"]["osc_sample"],
                    "track.osc_sample", "samples")
    for axis in (a for a in ranged if a in s["initial"]):
        low, high = s["envelope"][axis]
        if not low <= s["initial"][axis] <= high:
            raise ScenarioError(f"initial.{axis}: {s['initial'][axis]!r} is outside "
                                f"envelope.{axis} [{low!r}, {high!r}]")
    taus = [f"tau_{o.short}" for o in model.outputs if o.degree > 1]
    for section, key in [("gains", k) for k in taus] + [("robust", k) for k in taus]:
        for tau in s[section][key]:
            if tau < 2 * s["dt"]:
                raise ScenarioError(f"{section}.{key}: {tau!r} is below 2 dt = {2 * s['dt']!r}; "
                                    "the forward-Euler DSC filter would be unstable")
    for i, (n, inputs) in enumerate(zip(s["rbf"]["centres"], net_inputs(model_of(s)))):
        if len(inputs) == 2 and math.isqrt(n) ** 2 != n:
            raise ScenarioError(f"rbf.centres: entry {i + 1} ({n}) belongs to a two-input net and "
                                "must be a perfect square (a square grid of centres)")
    if (s["robust"]["priority"] and len(model.outputs) != 2
            and controllers.spec(s["controller"]).estimator):
        raise ScenarioError(f"robust.priority: the priority allocation is the 2x2 design's; model "
                            f"{model.name!r} has {len(model.outputs)} outputs (set it false)")
    if round(s["t_final"] / s["dt"]) > 10**8:
        raise ScenarioError(f"t_final: {s['t_final']!r} s at dt {s['dt']!r} s is over 1e8 steps")


def _whole_multiple(key: str, value: float, unit: float, unit_key: str, what: str) -> None:
    """value must be a whole number of units (to rounding), else the run would silently differ."""
    n = round(value / unit)
    if abs(n * unit - value) > 1e-9 * max(abs(value), unit):
        raise ScenarioError(f"{key}: {value!r} is not a whole number of {what} of {unit_key} = "
                            f"{unit!r} (nearest: {n} {what} = {n * unit!r})")


def _merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    out = {k: (dict(v) if isinstance(v, dict) else v) for k, v in base.items()}
    for key, value in over.items():
        if isinstance(value, dict):
            out[key] = {**out.get(key, {}), **value}
        else:
            out[key] = value
    return out


def builtin_names() -> list[str]:
    folder = resources.files("ahv_codegen") / "scenarios"
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".toml"))


def _read_toml(text: str, where: str,
               error: type[InputError] = ScenarioError) -> dict[str, Any]:
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{where}: not valid TOML ({exc})") from None
    except RecursionError:  # the parser recurses once per level: 10,000 nested tables
        raise error(f"{where}: {TOO_DEEP}") from None


def read_toml(path: Path, flag: str, error: type[InputError] = ScenarioError,
              where: str | None = None) -> dict[str, Any]:
    """A TOML file's table (scenarios, campaign files); a file that cannot be read, is not UTF-8
    or not TOML is one error naming flag (where: how the TOML error names the file)."""
    try:
        text = path.read_text()
    except OSError as exc:
        raise error(f"{flag}: cannot read {shown(str(path))} ({exc.strerror})") from None
    except UnicodeDecodeError:
        raise error(f"{flag}: {shown(str(path))} is not UTF-8 text") from None
    return _read_toml(text, where or str(path), error)


def _builtin(name: str) -> dict[str, Any]:
    path = resources.files("ahv_codegen") / "scenarios" / f"{name}.toml"
    return _read_toml(path.read_text(), f"scenario {name!r}")


def plant_key(s: dict[str, Any]) -> str:
    """The model the resolved scenario's plant integrates: its `plant`, else its `model` (the
    controller's)."""
    return s.get("plant") or s["model"]


def model_key(model: ModelDefinition, given: str) -> str:
    """How a resolved scenario names its model: the builtin name, or the model file's path."""
    return model.name if is_builtin(model) else str(Path(given).resolve())


def load(spec: str | Path, overrides: dict[str, Any] | None = None) -> dict[str, Any]:
    """The resolved, validated scenario: a builtin name or a TOML file, over the model's base
    (`paper` for the paper's vehicle and its variants, model_scenario's for another model)."""
    text_spec = str(spec)
    if text_spec in builtin_names():
        data = _builtin(text_spec)
    else:
        path = Path(text_spec)
        if not path.suffix == ".toml" and not path.exists():
            raise ScenarioError(f"--scenario: {shown(text_spec)} is neither a builtin scenario "
                                f"({', '.join(builtin_names())}) nor a .toml file")
        data = read_toml(path, "--scenario", where=cut(text_spec))
        if isinstance(data, dict) and "name" not in data:  # never over another scenario's results
            data["name"] = path.stem
    overrides = overrides or {}
    # the model decides the lengths of the lists: the last of file and overrides naming it
    given = next((d["model"] for d in (overrides, data) if isinstance(d, dict) and "model" in d),
                 DEFAULT)
    model = model_of({"model": given})
    if model.loop is None:  # its lists have no length to check against
        raise ScenarioError(no_loop_reason(model))
    loop_spec(model)  # a shape the design flies: square, degrees within the states
    key = model_key(model, _check_value("model", SCHEMA["model"], given))
    if same_vehicle(model):
        base = validate(_builtin("paper"), model)
    else:
        from .model_scenario import base_scenario

        base = base_scenario(model, key)
        if text_spec == "paper":  # the paper's vehicle's scenario is not this model's
            data = {}
    check_names(model)
    resolved = _merge(base, validate(data, model))
    resolved = _merge(resolved, validate(overrides, model))
    resolved["model"] = key
    if "plant" in resolved:  # the model the plant integrates, the controller's by default
        try:
            plant = model_of({"model": resolved["plant"]})
            check_plant(model, plant)
        except InputError as exc:
            raise ScenarioError(f"plant: {str(exc).removeprefix('model: ')}") from None
        resolved["plant"] = model_key(plant, resolved["plant"])
    # the condition the loop starts trimmed at: the model's operating point by default
    resolved["initial"] = {**dict(zip(model.trim.conditions, model.operating_point)),
                           **resolved.get("initial", {})}
    _cross_check(resolved)
    return resolved


def check_names(model: ModelDefinition) -> None:
    """Refuse a model whose output, input or state names make one scenario key, log column or
    accumulator twice (an output named `window` makes track.final_window, a reserved key)."""
    from ..derive.loop_layout import log_columns, summary_fields

    schema(model)  # its keys
    made = [f"log column {c}" for c in log_columns(model)]
    made += [f"accumulator {c}" for c in summary_fields(model)]
    twice = sorted({n for n in made if made.count(n) > 1})
    if twice:
        raise ScenarioError(f"model {model.name!r}: its names make {twice[0]} twice (an output, "
                            "input or state named like a reserved key): rename it")


def dumps(scenario: dict[str, Any]) -> str:
    """The resolved scenario as TOML that `load` accepts back."""
    return tomli_w.dumps(scenario)
