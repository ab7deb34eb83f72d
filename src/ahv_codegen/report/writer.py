"""`python -m ahv_codegen.report --out DIR`: the paper's figures and Table 5 as a report.

(1) compute: every run the report needs, into a ReportData (report_data.py; cached in
DIR/runs/ as .npz keyed by a hash of each resolved scenario, so a second call does not
simulate); (2) plot: one function per figure (figures.py); (3) write: each figure as PNG and
PDF and DIR/report.md, every file to a temporary name first and renamed into place.

Exit codes: 0 done, 2 bad input (one line on stderr), 3 a run diverged (the report is written
and says which), 1 the toolchain failed or a file could not be written (one line), 130 / 143
SIGINT / SIGTERM (a compile in flight is ended with its temporary file; finished runs are kept).
"""

from __future__ import annotations

import argparse
import io
import sys
from pathlib import Path

from matplotlib import rc_context
from matplotlib.figure import Figure

from ..core import controllers
from ..core.atomic import write_atomic
from ..core.errors import AhvError, report
from ..cli.app import OneLineParser
from ..derive.loop_layout import NET_NAMES
from .figures import FIGURES, NET_LABEL, STYLE, VARIANT_LABELS, pct
from ..sim.outputs import check_writable
from .data import (CONTROLLERS, DELTAS, NET_TERMS, VARIANT_DELTA, VELOCITY_NETS,
                          ReportData, approx_errors, compute, run_key)
from ..cli.sim import PAPER_NAMES, PAPER_TABLE5, Interrupted, install_signal_handlers

FORMATS = ("png", "pdf")
PNG_DPI = 150
REPORT = "report.md"


def figure_bytes(fig: Figure, fmt: str) -> bytes:
    """The figure as PNG or PDF, drawn under the report's style (ticks are made at draw time)."""
    buffer = io.BytesIO()
    with rc_context(STYLE):
        if fmt == "pdf":
            fig.savefig(buffer, format="pdf", metadata={"CreationDate": None})
        else:
            fig.savefig(buffer, format=fmt, dpi=PNG_DPI, metadata={"Software": None})
    return buffer.getvalue()


def table5(data: ReportData) -> str:
    head = ("| controller | Δ | RMS e_V [m/s] | RMS e_h [m] | RMS e_V after switch [m/s] | "
            "RMS e_h after switch [m] | max abs e_V [m/s] | max abs e_h [m] | "
            "paper Table 5 (RMS V / h) |\n|---|---|---|---|---|---|---|---|---|")
    rows = [head]
    for delta in sorted(DELTAS, reverse=True):
        for c in CONTROLLERS:
            m = data.run(c, delta).metrics
            paper = (f"{PAPER_TABLE5[c][0]:.3f} / {PAPER_TABLE5[c][1]:.3f}"
                     if abs(delta - 0.2) < 1e-12 else "–")
            flag = " (diverged)" if m["diverged"] else ""
            numbers = " | ".join(f"{m[k]:.3g}" for k in ("rms_V", "rms_h", "rms_V_after",
                                                         "rms_h_after", "max_abs_V", "max_abs_h"))
            rows.append(f"| {PAPER_NAMES[c]} (`{c}`){flag} | {pct(delta)} | {numbers} | {paper} |")
    return "\n".join(rows)


def error_table(data: ReportData) -> str:
    errors, ends = approx_errors(data), approx_errors(data, end=True)
    last = f"last {data.end_window[1] - data.end_window[0]:g} s"
    rows = ["| net | approximates (true − nominal) | "
            + " | ".join(f"Δ = {pct(d)}, t in [{data.window[0]:g}, {data.window[1]:g}] s"
                         for d in DELTAS) + " | "
            + " | ".join(f"Δ = {pct(d)}, {last}" for d in DELTAS) + " | measure |",
            "|---|---|" + "---|" * (2 * len(DELTAS)) + "---|"]
    for net in NET_NAMES:
        es = [errors[run_key(controllers.DEFAULT, d), net] for d in DELTAS]
        late = [ends[run_key(controllers.DEFAULT, d), net] for d in DELTAS]
        term, unit = NET_TERMS[net]
        measure = ("RMS(RBF − true) / RMS(true)" if all(e.normalised for e in es) else
                   f"absolute RMS(RBF − true) [{unit}]: the true term is identically zero for "
                   "this model (h' = V sin γ has no uncertain parameter), nothing to normalise by")
        rows.append(f"| {NET_LABEL[net]} | {term} [{unit}] | "
                    + " | ".join(f"{e.value:.3g}" for e in es + late) + f" | {measure} |")
    return "\n".join(rows)


def variant_table(data: ReportData) -> str:
    keys = [run_key(controllers.DEFAULT, VARIANT_DELTA)] + [run_key(controllers.DEFAULT, VARIANT_DELTA, name)
                                                  for name in data.variants]
    errors = approx_errors(data, nets=VELOCITY_NETS, keys=keys)
    heads = ["default"] + [VARIANT_LABELS[name] for name in data.variants]
    rows = ["| net | " + " | ".join(heads) + " |", "|---|" + "---|" * len(heads)]
    for net in VELOCITY_NETS:
        i = NET_NAMES.index(net)
        cells = []
        for key in keys:
            rbf = data.runs[key].scenario["rbf"]
            cells.append(f"{errors[key, net].value:.3g} ({rbf['centres'][i]} centres, "
                         f"width {rbf['width'][i]:.3g})")
        rows.append(f"| {NET_LABEL[net]} | " + " | ".join(cells) + " |")
    return "\n".join(rows)


