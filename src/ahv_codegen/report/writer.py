"""The paper's figures and Table 5 as a report (the command: `ahv report --out DIR`), or
Figures 1-4 of another scenario (`ahv report --scenario NAME`).

(1) compute: every run the report needs, into a ReportData (data.py; cached in
DIR/runs/ as .npz keyed by a hash of each resolved scenario, so a second call does not
simulate); (2) plot: one function per figure (figures.py; scenario_figures.py for another
scenario); (3) write: each figure as PNG and PDF and DIR/report.md, every file to a temporary
name first and renamed into place.
"""

from __future__ import annotations

import io
from pathlib import Path

from matplotlib import rc_context
from matplotlib.figure import Figure

from ..core import controllers
from ..core.controllers import PAPER_TABLE5
from ..core.atomic import write_atomic
from . import drawn, scenario_figures
from .figures import FIGURES, FigureSpec
from .scenario_captions import setting
from .page import Block, html_page, markdown
from .labels import NET_LABEL, STYLE, VARIANT_LABELS, paper_row_text, pct
from .data import (CONTROLLERS, DELTAS, NET_NAMES, NET_TERMS, VARIANT_DELTA, VELOCITY_NETS,
                          ReportData, approx_errors, compute, run_key)  # noqa: F401 (compute: the report's runs)

FORMATS = ("png", "pdf")
PNG_DPI = 150
REPORT = "report.md"
#: The runs' cache and the record of the figures drawn, under the output folder.
RUNS = "runs"
PAGE = "index.html"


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
            paper = (f"{PAPER_TABLE5[c][0]:.3f} / {PAPER_TABLE5[c][1]:.3f} ({paper_row_text(c)})"
                     if abs(delta - 0.2) < 1e-12 else "–")
            flag = " (diverged)" if m["diverged"] else ""
            numbers = " | ".join(f"{m[k]:.3g}" for k in ("rms_V", "rms_h", "rms_V_after",
                                                         "rms_h_after", "max_abs_V", "max_abs_h"))
            rows.append(f"| {controllers.spec(c).label} (`{c}`){flag} | {pct(delta)} | "
                        f"{numbers} | {paper} |")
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


def report_blocks(data: ReportData) -> list[Block]:
    """The report's content once, in order; report.md and index.html are two renderings of it."""
    if not data.paper:
        return scenario_blocks(data)
    blocks = [Block("h1", "The paper's figures and Table 5, reproduced"),
              Block("p", "Generated by `python -m ahv_codegen.report`. The paper scenario "
                    f"(`src/ahv_codegen/scenarios/paper.toml`): {data.t_final:g} s from trim at "
                    "Mach 15, 50 m/s and 50 m reference steps, parameter uncertainty Δ (signs "
                    f"{_signs(data)}) switched on at t = {data.t_switch:g} s. Figures 1-17 "
                    "follow the paper's numbering; 18-21 go beyond it. Each figure is also in "
                    "the folder as PDF.")]
    blocks += _diverged(data)
    blocks += [Block("h2", "Table 5: RMS tracking errors"),
               Block("p", "Our three controllers at Δ = 20 % and 10 %, whole run and after the "
                     "switch, beside the paper's Table 5 (Δ = 20 %, whole run; the paper gives "
                     "no units, ours are m/s and m)."),
               Block("table", table5(data)),
               Block("h2", "RBF approximation error after convergence"),
               Block("p", f"RMS of (RBF output − true term) over t in [{data.window[0]:g}, "
                     f"{data.window[1]:g}] s after convergence, and over the last "
                     f"{data.end_window[1] - data.end_window[0]:g} s of the run (normalised by "
                     "the same RMS of the true term over the longer window), RBF-DSC runs."),
               Block("table", error_table(data)),
               Block("p", "The velocity nets with the structural variants of Figures 15-17 (Δ = "
                     f"{pct(VARIANT_DELTA)}), normalised RMS error over the same window:"),
               Block("table", variant_table(data))]
    return blocks + _figure_blocks(data)


