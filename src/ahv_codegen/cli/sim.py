"""`ahv sim`: run a closed-loop scenario and write its numbers and time series (exit codes:
ahv_codegen.cli; 3: the run diverged, its outputs written up to the divergence)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from tqdm import tqdm

from ..core import controllers
from ..core import scenario as scenarios
from ..core.atomic import write_atomic
from ..core.errors import InputError
from . import entry
from .app import add_model_flag, command_parser
from ..derive.models import DEFAULT
from ..core.design_rules import broken_rules
from ..sim.outputs import check_writable, fmt, write_outputs
from ..compiled.params import step_counts
from ..core.scenario import model_of
from ..sim.open_loop import (STATE_FILE, open_loop_files, open_loop_run, run_metrics,
                             state_steps, states_bytes)
from ..sim.simulate import SimResult, simulate

#: Above this many steps on a terminal, a progress bar follows the run's slices (~1 s).
PROGRESS_STEPS = 400_000


#: What an interrupted run leaves: its outputs are complete or absent.
INTERRUPTED = "no outputs written"


def parser() -> argparse.ArgumentParser:
    p = command_parser("sim", "Run the RBF-DSC closed loop on a model (default: the AHV, the "
                                 "paper scenario).")
    p.add_argument("--scenario", default="paper",
                   help=f"builtin name ({', '.join(scenarios.builtin_names())}) or a TOML file")
    add_model_flag(p)
    p.add_argument("--plant", help="the model the plant integrates, when not the controller's "
                                   "(--model): a builtin name or a model file with its states, "
                                   "inputs and parameters")
    p.add_argument("--controller", help=f"one of {', '.join(controllers.NAMES)}")
    p.add_argument("--delta", type=float, help="parameter uncertainty, e.g. 0.2 for 20 %%")
    p.add_argument("--t-final", type=float, help="run length [s]")
    p.add_argument("--dt", type=float, help="step [s]")
    p.add_argument("--out", type=Path, help="output folder (default: results/<scenario name>)")
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
    p.add_argument("--compare", action="store_true",
                   help="run dsc, rbf-dsc-nodamp, rbf-dsc and rbf-dsc-robust at 10 %% and 20 %% "
                        "(Table 5; at "
                        "--delta only if given; with --out also compare.txt and compare.json)")
    p.add_argument("--state-at", type=float, nargs="+", metavar="T",
                   help=f"also write the full loop state at these times [s] ({STATE_FILE}: "
                        "what oracle --from reads)")
    p.add_argument("--inputs", type=Path, metavar="FILE",
                   help="no controller: drive the plant open loop through the scenario's "
                        "actuators by the commands of FILE (CSV: t, then one column per input, "
                        "each row held until the next), from the trim at its first time")
    p.add_argument("--from", dest="from_run", type=Path, metavar="RUN_DIR",
                   help=f"with --inputs: start from the loop state RUN_DIR logged then ({STATE_FILE})")
    return p


_FLAG_KEYS = {"model": ("model",), "plant": ("plant",), "controller": ("controller",), "delta": ("uncertainty", "delta"),
              "t_final": ("t_final",), "dt": ("dt",)}


def overrides_from(args: argparse.Namespace) -> dict[str, Any]:
    """The scenario keys the flags set, each validated under its flag's name."""
    out: dict[str, Any] = {}
    for attr, path in _FLAG_KEYS.items():
        value = getattr(args, attr)
        if value is None:
            continue
        piece: dict[str, Any] = {path[-1]: value}
        for key in reversed(path[:-1]):
            piece = {key: piece}
        try:
            scenarios.validate(piece)
        except scenarios.ScenarioError as exc:
            raise InputError(f"--{attr.replace('_', '-')}: {exc}") from None
        for key, val in piece.items():
            out[key] = {**out.get(key, {}), **val} if isinstance(val, dict) else val
    return out


def results_name(s: dict[str, Any]) -> str:
    """The default output folder's name: the scenario's, and the model's unless the default."""
    name = model_of(s).name
    return s["name"] if name in (DEFAULT, s["name"]) else f"{s['name']}-{name}"


