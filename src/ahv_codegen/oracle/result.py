"""The oracle's answer as files: oracle.json, and for an optimum its trajectory and inputs.

oracle.json always says what the solve ended as (optimal, infeasible or failed, with IPOPT's own
status, iterations and seconds); only an optimum carries numbers (cost, rms and peaks) and the
time series: an infeasible or failed solve removes a previous run's series from the folder, so
nothing left there looks like a result. Each file is renamed into place, oracle.json last.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..core import scenario as scenarios
from ..core.atomic import write_atomic
from ..core.scenario import model_of
from ..sim.open_loop import Replay, csv_bytes, npz_bytes, timeseries
from .problem import Window
from .solve import Solution

RESULT_FILE = "oracle.json"
SCENARIO_FILE = "scenario.toml"  # the scenario with its p: sim --scenario replays on it
SERIES_FILES = ("timeseries.csv", "timeseries.npz", "inputs.csv")
EXIT_CODES = {"optimal": 0, "infeasible": 4, "failed": 1}
BOUND = ("a lower bound on the window cost of any causal controller on this plant: the oracle "
         "knows p from the switch on, the unmodeled terms and the future reference, and acts "
         "on the true state (no sensor noise, no delays); within its input class (applied "
         "inputs linear over each interval, the rate limiter never cutting)")


@dataclass(frozen=True)
class Answer:
    """One solved window: what was asked and what came out."""

    scenario: dict[str, Any]
    window: Window
    solution: Solution
    signs: tuple[float, ...]
    start: str  # "trim" or the run folder the state came from

    def record(self) -> dict[str, Any]:
        s, w, sol = self.scenario, self.window, self.solution
        model = model_of(s)
        dt = s["dt"]
        out: dict[str, Any] = {
            "status": sol.status, "ipopt_status": sol.ipopt_status,
            "iterations": sol.iterations, "solve_seconds": sol.seconds,
            "window": [round(w.start.k0 * dt, 12), round((w.start.k0 + w.n_steps) * dt, 12)],
            "interval": w.interval * dt, "dt": dt, "steps": w.n_steps,
            "scenario": s["name"], "model": s["model"], "delta": s["uncertainty"]["delta"],
            "signs": list(self.signs), "start": self.start,
            **({"plant": s["plant"]} if "plant" in s else {}),
            "weights": {o.state: wt for o, wt in zip(model.outputs, w.weights)},
            "cost_definition": "mean over the window's steps of sum_y weight_y * e_y^2, e_y = y "
                               "- y_ref at the state after each step",
        }
        if sol.status != "optimal":
            out["reason"] = sol.reason or ("IPOPT converged to a point of local infeasibility: no "
                                           "inputs meet every limit")
            return out
        e = self.errors()
        out["cost"] = sol.cost
        out["lower_bound"] = BOUND
        if sol.replay:  # the trajectory is the shooting one: the plant too unstable open-loop
            out["replay"] = sol.replay
        for i, o in enumerate(model.outputs):
            out[f"rms_{o.state}"] = float(np.sqrt(np.mean(e[:, i] ** 2)))
            out[f"max_abs_{o.state}"] = float(np.abs(e[:, i]).max())
        return out

    def errors(self) -> np.ndarray:
        """(N, n_y) tracking errors after each step of the window."""
        from ..sim.open_loop import drive

        model = model_of(self.scenario)
        ref = drive(self.scenario, self.window.start, self.window.n_steps).ref
        return self.solution.x[:, list(model.output_indices)] - ref

    def series(self) -> tuple[tuple[str, ...], np.ndarray]:
        from ..sim.open_loop import drive

        sol, w = self.solution, self.window
        ref = drive(self.scenario, w.start, w.n_steps).ref
        return timeseries(self.scenario, Replay(w.start, sol.x, sol.u, sol.cmd, ref, None))


def inputs_rows(answer: Answer) -> tuple[tuple[str, ...], np.ndarray]:
    """The commands per step (t, one column per input): what `sim --inputs` replays."""
    model = model_of(answer.scenario)
    w, dt = answer.window, answer.scenario["dt"]
    t = (w.start.k0 + np.arange(w.n_steps)) * dt
    return ("t", *model.input_names), np.column_stack([t, answer.solution.cmd])


def write(folder: Path, answer: Answer) -> list[Path]:
    """The files of answer in folder (see the module's docstring); returns those written."""
    written = []
    if answer.solution.status == "optimal":
        columns, rows = answer.series()
        cmd_cols, cmd_rows = inputs_rows(answer)
        for name, data in (("timeseries.csv", csv_bytes(columns, rows)),
                           ("timeseries.npz", npz_bytes(columns, rows)),
                           ("inputs.csv", csv_bytes(cmd_cols, cmd_rows))):
            write_atomic(folder / name, data)
            written.append(folder / name)
    else:
        for name in SERIES_FILES:
            (folder / name).unlink(missing_ok=True)
    write_atomic(folder / SCENARIO_FILE, scenarios.dumps(answer.scenario).encode())
    write_atomic(folder / RESULT_FILE, (json.dumps(answer.record(), indent=2) + "\n").encode())
    return [*written, folder / SCENARIO_FILE, folder / RESULT_FILE]