def _signs(data: ReportData) -> str:
    signs = data.run(controllers.DEFAULT, DELTAS[-1]).scenario["uncertainty"]["signs"]
    names = ("m", "S", "ρ", "I_yy", "c̄", "c_e")
    return ", ".join(f"{n} {'+' if x >= 0 else '−'}{abs(x):g}Δ".replace("1Δ", "Δ")
                     for n, x in zip(names, signs))


def report_markdown(data: ReportData) -> str:
    lines = ["# The paper's figures and Table 5, reproduced",
             "",
             "Generated by `python -m ahv_codegen.report`. The paper scenario "
             f"(`src/ahv_codegen/scenarios/paper.toml`): {data.t_final:g} s from trim at Mach 15, "
             "50 m/s and 50 m reference steps, parameter uncertainty Δ (signs "
             f"{_signs(data)}) switched on at t = {data.t_switch:g} s. Figures 1-17 follow the "
             "paper's "
             "numbering; 18-21 go beyond it. Each figure is also in the folder as PDF.", ""]
    if data.diverged:
        lines += ["**Diverged runs:** " + ", ".join(
            f"{r.label} ({r.metrics['divergence']['reason']} at t = "
            f"{r.metrics['divergence']['time']:g} s)" for r in data.diverged), ""]
    lines += ["## Table 5: RMS tracking errors", "",
              "Our three controllers at Δ = 20 % and 10 %, whole run and after the switch, "
              "beside the paper's Table 5 (Δ = 20 %, whole run; the paper gives no units, ours are "
              "m/s and m).", "", table5(data), "",
              "## RBF approximation error after convergence", "",
              f"RMS of (RBF output − true term) over t in [{data.window[0]:g}, "
              f"{data.window[1]:g}] s after convergence, and over the last "
              f"{data.end_window[1] - data.end_window[0]:g} s of the run (normalised by the same "
              "RMS of the true term over the longer window), RBF-DSC runs.", "",
              error_table(data), "",
              f"The velocity nets with the structural variants of Figures 15-17 (Δ = "
              f"{pct(VARIANT_DELTA)}), normalised RMS error over the same window:", "",
              variant_table(data), ""]
    for spec in FIGURES:
        heading = f"Figure {spec.number}: {spec.title}"
        if not spec.paper:
            heading += " (beyond the paper)"
        lines += [f"## {heading}", "", f"![Figure {spec.number}]({spec.stem}.png)", "",
                  spec.caption(data) + f" [PDF]({spec.stem}.pdf)", ""]
    return "\n".join(lines)


def render(data: ReportData) -> dict[str, Figure]:
    """Every figure of the report, by file stem, in order."""
    return {spec.stem: spec.plot(data) for spec in FIGURES}


def write_report(out: Path, data: ReportData,
                 figures: dict[str, Figure] | None = None) -> list[Path]:
    """Every figure (rendered from data unless given) as PNG and PDF, then report.md; each
    file renamed into place."""
    figures = figures or render(data)
    written = []
    for spec in FIGURES:
        fig = figures[spec.stem]
        for fmt in FORMATS:
            path = out / f"{spec.stem}.{fmt}"
            write_atomic(path, figure_bytes(fig, fmt))
            written.append(path)
            fig.set_layout_engine("none")  # laid out by the first save: keep it for the next
    path = out / REPORT
    write_atomic(path, report_markdown(data).encode())
    return written + [path]


def parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog="python -m ahv_codegen.report",
                description="Run (or reuse) the paper scenario's runs and write the figures "
                            "(PNG, PDF) and report.md.")
    p.add_argument("--out", type=Path, default=Path("results/report"),
                   help="output folder (default: results/report); runs are cached in OUT/runs")
    p.add_argument("--fresh", action="store_true", help="simulate again, ignoring the cache")
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
    return p


def main(argv: list[str] | None = None) -> int:
    install_signal_handlers()  # SIGTERM too ends a compile in flight (its temporary file removed)
    try:
        return _main(argv)
    except Interrupted as stop:
        print(f"interrupted by signal {stop.exit_code - 128}", file=sys.stderr)
        return stop.exit_code


def _main(argv: list[str] | None) -> int:
    args = parser().parse_args(argv)
    say = (lambda text: None) if args.quiet else (lambda text: print(text, file=sys.stderr))
    try:
        check_writable(args.out)
        data = compute(args.out / "runs", fresh=args.fresh, progress=say)
        written = write_report(args.out, data)
    except (AhvError, OSError) as exc:  # bad input 2, the toolchain or the disk 1: one line
        return report(exc)
    if not args.quiet:
        print(f"wrote {args.out / REPORT} and {len(written) - 1} figure files")
    for run in data.diverged:
        print(f"diverged: {run.label}: {run.metrics['divergence']['reason']} at t = "
              f"{run.metrics['divergence']['time']:g} s", file=sys.stderr)
    return 3 if data.diverged else 0


if __name__ == "__main__":
    sys.exit(main())