def run_one(s: dict[str, Any], quiet: bool, state_at: tuple[int, ...] = ()) -> SimResult:
    n_steps = step_counts(s)[0]
    if quiet or not sys.stderr.isatty() or n_steps < PROGRESS_STEPS:
        return simulate(s, state_steps=state_at)
    with tqdm(total=n_steps, unit="step", unit_scale=True, desc=s["controller"],
              file=sys.stderr) as bar:
        return simulate(s, on_chunk=bar.update, state_steps=state_at)


def open_loop_main(args: argparse.Namespace, s: dict[str, Any], out: Path) -> int:
    """sim --inputs: the open-loop run's files; exit 3 if it left the envelope."""
    check_writable(out)
    r = open_loop_run(s, args.inputs, args.from_run)
    for name, data in open_loop_files(s, r).items():
        write_atomic(out / name, data)
    if not args.quiet:
        m = run_metrics(s, r)
        print(f"open loop from t = {m['t_start']:g} s, {m['steps']} steps: {m['status']}; "
              + ", ".join(f"rms_{o.state} {fmt(m[f'rms_{o.state}'], '.4g')}"
                          for o in model_of(s).outputs))
        print(f"wrote {out}/metrics.json, timeseries.csv, timeseries.npz, scenario.toml")
    if r.violation:
        print(f"diverged: {r.violation}", file=sys.stderr)
        return 3
    return 0


def paper_row(s: dict[str, Any]) -> controllers.PaperRow | None:
    """The paper's Table 5 row for s's controller if s is the paper's experiment (its scenario at
    Delta = 20 %, whatever the name), else None: the paper's numbers are for that run only."""
    row = controllers.spec(s["controller"]).paper
    paper = scenarios.load("paper", {"controller": s["controller"]})
    same = {**s, "name": paper["name"]} == paper and s["uncertainty"]["delta"] == 0.2
    return row if same else None


def summary_table(result: SimResult) -> str:
    m = result.metrics
    paper = paper_row(result.scenario)
    definition = model_of(result.scenario)
    name = definition.name
    model = "" if name in (DEFAULT, result.scenario["name"]) else f" on {name}"
    plant = result.scenario.get("plant")
    if plant and plant != result.scenario["model"]:
        model += f" (plant {model_of({'model': plant}).name})"
    ys = [o.state for o in definition.outputs]

    def row(label: str, key: str) -> str:
        return f"{label:24}" + "".join(fmt(m[key.format(y)]) for y in ys)

    units = "".join(f"{f'{y} [{definition.unit_of(y)}]':>12}" for y in ys)
    lines = [f"{result.scenario['name']}{model}: {m['controller']}, Delta = {m['delta']:g}, "
             f"{m['t_final']:g} s at dt = {m['dt']:g} s, {m['steps']} steps, "
             f"{m['wall_seconds']:.2f} s wall, status {m['status']}",
             f"{'':24}{units}",
             row("RMS error, whole run", "rms_{}"),
             row("RMS error, after switch", "rms_{}_after"),
             row("max |error|", "max_abs_{}"),
             row("max |error|, final", "max_abs_{}_final")]
    if paper:
        lines.append(f"{'paper Table 5 (RMS)':24}{paper.rms_V:12.4g}{paper.rms_h:12.4g}")
    us = [(u, definition.unit_of(u)) for u in definition.input_names]
    lagged = definition.loop.lagged_input
    rate = ", ".join(f"{fmt(m[f'tv_{u}'], '.4g')} {'/s' if unit == '-' else unit + '/s'} ({u})"
                     for u, unit in us)
    sat = ", ".join(f"{fmt(m[f'sat_{u}'], '.3%')} ({u})" for u, _ in us)
    lag_unit = definition.unit_of(lagged)
    lines.append(f"controls: total variation {rate}; at a limit {sat} of the steps; oscillation "
                 f"of {lagged} {fmt(m[f'osc_{lagged}'], '.3g')} "
                 f"{'/s' if lag_unit == '-' else lag_unit + '/s'}")
    return "\n".join(lines)


COMPARED = controllers.NAMES


