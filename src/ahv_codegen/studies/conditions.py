"""What each controller does under the conditions a flight-control engineer tries first, one at a
time, as a table (the command: `ahv conditions`).

Each condition is a set of scenario keys over the base scenario (default: the paper's, at its
Delta and signs): for the AHV, reference steps of +-50 and +-100 m/s alone and +-200 and +-500 m
alone, sensor noise, a 20 ms elevator lag, rate limits, a 10 ms measurement delay, and a start
at another flight condition (CONDITIONS). Another model's rows (model_conditions) are sized
from its base scenario: each output's step alone at 1 and 2 times the base step, both signs;
noise of the AHV's sensors for a state of their unit (0.1 m/s, 1 m, 1e-4 rad, 1e-4 rad/s: a
flight vehicle's), else of 1 % of the state's scale; a 20 ms lag of its lagged input; each input's rate
limited to its scale per second; a 10 ms measurement delay (whole steps); all of them at once.
A start elsewhere has no row there: where another model may start is not in its definition.
Every run is an ordinary closed-loop run; its status is that of metrics.json (ok, oscillating,
lost, diverged).
"""

from __future__ import annotations

from typing import Any

from ..core import controllers
from ..core import scenario as scenarios
from ..core.model_scenario import scale_of
from ..derive.model_def import ModelDefinition
from ..derive.models import DEFAULT_MODEL
from ..sim.outputs import fmt
from . import names
from .pool import run_on_pool

#: The issue's noise levels: sigma_V 0.1 m/s, sigma_h 1 m, angles 1e-4 rad, q 1e-4 rad/s.
NOISE = {"seed": 1, "V": 0.1, "h": 1.0, "gamma": 1e-4, "alpha": 1e-4, "q": 1e-4}
#: Every controller flies them with its default tuning: rbf-dsc-robust's observer follows the
#: sigmas a scenario declares (robust.process_noise, compiled/params.observer_gains), no key is
#: added per condition.
CONDITIONS: dict[str, dict[str, Any]] = {
    "paper (50 m/s and 50 m steps)": {},
    **{f"V step {dv:+g} m/s": {"reference": {"dV": dv, "dh": 0.0}}
       for dv in (50.0, -50.0, 100.0, -100.0)},
    **{f"h step {dh:+g} m": {"reference": {"dV": 0.0, "dh": dh}}
       for dh in (200.0, -200.0, 500.0, -500.0)},
    "sensor noise": {"noise": NOISE},
    "elevator lag 20 ms": {"actuators": {"delta_e_bandwidth": 50.0}},
    "rate limits 1 rad/s, 0.5 /s": {"actuators": {"delta_e_rate": 1.0, "eta_c_rate": 0.5}},
    "measurement delay 10 ms": {"delay": {"measurement": 0.01}},
    "noise, lag, rate limits, delay": {
        "noise": NOISE, "delay": {"measurement": 0.01},
        "actuators": {"delta_e_bandwidth": 50.0, "delta_e_rate": 1.0, "eta_c_rate": 0.5}},
    # the paper's envelope.V starts at 3500 m/s: the row says that it widens it
    "start at 3000 m/s, 30 km (envelope.V from 2500 m/s)": {
        "initial": {"V": 3000.0, "h": 30000.0}, "envelope": {"V": [2500.0, 6000.0]}},
}
CONTROLLERS = controllers.PAPER
#: Another model's rows: the lag of its lagged input [rad/s] (20 ms), the measurement delay [s],
#: the noise as a fraction of each noise state's scale where SENSOR_SIGMA has none for its unit.
LAG_BANDWIDTH, DELAY, NOISE_FRACTION = 50.0, 0.01, 0.01
#: The AHV's sensors (NOISE) by unit: what another vehicle's states of these units are measured
#: with (Parker et al.'s V, h, gamma, theta, Q).
SENSOR_SIGMA = {"m/s": NOISE["V"], "m": NOISE["h"], "rad": NOISE["gamma"], "rad/s": NOISE["q"]}


