"""`python -m ahv_codegen.oracle`: the best any controller could do over a window.

Exit codes: 0 optimal, 4 infeasible, 1 failed (IPOPT did not converge, or its answer does not
hold when checked) or the toolchain or the disk failed, 2 bad input (one line on stderr,
nothing written).
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .. import scenario as scenarios
from ..atomic import check_writable
from ..cli import OneLineParser
from ..errors import AhvError, InputError, report
from ..open_loop import Start, drive, run_start, trim_start
from ..params import model_of, steps
from ..simulate import start_trim
from .problem import Window
from .result import EXIT_CODES, Answer, write
from .solve import solve

#: The window after the switch the issue's questions are about, and the default interval.
RECOVERY = 20.0
DEFAULT_INTERVAL = 0.01
DEFAULT_WEIGHTS = (1.0, 1.0)


def parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog="python -m ahv_codegen.oracle",
                      description="Solve the optimal-control problem on the scenario's true plant "
                                  "over a window: a lower bound on any controller's tracking cost.")
    p.add_argument("--scenario", default="paper", help="builtin name or a TOML file")
    p.add_argument("--delta", type=float, help="parameter uncertainty (default: the scenario's)")
    which = p.add_mutually_exclusive_group()
    which.add_argument("--signs", type=float, nargs="+", metavar="S",
                       help="one sign (or value in [-1, 1]) per uncertain parameter")
    which.add_argument("--corner", type=int, help="sign corner K (as campaign --corners)")
    p.add_argument("--window", type=float, nargs=2, metavar=("T0", "T1"),
                   help=f"time window [s] (default: [t_switch, t_switch + {RECOVERY:g}])")
    p.add_argument("--interval", type=float, default=DEFAULT_INTERVAL,
                   help="input interval [s], a whole number of steps (default 0.01)")
    p.add_argument("--weights", type=float, nargs="+", metavar="W",
                   help="cost weight per tracked output (the AHV: V in 1/(m/s)^2, h in 1/m^2; "
                        "default 1 1)")
    p.add_argument("--from", dest="from_run", type=Path, metavar="RUN_DIR",
                   help="start from the loop state a run logged at T0 (sim --state-at T0)")
    p.add_argument("--out", type=Path, help="output folder (default: results/oracle/<scenario>)")
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
    return p


@dataclass(frozen=True)
class Request:
    """A checked request: the scenario with its p, the window and where it starts."""

    scenario: dict[str, Any]
    window: Window
    signs: tuple[float, ...]
    start_label: str


def _scenario(args: argparse.Namespace) -> dict[str, Any]:
    over: dict[str, Any] = {}
    s0 = scenarios.load(args.scenario)
    n = model_of(s0).n_params
    unc: dict[str, Any] = {}
    if args.delta is not None:
        unc["delta"] = args.delta
    if args.corner is not None:
        from ..campaign import corner_signs

        if not 0 <= args.corner < 2 ** n:
            raise InputError(f"--corner: {args.corner} is not a corner (0..{2 ** n - 1})")
        unc["signs"] = list(corner_signs(args.corner, n))
    elif args.signs is not None:
        unc["signs"] = args.signs
    if unc:
        over["uncertainty"] = unc
    try:
        return scenarios.load(args.scenario, over)
    except scenarios.ScenarioError as exc:
        flag = "--delta" if "delta" in str(exc) else "--signs"
        raise InputError(f"{flag}: {exc}") from None


def _on_grid(flag: str, value: float, dt: float) -> int:
    k = steps(value, dt)
    if abs(k * dt - value) > 1e-9 * max(1.0, abs(value)):
        raise InputError(f"{flag}: {value:g} s is not a whole number of steps (dt = {dt:g} s)")
    return k


def request(args: argparse.Namespace) -> Request:
    """The checked request of the parsed flags (InputError naming the flag otherwise)."""
    s = _scenario(args)
    dt, t_final = s["dt"], s["t_final"]
    t_switch = s["uncertainty"]["t_switch"]
    t0, t1 = args.window or (t_switch, t_switch + RECOVERY)
    if not 0 <= t0 < t1 <= t_final:
        raise InputError(f"--window: [{t0:g}, {t1:g}] s is not a window of the run "
                         f"(0 <= T0 < T1 <= t_final = {t_final:g} s)")
    k0, k1 = _on_grid("--window", t0, dt), _on_grid("--window", t1, dt)
    if args.interval <= 0:
        raise InputError(f"--interval: must be positive, got {args.interval:g}")
    m = _on_grid("--interval", args.interval, dt)
    if m < 1 or (k1 - k0) % m:
        raise InputError(f"--interval: the window of {(k1 - k0) * dt:g} s is not a whole "
                         f"number of intervals of {args.interval:g} s")
    model = model_of(s)
    weights = tuple(args.weights or DEFAULT_WEIGHTS)
    if len(weights) != len(model.outputs) or min(weights) < 0 or not sum(weights) > 0:
        raise InputError(f"--weights: give {len(model.outputs)} weights >= 0, not all 0 "
                         f"(one per output: {', '.join(o.state for o in model.outputs)})")
    point = start_trim(s)
    start: Start = (run_start(args.from_run, s, point, k0) if args.from_run
                    else trim_start(s, point, k0))
    return Request(s, Window(start, k1 - k0, m, weights), tuple(s["uncertainty"]["signs"]),
                   str(args.from_run) if args.from_run else "trim")


def summary(answer: Answer) -> str:
    r = answer.record()
    head = (f"oracle on {r['scenario']} ({r['model']}), Delta = {r['delta']:g}, window "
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


def run(args: argparse.Namespace) -> int:
    """Solve the request of args and write its files; the exit code of its status."""
    req = request(args)
    out = args.out or Path("results") / "oracle" / req.scenario["name"]
    check_writable(out)
    dr = drive(req.scenario, req.window.start, req.window.n_steps)
    answer = Answer(req.scenario, req.window, solve(req.scenario, req.window, dr), req.signs,
                    req.start_label)
    write(out, answer)
    if not args.quiet:
        print(summary(answer))
        print(f"wrote {out}/oracle.json, scenario.toml"
              + (", timeseries.csv, timeseries.npz, inputs.csv"
                 if answer.solution.status == "optimal" else ""))
    if answer.solution.status == "failed":
        print(f"oracle: failed: {answer.solution.reason}", file=sys.stderr)
    return EXIT_CODES[answer.solution.status]


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    try:
        return run(args)
    except (AhvError, OSError) as exc:  # bad input 2, the toolchain or the disk 1: one line
        return report(exc, parser().prog)


if __name__ == "__main__":
    sys.exit(main())
