"""What each controller does under the conditions a flight-control engineer tries first, one at a
time, as a table (the command: `ahv conditions`).

Each condition is a set of scenario keys over the base scenario (default: the paper's, at its
Delta and signs): reference steps of +-50 and +-100 m/s alone and +-200 and +-500 m alone,
sensor noise, a 20 ms elevator lag, rate limits, a 10 ms measurement delay, and a start at
another flight condition. Every run is an ordinary closed-loop run; its status is that of
metrics.json (ok, oscillating, lost, diverged).
"""

from __future__ import annotations

from typing import Any

from ..core import controllers
from ..core import scenario as scenarios
from ..sim.outputs import fmt
from .pool import gather, process_pool, stop_workers
from .spec import paper_vehicle_only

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


def ratio_text(run: dict[str, Any], oracle: dict[str, Any]) -> str:
    """'; x a, b the oracle's rms (V, h)' for a run that flew the window, '' otherwise."""
    if oracle["status"] != "optimal" or run["status"] == "diverged":
        return ""
    ratios = [run[f"rms_{y}_after"] / oracle[f"rms_{y}"] if oracle[f"rms_{y}"] > 0 else None
              for y in ("V", "h")]
    return "; rms x " + ", ".join(fmt(r, ".3g").strip() for r in ratios) + " the oracle's"


def oracle_cell(oracle: dict[str, Any]) -> str:
    if oracle["status"] != "optimal":
        return f"{oracle['status']} ({oracle['ipopt_status']})"
    return (f"peak {oracle['max_abs_V']:.2g} m/s, {oracle['max_abs_h']:.2g} m; "
            f"RMS {oracle['rms_V']:.2g}, {oracle['rms_h']:.2g}")


def jobs(base: str, overrides: dict[str, Any], controllers: tuple[str, ...]
         ) -> list[tuple[str, str, dict[str, Any]]]:
    """(condition, controller, resolved scenario) of each cell."""
    refusal = paper_vehicle_only(scenarios.load(base, overrides))
    if refusal:
        raise scenarios.ScenarioError(refusal)
    return [(condition, controller,
             scenarios.load(base, {**overrides, **keys, "controller": controller}))
            for condition, keys in CONDITIONS.items() for controller in controllers]


def cell(record: dict[str, Any]) -> str:
    """One table cell: the status, and the peak errors or when and how the run diverged."""
    if record["status"] == "diverged":
        d = record["divergence"]
        return f"diverged at {d['time']:.1f} s ({d['reason']})"
    text = (f"{record['status']}: peak {record['max_abs_V']:.2g} m/s, {record['max_abs_h']:.2g} m;"
            f" RMS after {fmt(record['rms_V_after'], '.2g')}, {fmt(record['rms_h_after'], '.2g')}")
    saturated = [f"{name} {record[key]:.1%}" for name, key in (("eta_c", "sat_eta_c"),
                                                              ("delta_e", "sat_delta_e"))
                 if record[key] >= 0.001]
    return text + ("; at a limit " + ", ".join(saturated) if saturated else "")


def markdown(records: list[dict[str, Any]], controllers: tuple[str, ...],
             oracle: dict[str, dict[str, Any]] | None = None,
             windows: list[dict[str, Any]] = ()) -> str:
    """The table; with the oracle's records (by condition) its column over [t_switch, t_switch
    + 20 s] and each controller's ratio to it over the same window (windows: those runs)."""
    by = {(r["condition"], r["controller"]): r for r in records}
    window = {(r["condition"], r["controller"]): r for r in windows}
    extra = " oracle (switch + 20 s) |" if oracle else ""
    lines = ["| condition (Delta, signs, switch of the scenario) | " + " | ".join(controllers)
             + " |" + extra, "|---|" + "---|" * (len(controllers) + bool(oracle))]
    for condition in CONDITIONS:
        cells = [cell(by[condition, c]) + (ratio_text(window[condition, c], oracle[condition])
                                            if oracle else "") for c in controllers]
        if oracle:
            cells.append(oracle_cell(oracle[condition]))
        lines.append(f"| {condition} | " + " | ".join(x.replace("|", "\\|") for x in cells)
                     + " |")
    return "\n".join(lines)


def run_all(todo: list[tuple], workers: int | None = None, job: Any = None
            ) -> list[dict[str, Any]]:
    """job (default run_condition) of every item of todo on a process pool of `workers`
    (default: all cores), in order; on Ctrl-C the workers end at once (nothing is waited for,
    nothing is written)."""
    job = job or run_condition
    pool = process_pool(workers)  # its workers leave Ctrl-C to this process
    try:
        return gather(pool, job, todo)
    except KeyboardInterrupt:
        stop_workers(pool)
        raise
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
