"""What the oracle is asked, checked: the scenario with its p, the window on the step grid, the
interval, the weights, where it starts; and the one-line summary of its answer."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

from ..core import scenario as scenarios
from ..core.errors import InputError
from ..core.scenario import model_of
from ..compiled.params import steps
from ..sim.open_loop import Start, run_start, trim_start
from ..sim.simulate import start_trim
from .problem import Window
from .result import Answer

#: The window after the switch the issue's questions are about, and the default interval.
RECOVERY = 20.0
DEFAULT_INTERVAL = 0.01
DEFAULT_WEIGHTS = (1.0, 1.0)


@dataclass(frozen=True)
class Request:
    """A checked request: the scenario with its p, the window and where it starts."""

    scenario: dict[str, Any]
    window: Window
    signs: tuple[float, ...]
    start_label: str


def scenario_with(spec: str, delta: float | None, signs: Sequence[float] | None
                  ) -> dict[str, Any]:
    """The scenario spec with Delta and signs overridden (each checked under its flag)."""
    unc: dict[str, Any] = {}
    if delta is not None:
        unc["delta"] = delta
    if signs is not None:
        unc["signs"] = list(signs)
    try:
        return scenarios.load(spec, {"uncertainty": unc} if unc else {})
    except scenarios.ScenarioError as exc:
        flag = "--delta" if "delta" in str(exc) else "--signs"
        raise InputError(f"{flag}: {exc}") from None


def _on_grid(flag: str, value: float, dt: float) -> int:
    k = steps(value, dt)
    if abs(k * dt - value) > 1e-9 * max(1.0, abs(value)):
        raise InputError(f"{flag}: {value:g} s is not a whole number of steps (dt = {dt:g} s)")
    return k


def request(s: dict[str, Any], window: Sequence[float] | None, interval: float,
            weights: Sequence[float] | None, from_run: Path | None) -> Request:
    """The checked request (InputError naming the flag otherwise)."""
    dt, t_final = s["dt"], s["t_final"]
    t_switch = s["uncertainty"]["t_switch"]
    t0, t1 = window or (t_switch, t_switch + RECOVERY)
    if not 0 <= t0 < t1 <= t_final:
        raise InputError(f"--window: [{t0:g}, {t1:g}] s is not a window of the run "
                         f"(0 <= T0 < T1 <= t_final = {t_final:g} s)")
    k0, k1 = _on_grid("--window", t0, dt), _on_grid("--window", t1, dt)
    if interval <= 0:
        raise InputError(f"--interval: must be positive, got {interval:g}")
    m = _on_grid("--interval", interval, dt)
    if m < 1 or (k1 - k0) % m:
        raise InputError(f"--interval: the window of {(k1 - k0) * dt:g} s is not a whole "
                         f"number of intervals of {interval:g} s")
    model = model_of(s)
    weights = tuple(weights or DEFAULT_WEIGHTS)
    if len(weights) != len(model.outputs) or min(weights) < 0 or not sum(weights) > 0:
        raise InputError(f"--weights: give {len(model.outputs)} weights >= 0, not all 0 "
                         f"(one per output: {', '.join(o.state for o in model.outputs)})")
    point = start_trim(s)
    start: Start = (run_start(from_run, s, point, k0) if from_run
                    else trim_start(s, point, k0))
    return Request(s, Window(start, k1 - k0, m, weights), tuple(s["uncertainty"]["signs"]),
                   str(from_run) if from_run else "trim")


def summary(answer: Answer) -> str:
    r = answer.record()
    head = (f"oracle on {r['scenario']} ({r.get('plant', r['model'])}), Delta = {r['delta']:g}, window "
            f"[{r['window'][0]:g}, {r['window'][1]:g}] s at {r['interval']:g} s intervals: "
            f"{r['status']} (IPOPT: {r['ipopt_status']}, {r['iterations']} iterations, "
            f"{r['solve_seconds']:.1f} s)")
    if r["status"] != "optimal":
        return f"{head}; {r['reason']}"
    model = model_of(answer.scenario)
    parts = [f"cost {r['cost']:.6g}"] + [
        f"rms_{o.state} {r[f'rms_{o.state}']:.4g}, max |e_{o.state}| "
        f"{r[f'max_abs_{o.state}']:.4g}" for o in model.outputs]
    return head + "\n" + "; ".join(parts)
