"""A campaign's summary: summary.csv (a row per run), summary.json (aggregates) and PNG plots.

Everything here is computed from the run records alone (the JSON of DIR/runs/*.json), sorted by
run, so a resumed campaign summarises exactly like an uninterrupted one. Wall-clock numbers are
kept out of summary.csv and sit under "timing" in summary.json, the one part that varies.
Aggregates (worst case, percentiles, mean) are over the runs that did not diverge; diverged runs
are counted and listed with their reason and time.
"""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path
from typing import Any, Mapping, Sequence

from .atomic import write_atomic

PARAM_COLUMNS = ("p_m", "p_S", "p_rho", "p_Iyy", "p_cbar", "p_ce")
METRICS = ("rms_V", "rms_h", "rms_V_after", "rms_h_after", "max_abs_V", "max_abs_h",
           "max_abs_V_after", "max_abs_h_after", "tv_eta_c", "tv_delta_e", "guard_steps")
DEFINITION_COLUMNS = ("run", "kind", "point", "label", "delta", "controller", "t_switch")
CSV_COLUMNS = (*DEFINITION_COLUMNS, *PARAM_COLUMNS, *METRICS, "steps", "diverged",
               "diverged_reason", "diverged_time")
PERCENTILES = (50, 90, 99)
SERIES_COLUMNS = ("t", "V", "h", "V_ref", "h_ref", "e_V", "e_h", "eta_c", "delta_e", "alpha")
GROUP_KEYS = ("delta", "controller", "t_switch")


def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "1" if value else "0"
    return repr(value) if isinstance(value, float) else str(value)


def csv_row(record: Mapping[str, Any]) -> list[str]:
    d, m, stop = record["definition"], record["metrics"], record["divergence"]
    values = [d[k] for k in DEFINITION_COLUMNS] + list(d["p"]) + [m[k] for k in METRICS]
    values += [m["steps"], m["diverged"], stop and stop["reason"], stop and stop["time"]]
    return [_cell(v) for v in values]


def summary_csv(records: Sequence[Mapping[str, Any]]) -> str:
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(CSV_COLUMNS)
    for record in sorted(records, key=lambda r: r["run"]):
        writer.writerow(csv_row(record))
    return buffer.getvalue()


def describe(record: Mapping[str, Any]) -> str:
    d = record["definition"]
    corner = d["kind"] == "corner"
    what = f"corner {d['point']} ({d['label']})" if corner else f"sample {d['point']}"
    return f"{what}, Delta = {d['delta']:g}, {d['controller']}, t_switch = {d['t_switch']:g} s"


def metric_aggregates(records: Sequence[Mapping[str, Any]]) -> dict[str, Any] | None:
    """Worst (max) with its run, percentiles and mean of each metric over non-diverged runs."""
    import numpy as np

    kept = [r for r in records if not r["metrics"]["diverged"]]
    if not kept:
        return None
    out = {}
    for name in METRICS:
        values = np.array([float(r["metrics"][name]) for r in kept])
        worst = int(np.argmax(values))  # the first of equal maxima: the lowest run
        out[name] = {"worst": float(values[worst]), "worst_run": kept[worst]["run"],
                     "worst_case": describe(kept[worst]),
                     **{f"p{q}": float(v) for q, v in zip(PERCENTILES,
                                                          np.percentile(values, PERCENTILES))},
                     "mean": float(values.mean())}
    return out


def _diverged(records: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    return [{"run": r["run"], "case": describe(r), "reason": r["divergence"]["reason"],
             "time": r["divergence"]["time"], "p": r["definition"]["p"]}
            for r in records if r["metrics"]["diverged"]]


def aggregates(definition: Mapping[str, Any], records: Sequence[Mapping[str, Any]]
               ) -> dict[str, Any]:
    """summary.json without "timing": overall and per (delta, controller, t_switch) group."""
    records = sorted(records, key=lambda r: r["run"])
    groups: dict[tuple, list] = {}
    for r in records:
        groups.setdefault(tuple(r["definition"][k] for k in GROUP_KEYS), []).append(r)
    campaign = {k: v for k, v in definition.items() if k != "scenario"}
    campaign["scenario"] = definition["scenario"]["name"]
    diverged = _diverged(records)
    return {
        "campaign": campaign, "runs": len(records), "diverged": len(diverged),
        "diverged_runs": diverged,
        "metrics_over": "runs that did not diverge; worst = largest",
        "metrics": metric_aggregates(records),
        "groups": [{**dict(zip(GROUP_KEYS, key)), "runs": len(rs), "diverged": len(_diverged(rs)),
                    "diverged_runs": [d["run"] for d in _diverged(rs)],
                    "metrics": metric_aggregates(rs)} for key, rs in groups.items()],
    }


def write_summary(out: Path, definition: Mapping[str, Any], records: Sequence[Mapping[str, Any]],
                  timing: Mapping[str, Any]) -> tuple[dict[str, Any], list[Path]]:
    summary = {**aggregates(definition, records), "timing": dict(timing)}
    files = [out / "summary.csv", out / "summary.json"]
    write_atomic(files[0], summary_csv(records).encode())
    write_atomic(files[1], (json.dumps(summary, indent=2) + "\n").encode())
    return summary, files


# --------------------------------------------------------------------------- plots

def worst_runs(summary: Mapping[str, Any]) -> list[int]:
    """The runs whose trajectories are plotted: worst rms_V, worst rms_h, first diverged."""
    wanted = []
    if summary["metrics"]:
        wanted += [summary["metrics"][m]["worst_run"] for m in ("rms_V", "rms_h")]
    if summary["diverged_runs"]:
        wanted.append(summary["diverged_runs"][0]["run"])
    return list(dict.fromkeys(wanted))


def _save(fig: Any, path: Path) -> Path:
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=110)
    write_atomic(path, buffer.getvalue())
    return path