def model_conditions(model: ModelDefinition, base: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """The rows of a model that is not the paper's vehicle, sized from its base scenario."""
    ys, lag = names.outputs(model), names.lagged(model)
    steps = {y: base["reference"][f"d{y}"] or 0.1 * scale_of(model, y) for y in ys}
    unit = {q: model.unit_of(q) for q in (*ys, *model.input_names)}
    still = {f"d{y}": 0.0 for y in ys}
    rows: dict[str, dict[str, Any]] = {
        "base scenario (" + ", ".join(f"{y} {base['reference'][f'd{y}']:+.3g} {unit[y]}"
                                      for y in ys) + " steps)": {}}
    for y, step in steps.items():
        for k in (1, -1, 2, -2):
            rows[f"{y} step {k * step:+.3g} {unit[y]}"] = {
                "reference": {**still, f"d{y}": k * step}}
    noise = {"seed": 1, **{n: SENSOR_SIGMA.get(model.unit_of(n), NOISE_FRACTION * scale_of(model, n))
                           for n in model.loop.noise_states}}
    lagged = {f"{lag}_bandwidth": LAG_BANDWIDTH}
    rates = {f"{u}_rate": scale_of(model, u) for u in model.input_names}
    delay = base["dt"] * max(1, round(DELAY / base["dt"]))
    rows["sensor noise (" + ", ".join(f"{n} {noise[n]:.3g}" for n in model.loop.noise_states)
         + ")"] = {"noise": noise}
    rows[f"{lag} lag {1000 / LAG_BANDWIDTH:g} ms"] = {"actuators": lagged}
    rows["rate limits " + ", ".join(f"{u} {scale_of(model, u):.3g} {unit[u]}/s"
                                    for u in model.input_names)] = {"actuators": rates}
    rows[f"measurement delay {1000 * delay:g} ms"] = {"delay": {"measurement": delay}}
    rows["noise, lag, rate limits, delay"] = {"noise": noise, "delay": {"measurement": delay},
                                              "actuators": {**lagged, **rates}}
    return rows


def conditions_of(base: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """The rows of the base scenario's model: the AHV's (and its variants') CONDITIONS, else
    model_conditions."""
    model = scenarios.model_of(base)
    return CONDITIONS if scenarios.same_vehicle(model) else model_conditions(model, base)


def run_condition(job: tuple[str, str, dict[str, Any]]) -> dict[str, Any]:
    """One run: (condition, controller, resolved scenario) -> its metrics and divergence."""
    from ..sim.outputs import metrics_record
    from ..sim.simulate import simulate

    condition, controller, s = job
    return {"condition": condition, "controller": controller,
            **metrics_record(simulate(s))}


def oracle_condition(job: tuple[str, dict[str, Any]]) -> dict[str, Any]:
    """The oracle over a condition's recovery window (docs/oracle.md)."""
    from ..oracle.recovery import recovery

    condition, s = job
    return {"condition": condition, **recovery(s)}


def window_run(job: tuple[str, str, dict[str, Any]]) -> dict[str, Any]:
    """A cell's run stopped at the end of the oracle's window: its after-switch metrics are over
    [t_switch, t_switch + 20 s], what the ratio to the oracle compares."""
    from ..oracle.recovery import window_end

    condition, controller, s = job
    s = {**s, "t_final": window_end(s)}
    return run_condition((condition, controller, s))


def ratio_text(run: dict[str, Any], oracle: dict[str, Any],
               model: ModelDefinition = DEFAULT_MODEL) -> str:
    """'; x a, b the oracle's rms (per output: V, h)' for a run that flew the window, ''
    otherwise."""
    if oracle["status"] != "optimal" or run["status"] == "diverged":
        return ""
    ratios = [run[f"rms_{y}_after"] / oracle[f"rms_{y}"] if oracle[f"rms_{y}"] > 0 else None
              for y in names.outputs(model)]
    return "; rms x " + ", ".join(fmt(r, ".3g").strip() for r in ratios) + " the oracle's"


def _peaks(record: dict[str, Any], model: ModelDefinition) -> str:
    """'peak 1.2 m/s, 3.4 m': the largest error of each output."""
    return "peak " + ", ".join(f"{record[f'max_abs_{y}']:.2g} {model.unit_of(y)}"
                               for y in names.outputs(model))


def oracle_cell(oracle: dict[str, Any], model: ModelDefinition = DEFAULT_MODEL) -> str:
    if oracle["status"] != "optimal":
        return f"{oracle['status']} ({oracle['ipopt_status']})"
    return (f"{_peaks(oracle, model)}; RMS "
            + ", ".join(f"{oracle[f'rms_{y}']:.2g}" for y in names.outputs(model)))


def jobs(base: str, overrides: dict[str, Any], controllers: tuple[str, ...]
         ) -> list[tuple[str, str, dict[str, Any]]]:
    """(condition, controller, resolved scenario) of each cell."""
    rows = conditions_of(scenarios.load(base, overrides))
    return [(condition, controller,
             scenarios.load(base, {**overrides, **keys, "controller": controller}))
            for condition, keys in rows.items() for controller in controllers]


def cell(record: dict[str, Any], model: ModelDefinition = DEFAULT_MODEL) -> str:
    """One table cell: the status, and the peak errors or when and how the run diverged."""
    if record["status"] == "diverged":
        d = record["divergence"]
        return f"diverged at {d['time']:.1f} s ({d['reason']})"
    ys = names.outputs(model)
    text = (f"{record['status']}: {_peaks(record, model)}; RMS after "
            + ", ".join(fmt(record[f"rms_{y}_after"], ".2g") for y in ys))
    saturated = [f"{u} {record[f'sat_{u}']:.1%}" for u in model.input_names
                 if record[f"sat_{u}"] >= 0.001]
    return text + ("; at a limit " + ", ".join(saturated) if saturated else "")


def markdown(records: list[dict[str, Any]], controllers: tuple[str, ...],
             oracle: dict[str, dict[str, Any]] | None = None,
             windows: list[dict[str, Any]] = (),
             model: ModelDefinition = DEFAULT_MODEL) -> str:
    """The table, a row per condition of records (in their order); with the oracle's records
    (by condition) its column over [t_switch, t_switch + 20 s] and each controller's ratio to it
    over the same window (windows: those runs)."""
    by = {(r["condition"], r["controller"]): r for r in records}
    window = {(r["condition"], r["controller"]): r for r in windows}
    extra = " oracle (switch + 20 s) |" if oracle else ""
    lines = ["| condition (Delta, signs, switch of the scenario) | " + " | ".join(controllers)
             + " |" + extra, "|---|" + "---|" * (len(controllers) + bool(oracle))]
    for condition in dict.fromkeys(r["condition"] for r in records):
        cells = [cell(by[condition, c], model)
                 + (ratio_text(window[condition, c], oracle[condition], model) if oracle else "")
                 for c in controllers]
        if oracle:
            cells.append(oracle_cell(oracle[condition], model))
        lines.append(f"| {condition} | " + " | ".join(x.replace("|", "\\|") for x in cells)
                     + " |")
    return "\n".join(lines)


def run_all(todo: list[tuple], workers: int | None = None, job: Any = None
            ) -> list[dict[str, Any]]:
    """job (default run_condition) of every item of todo on a process pool of `workers`
    (default: all cores), in order; on Ctrl-C the workers end at once (nothing is waited for,
    nothing is written)."""
    return run_on_pool(job or run_condition, todo, workers)
