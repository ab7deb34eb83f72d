"""`python -m ahv_codegen.sim`: run a closed-loop scenario and write its numbers and time series.

Exit codes: 0 done, 2 bad input (one line on stderr, nothing written), 3 the run diverged
(outputs written up to the divergence), 1 the toolchain failed (e.g. no C compiler), 130 and
143 interrupted by SIGINT or SIGTERM (no outputs of the run are left: they are complete or absent).
"""

from __future__ import annotations

import argparse
import signal
import sys
from pathlib import Path
from typing import Any

from tqdm import tqdm

from . import scenario as scenarios
from .build import BuildError
from .cli import OneLineParser
from .design_rules import broken_rules
from .outputs import OutputError, check_writable, write_outputs
from .params import step_counts
from .simulate import SimResult, simulate
from .trim import TrimError

#: The paper's Table 5 (Delta = 20 %), RMS tracking errors: V [m/s], h [m].
PAPER_TABLE5 = {"dsc": (0.089, 0.052), "rbf-dsc-nodamp": (0.078, 0.044), "rbf-dsc": (0.074, 0.038)}
PAPER_NAMES = {"dsc": "traditional DSC", "rbf-dsc-nodamp": "RBF + DSC of ref. [22]",
               "rbf-dsc": "the paper's RBF-DSC"}
#: Above this many steps on a terminal, the run is chunked to drive a progress bar (~1 s).
PROGRESS_STEPS = 400_000


class InputError(ValueError):
    """Bad command-line input: exit code 2."""


class Interrupted(BaseException):
    """SIGINT or SIGTERM arrived: stop, write nothing more, exit 128 + signal number."""

    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.exit_code = 128 + signum


def _raise_interrupted(signum: int, _frame) -> None:
    raise Interrupted(signum)


def install_signal_handlers() -> None:
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, _raise_interrupted)


def parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog="python -m ahv_codegen.sim",
                description="Run the RBF-DSC closed loop on the AHV (default: the paper scenario).")
    p.add_argument("--scenario", default="paper",
                   help=f"builtin name ({', '.join(scenarios.builtin_names())}) or a TOML file")
    p.add_argument("--controller", help=f"one of {', '.join(scenarios.CONTROLLERS)}")
    p.add_argument("--delta", type=float, help="parameter uncertainty, e.g. 0.2 for 20 %%")
    p.add_argument("--t-final", type=float, help="run length [s]")
    p.add_argument("--dt", type=float, help="step [s]")
    p.add_argument("--out", type=Path, help="output folder (default: results/<scenario name>)")
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
    p.add_argument("--compare", action="store_true",
                   help="run rbf-dsc, dsc and rbf-dsc-nodamp at 10 %% and 20 %% (Table 5)")
    return p


_FLAG_KEYS = {"controller": ("controller",), "delta": ("uncertainty", "delta"),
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


def run_one(s: dict[str, Any], quiet: bool) -> SimResult:
    n_steps = step_counts(s)[0]
    if quiet or not sys.stderr.isatty() or n_steps < PROGRESS_STEPS:
        return simulate(s)
    with tqdm(total=n_steps, unit="step", unit_scale=True, desc=s["controller"],
              file=sys.stderr) as bar:
        return simulate(s, chunk_steps=PROGRESS_STEPS // 8, on_chunk=bar.update)


def summary_table(result: SimResult) -> str:
    m = result.metrics
    paper = PAPER_TABLE5.get(m["controller"]) if abs(m["delta"] - 0.2) < 1e-12 else None
    lines = [f"{result.scenario['name']}: {m['controller']}, Delta = {m['delta']:.0%}, "
             f"{m['t_final']:g} s at dt = {m['dt']:g} s, {m['steps']} steps, "
             f"{m['wall_seconds']:.2f} s wall",
             f"{'':22}{'V [m/s]':>12}{'h [m]':>12}",
             f"{'RMS error, whole run':22}{m['rms_V']:12.4g}{m['rms_h']:12.4g}",
             f"{'RMS error, after switch':22}{m['rms_V_after']:12.4g}{m['rms_h_after']:12.4g}",
             f"{'max |error|':22}{m['max_abs_V']:12.4g}{m['max_abs_h']:12.4g}"]
    if paper:
        lines.append(f"{'paper Table 5 (RMS)':22}{paper[0]:12.4g}{paper[1]:12.4g}")
    lines.append(f"controls: total variation {m['tv_eta_c']:.4g} /s (eta_c), "
                 f"{m['tv_delta_e']:.4g} rad/s (delta_e)")
    return "\n".join(lines)


def compare(base: dict[str, Any], quiet: bool) -> str:
    """Table-5-style comparison: three controllers at Delta = 10 % and 20 %."""
    rows = [f"{'controller':18}{'Delta':>7}{'rms_V':>10}{'rms_h':>10}{'rms_V_after':>13}"
            f"{'rms_h_after':>13}{'max|e_V|':>10}{'max|e_h|':>10}   paper (Table 5, 20 %)"]
    for delta in (0.1, 0.2):
        for controller in ("dsc", "rbf-dsc-nodamp", "rbf-dsc"):
            s = {**base, "controller": controller,
                 "uncertainty": {**base["uncertainty"], "delta": delta}}
            m = run_one(s, quiet).metrics
            paper = PAPER_TABLE5[controller] if delta == 0.2 else None
            note = f"{paper[0]:.3f} / {paper[1]:.3f}  {PAPER_NAMES[controller]}" if paper else ""
            flag = "  DIVERGED" if m["diverged"] else ""
            rows.append(f"{controller:18}{delta:>7.0%}{m['rms_V']:10.4f}{m['rms_h']:10.4f}"
                        f"{m['rms_V_after']:13.4f}{m['rms_h_after']:13.4f}{m['max_abs_V']:10.4f}"
                        f"{m['max_abs_h']:10.4f}   {note}{flag}")
    return "\n".join(rows)


def main(argv: list[str] | None = None) -> int:
    install_signal_handlers()
    try:
        return _main(argv)
    except Interrupted as stop:
        print(f"interrupted by signal {stop.exit_code - 128}: no outputs written",
              file=sys.stderr)
        return stop.exit_code


def _main(argv: list[str] | None) -> int:
    args = parser().parse_args(argv)
    try:
        s = scenarios.load(args.scenario, overrides_from(args))
        out = args.out or Path("results") / s["name"]
        if args.compare:
            print(compare(s, args.quiet))
            return 0
        check_writable(out)
        for rule in broken_rules(s):
            print(f"warning: design rule: {rule}", file=sys.stderr)
        result = run_one(s, args.quiet)
        write_outputs(out, result)
    except (scenarios.ScenarioError, InputError, TrimError, OutputError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except (BuildError, OSError) as exc:  # toolchain or I/O (outputs.WriteError): one line
        print(f"error: {exc}", file=sys.stderr)
        return 1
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


if __name__ == "__main__":
    sys.exit(main())