def _histograms(records: Sequence[Mapping[str, Any]], plt: Any, np: Any) -> Any:
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), layout="constrained")
    kept = [r for r in records if not r["metrics"]["diverged"]]
    groups: dict[tuple, list] = {}
    for r in kept:
        groups.setdefault(tuple(r["definition"][k] for k in GROUP_KEYS), []).append(r)
    for ax, name, unit in zip(axes, ("rms_V", "rms_h"), ("m/s", "m")):
        values = np.array([r["metrics"][name] for r in kept], dtype=float)
        logscale = values.size and values.min() > 0 and values.max() > 20 * values.min()
        if logscale:
            bins = np.geomspace(values.min(), values.max(), 31)
            ax.set_xscale("log")
        else:
            bins = 30
        for (delta, controller, t_switch), rs in groups.items():
            ax.hist([r["metrics"][name] for r in rs], bins=bins, histtype="step", linewidth=1.5,
                    label=f"{controller}, Delta = {delta:.0%}, t_s = {t_switch:g} s")
        ax.set_xlabel(f"{name} [{unit}]")
        ax.set_ylabel("runs")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    n_div = len(records) - len(kept)
    fig.suptitle(f"RMS tracking errors of {len(kept)} runs" +
                 (f" ({n_div} diverged runs not shown)" if n_div else ""))
    return fig


def _trajectory(record: Mapping[str, Any], series: Mapping[str, Any], why: str, plt: Any,
                np: Any) -> Any:
    fig, axes = plt.subplots(4, 1, figsize=(9, 9), sharex=True, layout="constrained")
    t = np.asarray(series["t"])
    rows = (("e_V", 1.0, "e_V [m/s]"), ("e_h", 1.0, "e_h [m]"), ("eta_c", 1.0, "eta_c [-]"),
            ("delta_e", 180 / np.pi, "delta_e [deg]"))
    for ax, (name, scale, label) in zip(axes, rows):
        ax.plot(t, np.asarray(series[name]) * scale, linewidth=1.0)
        ax.axvline(record["definition"]["t_switch"], color="grey", linestyle="--", linewidth=0.8)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("t [s]")
    m = record["metrics"]
    note = f"; diverged: {record['divergence']['reason']}" if m["diverged"] else ""
    fig.suptitle(f"{why}: run {record['run']}, {describe(record)}\nrms_V = {m['rms_V']:.4g} m/s, "
                 f"rms_h = {m['rms_h']:.4g} m{note}", fontsize=10)
    return fig


def write_plots(out: Path, records: Sequence[Mapping[str, Any]], summary: Mapping[str, Any],
                series: Mapping[int, Mapping[str, Any]]) -> list[Path]:
    """plots/hist_rms.png and the worst trajectories (series: time series keyed by run)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    folder = out / "plots"
    folder.mkdir(exist_ok=True)
    by_run = {r["run"]: r for r in records}
    figures = [("hist_rms.png", _histograms(records, plt, np))]
    cases = []
    if summary["metrics"]:
        cases += [(f"worst_{m}.png", summary["metrics"][m]["worst_run"], f"worst {m}")
                  for m in ("rms_V", "rms_h")]
    if summary["diverged_runs"]:
        cases.append(("first_diverged.png", summary["diverged_runs"][0]["run"], "first diverged"))
    for name, run, why in cases:
        figures.append((name, _trajectory(by_run[run], series[run], why, plt, np)))
    files = []
    for name, fig in figures:
        files.append(_save(fig, folder / name))
        plt.close(fig)
    return files


def print_table(summary: Mapping[str, Any], out: Path, plots: bool = True) -> str:
    """The stdout report: one line per group, worst cases with their runs."""
    t = summary["timing"]
    rate = f", {t['runs_per_second']:.2f} runs/s" if t["runs_per_second"] else ""
    lines = [f"campaign {out}: {summary['runs']} runs ({t['new_runs']} run now, "
             f"{t['resumed_runs']} already done) in {t['wall_seconds']:.1f} s on "
             f"{t['executor']}{rate}; {summary['diverged']} diverged",
             f"{'controller':16}{'Delta':>7}{'t_switch':>10}{'runs':>6}{'div.':>6}"
             f"{'worst rms_V':>13}{'(run)':>8}{'worst rms_h':>13}{'(run)':>8}"
             f"{'p99 rms_V':>11}{'p99 rms_h':>11}"]
    for g in summary["groups"]:
        m = g["metrics"]
        if m:
            tail = (f"{m['rms_V']['worst']:13.4g}{m['rms_V']['worst_run']:8d}"
                    f"{m['rms_h']['worst']:13.4g}{m['rms_h']['worst_run']:8d}"
                    f"{m['rms_V']['p99']:11.4g}{m['rms_h']['p99']:11.4g}")
        else:
            tail = "   (every run diverged)"
        lines.append(f"{g['controller']:16}{g['delta']:>7.0%}{g['t_switch']:>10g}{g['runs']:>6}"
                     f"{g['diverged']:>6}{tail}")
    for d in summary["diverged_runs"][:10]:
        lines.append(f"diverged: run {d['run']} ({d['case']}): {d['reason']} at t = "
                     f"{d['time']:.6g} s")
    if len(summary["diverged_runs"]) > 10:
        lines.append(f"... and {len(summary['diverged_runs']) - 10} more (summary.json)")
    lines.append(f"wrote {out}/summary.csv, summary.json, runs/" + (", plots/" if plots else ""))
    return "\n".join(lines)