def _diverged(data: ReportData) -> list[Block]:
    if not data.diverged:
        return []
    return [Block("p", "**Diverged runs:** " + ", ".join(
        f"{r.label} ({r.metrics['divergence']['reason']} at t = "
        f"{r.metrics['divergence']['time']:g} s)" for r in data.diverged))]


def _figure_blocks(data: ReportData) -> list[Block]:
    blocks = []
    for spec in figure_specs(data):
        heading = f"Figure {spec.number}: {spec.title}"
        if not spec.paper:
            heading += " (beyond the paper)"
        blocks += [Block("h2", heading),
                   Block("figure", spec.caption(data), stem=spec.stem, number=spec.number)]
    return blocks


def scenario_blocks(data: ReportData) -> list[Block]:
    """The report of another scenario than the paper's: its Figures 1-4, and why only those."""
    numbers = [spec.number for spec in figure_specs(data)]
    return [Block("h1", f"Figures {numbers[0]}-{numbers[-1]} of the paper's report for "
                        f"scenario `{data.base['name']}`"),
            Block("p", "Generated by `ahv report --scenario`. " + setting(data) + " The "
                  f"paper's three controllers at Δ = {' and '.join(pct(d) for d in DELTAS)}, "
                  f"{data.t_final:g} s each unless a run diverges. Each figure is also in the "
                  "folder as PDF."),
            Block("p", f"Figures {numbers[0]}-{numbers[-1]} only: they are made of what "
                  "every model's loop logs (its outputs and their references, the tracking "
                  "errors, its inputs and the commands, its states), named as its definition "
                  "names them; Figures 5-21 (the RBF nets against their terms, the weights, "
                  "the net variants, the Lyapunov parts, the controllers compared) are written "
                  "for the paper's vehicle, its nets' terms and units and the paper's "
                  "discussion, and are drawn for the paper scenario only (`ahv report`)."),
            *_diverged(data), *_figure_blocks(data)]


def figure_specs(data: ReportData) -> tuple[FigureSpec, ...]:
    """The figures of data's report: the paper's, or another scenario's Figures 1-4."""
    return FIGURES if data.paper else scenario_figures.specs(data)


def report_markdown(data: ReportData) -> str:
    return markdown(report_blocks(data))


def render(data: ReportData) -> dict[str, Figure]:
    """Every figure of the report, by file stem, in order."""
    return {spec.stem: spec.plot(data) for spec in figure_specs(data)}


def write_report(out: Path, data: ReportData,
                 figures: dict[str, Figure] | None = None) -> list[Path]:
    """Every figure as PNG and PDF, then report.md and index.html; each file renamed into place.

    Figures given are drawn; otherwise each is rendered from data and drawn unless DIR/runs
    records it drawn from the same data by the same code (drawn.py).
    """
    cache, code = out / RUNS, drawn.code_digest()
    record = drawn.read_record(cache) if data.digest and figures is None else {}
    written = []
    for spec in figure_specs(data):
        files = [out / f"{spec.stem}.{fmt}" for fmt in FORMATS]
        key = drawn.figure_key(data.digest, spec.stem, code)
        if figures is None and data.digest and drawn.up_to_date(record, spec.stem, key, files):
            written += files
            continue
        fig = figures[spec.stem] if figures is not None else spec.plot(data)
        for path in files:
            write_atomic(path, figure_bytes(fig, path.suffix[1:]))
            fig.set_layout_engine("none")  # laid out by the first save: keep it for the next
        written += files
        record[spec.stem] = drawn.entry(key, files)
    if data.digest and cache.is_dir():
        drawn.write_record(cache, record)
    blocks = report_blocks(data)
    pages = [(out / REPORT, markdown(blocks)), (out / PAGE, html_page(blocks))]
    for path, text in pages:
        write_atomic(path, text.encode())
    return written + [path for path, _ in pages]
