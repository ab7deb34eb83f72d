"""The oracle over the recovery window [t_switch, t_switch + 20 s] from the trim before the
switch: what margin --oracle and the conditions' column ask of it, one scenario at a time."""

from __future__ import annotations

from typing import Any

import numpy as np

from .request import DEFAULT_INTERVAL, DEFAULT_WEIGHTS, RECOVERY


def window_end(s: dict[str, Any]) -> float:
    """The end of s's recovery window [s]: where a controller's run compared with it stops."""
    return s["uncertainty"]["t_switch"] + RECOVERY


def recovery_window(s: dict[str, Any], weights: tuple[float, ...]) -> Any:
    """The Window over s's recovery window at the default interval, from the trim before the
    switch (the same for every Delta and corner: p is nominal until the switch)."""
    from ..compiled.params import steps
    from ..sim.open_loop import trim_start
    from ..sim.simulate import start_trim
    from .problem import Window

    dt, t0 = s["dt"], s["uncertainty"]["t_switch"]
    start = trim_start(s, start_trim(s), steps(t0, dt))
    return Window(start, steps(RECOVERY, dt), steps(DEFAULT_INTERVAL, dt), weights)


def recovery(s: dict[str, Any]) -> dict[str, Any]:
    """The oracle's record (status, IPOPT's status, seconds; for an optimum the cost and the rms
    and peak errors) over scenario s's recovery window."""
    from ..core.scenario import model_of
    from ..sim.open_loop import drive
    from .solve import solve

    w = recovery_window(s, DEFAULT_WEIGHTS)
    dr = drive(s, w.start, w.n_steps)
    sol = solve(s, w, dr)
    out: dict[str, Any] = {"status": sol.status, "ipopt_status": sol.ipopt_status,
                           "iterations": sol.iterations, "solve_seconds": sol.seconds}
    if sol.status == "optimal":
        model = model_of(s)
        e = sol.x[:, list(model.output_indices)] - dr.ref
        out["cost"] = sol.cost
        for i, o in enumerate(model.outputs):
            out[f"rms_{o.state}"] = float(np.sqrt(np.mean(e[:, i] ** 2)))
            out[f"max_abs_{o.state}"] = float(np.abs(e[:, i]).max())
    return out