def compare(base: dict[str, Any], quiet: bool, deltas: tuple[float, ...]) -> tuple[str, list]:
    """Table-5-style comparison: every controller at each Delta; (table, metrics list)."""
    ys = [o.state for o in model_of(base).outputs]
    head = ("".join(f"{'rms_' + y:>10}" for y in ys)
            + "".join(f"{'rms_' + y + '_after':>13}" for y in ys)
            + "".join(f"{'max|e_' + y + '|':>10}" for y in ys))
    rows = [f"{'controller':18}{'Delta':>7}{head}  status     paper (Table 5, 20 %)"]
    records = []
    for delta in deltas:
        for controller in COMPARED:
            s = {**base, "controller": controller,
                 "uncertainty": {**base["uncertainty"], "delta": delta}}
            m = run_one(s, quiet).metrics
            records.append(m)
            paper = paper_row(s)
            note = f"{paper.rms_V:.3f} / {paper.rms_h:.3f}  {paper.name}" if paper else ""
            if controllers.spec(controller).paper is None:
                note = "this project's robust controller (not in the paper)"
            values = ("".join(fmt(m[f"rms_{y}"], "10.4f") for y in ys)
                      + "".join(fmt(m[f"rms_{y}_after"], "13.4f") for y in ys)
                      + "".join(fmt(m[f"max_abs_{y}"], "10.4f") for y in ys))
            rows.append(f"{controller:18}{delta:>7g}{values}  {m['status']:11}{note}")
    return "\n".join(rows), records


def write_compare(out: Path, table: str, records: list) -> None:
    """compare.txt (the table) and compare.json (every run's metrics), each renamed into place."""
    write_atomic(out / "compare.txt", (table + "\n").encode())
    write_atomic(out / "compare.json", (json.dumps(records, indent=2) + "\n").encode())


def warnings(s: dict[str, Any]) -> list[str]:
    """What the run will do that its scenario may not mean: broken design rules, an uncertainty
    whose switch time the scenario sets (not the paper's) but the run never reaches (a run
    shortened below the paper's switch is a short run, not a mistake)."""
    lines = [f"design rule: {rule}" for rule in broken_rules(s)]
    unc, paper = s["uncertainty"], scenarios.load("paper")["uncertainty"]
    if unc["delta"] > 0 and unc["t_switch"] >= s["t_final"] and unc["t_switch"] != paper["t_switch"]:
        lines.append(f"uncertainty.t_switch = {unc['t_switch']:g} s is not below t_final = "
                     f"{s['t_final']:g} s: the uncertainty (Delta = {unc['delta']:g}) never "
                     "switches on")
    return lines


def run(args: argparse.Namespace) -> int:
    if args.compare and args.controller:
        raise InputError("--controller: not with --compare, which runs "
                         + ", ".join(COMPARED))
    s = scenarios.load(args.scenario, overrides_from(args))
    out = args.out or Path("results") / results_name(s)
    if args.compare:
        if args.out:
            check_writable(out)
        table, records = compare(s, args.quiet, (s["uncertainty"]["delta"],)
                                 if args.delta is not None else (0.1, 0.2))
        print(table)
        if args.out:
            write_compare(out, table, records)
            print(f"wrote {out}/compare.txt, compare.json")
        return 0
    if not args.out and (out / "metrics.json").exists() and overrides_from(args):
        print(f"note: {out}/ holds a run of scenario {s['name']!r}; this run with other "
              "flags replaces it (give --out to keep both)", file=sys.stderr)
    if args.from_run and not args.inputs:
        raise InputError("--from: only with --inputs")
    if args.inputs:
        return open_loop_main(args, s, out)
    state_at = state_steps(args.state_at, s)
    check_writable(out)
    for line in warnings(s):
        print(f"warning: {line}", file=sys.stderr)
    result = run_one(s, args.quiet, state_at)
    write_outputs(out, result)
    if state_at:
        write_atomic(out / STATE_FILE, states_bytes(s, result.states))
    if not args.quiet:
        print(summary_table(result))
        print(f"wrote {out}/metrics.json, timeseries.csv, timeseries.npz, scenario.toml")
    if result.divergence:
        d = result.divergence
        state = ", ".join(f"{v:.6g}" for v in d.state)
        print(f"diverged: {d.reason} at t = {d.time:.6g} s (step {d.step}); state x = [{state}]",
              file=sys.stderr)
        return 3
    return 0



main = entry("sim")
