"""A campaign's summary: summary.csv (a row per run), summary.json (aggregates) and PNG plots.

Everything here is computed from the run records alone (the JSON of DIR/runs/*.json), sorted by
run, so a resumed campaign summarises exactly like an uninterrupted one. Wall-clock numbers are
kept out of summary.csv and sit under "timing" in summary.json, the one part that varies.

Aggregates never drop a failure: worst cases and percentiles are over every run, a diverged run
ranking above every finished run in every metric (reported as the string "diverged" with its
run: JSON has no infinity); lost and oscillating runs count with their numbers, and each kind is
listed separately. A null metric (no data, e.g. after the switch in a run that never reached it)
is reported as null and listed, never counted as 0 nor averaged. Percentiles are order
statistics with the index rounded up (numpy's "higher"), so each is one run's value.

A record may predate the status metrics (status, sat_*, osc_delta_e, max_abs_*_final): its
status is then "diverged" if it diverged else "ok", and its missing metrics are absent, not
invented.
"""

from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path
from typing import Any, Mapping, Sequence

from ..core.atomic import write_atomic
from ..core.scenario import model_of
from ..core.statuses import STATUSES
from ..derive.model_def import ModelDefinition
from ..derive.models import DEFAULT_MODEL
from . import names

#: The AHV's metric columns (names.metrics gives any model's).
METRICS = names.metrics(DEFAULT_MODEL)
DEFINITION_COLUMNS = ("run", "kind", "point", "label", "delta", "controller", "t_switch")
OUTCOME_COLUMNS = ("steps", "status", "diverged", "diverged_reason", "diverged_time")
PERCENTILES = (50, 90, 99)
GROUP_KEYS = ("delta", "controller", "t_switch")
DIVERGED = "diverged"  # how a value that ranks as +infinity is written


def csv_columns(model: ModelDefinition) -> tuple[str, ...]:
    """summary.csv's header: one column per uncertain parameter of model (d_m -> p_m)."""
    params = tuple(f"p_{n.removeprefix('d_')}" for n in model.param_names)
    return (*DEFINITION_COLUMNS, *params, *names.metrics(model), *OUTCOME_COLUMNS)


def identical_note(model: ModelDefinition) -> str:
    """Why some runs are the same model: the parameters that enter it only as a product."""
    return "; ".join(f"{a.removeprefix('d_')} and {b.removeprefix('d_')} enter the model only as "
                     f"the product (1 + {a})(1 + {b})" for a, b in model.products)


def status(record: Mapping[str, Any]) -> str:
    """The run's status; a record without one is "diverged" if it diverged, else "ok"."""
    m = record["metrics"]
    given = m.get("status")
    if given in STATUSES:
        return given
    return "diverged" if m["diverged"] else "ok"


def model_key(p: Sequence[float], model: ModelDefinition) -> tuple[float, ...]:
    """What model sees of p: each pair of its products (the AHV: S and rho) only as (1 + a)(1 + b),
    in the place of a."""
    names = model.param_names
    key, dropped = list(p), set()
    for a, b in model.products:
        i, j = names.index(a), names.index(b)
        key[i] = (1 + p[i]) * (1 + p[j])
        dropped.add(j)
    return tuple(v for k, v in enumerate(key) if k not in dropped)


def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "1" if value else "0"
    return repr(value) if isinstance(value, float) else str(value)


def csv_row(record: Mapping[str, Any], model: ModelDefinition = DEFAULT_MODEL) -> list[str]:
    d, m, stop = record["definition"], record["metrics"], record["divergence"]
    values = [d[k] for k in DEFINITION_COLUMNS] + list(d["p"]) + [m.get(k) for k in
                                                                   names.metrics(model)]
    values += [m["steps"], status(record), m["diverged"], stop and stop["reason"],
               stop and stop["time"]]
    return [_cell(v) for v in values]


def summary_csv(records: Sequence[Mapping[str, Any]], model: ModelDefinition) -> str:
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(csv_columns(model))
    for record in sorted(records, key=lambda r: r["run"]):
        writer.writerow(csv_row(record, model))
    return buffer.getvalue()


def describe(record: Mapping[str, Any]) -> str:
    d = record["definition"]
    corner = d["kind"] == "corner"
    what = f"corner {d['point']} ({d['label']})" if corner else f"sample {d['point']}"
    return f"{what}, Delta = {d['delta']:g}, {d['controller']}, t_switch = {d['t_switch']:g} s"


# --------------------------------------------------------------------------- aggregates

def _rank_value(record: Mapping[str, Any], name: str) -> float | None:
    """+inf for a diverged run, None for no data, else the metric."""
    if status(record) == "diverged":
        return math.inf
    value = record["metrics"].get(name)
    return None if value is None else float(value)


def _shown(value: float) -> float | str:
    return DIVERGED if value == math.inf else value


def _metric(records: Sequence[Mapping[str, Any]], name: str) -> dict[str, Any]:
    """Worst with its run, percentiles with their runs and the means of one metric."""
    ranked = [(v, r) for r in records if (v := _rank_value(r, name)) is not None]
    nulls = [r["run"] for r in records if _rank_value(r, name) is None]
    out: dict[str, Any] = {"runs": len(ranked), "null_runs": nulls}
    if not ranked:
        return {**out, "worst": None, "worst_run": None}
    # ascending value, equal values by descending run: the last is the worst, the lowest run
    ranked.sort(key=lambda vr: (vr[0], -vr[1]["run"]))
    worst_value, worst = ranked[-1]
    out.update({"worst": _shown(worst_value), "worst_run": worst["run"],
                "worst_case": describe(worst), "worst_status": status(worst)})
    n = len(ranked)
    for q in PERCENTILES:
        value, record = ranked[math.ceil((n - 1) * q / 100)]
        out[f"p{q}"], out[f"p{q}_run"] = _shown(value), record["run"]
    finite = [(v, r) for v, r in ranked if v != math.inf]
    out["diverged"] = n - len(finite)
    out["mean"] = sum(v for v, _ in finite) / n if len(finite) == n else DIVERGED
    out["mean_not_diverged"] = sum(v for v, _ in finite) / len(finite) if finite else None
    if finite:
        out["worst_not_diverged"], last = finite[-1][0], finite[-1][1]
        out["worst_not_diverged_run"] = last["run"]
    return out


def metric_aggregates(records: Sequence[Mapping[str, Any]],
                      model: ModelDefinition = DEFAULT_MODEL) -> dict[str, Any] | None:
    """Each metric present in a record, over every run (diverged = worst, null = listed)."""
    if not records:
        return None
    present = [name for name in names.metrics(model) if any(name in r["metrics"] for r in records)]
    return {name: _metric(records, name) for name in present}


def _entry(record: Mapping[str, Any]) -> dict[str, Any]:
    return {"run": record["run"], "case": describe(record), "p": record["definition"]["p"]}


def failed_runs(records: Sequence[Mapping[str, Any]], model: ModelDefinition = DEFAULT_MODEL
                ) -> dict[str, list[dict[str, Any]]]:
    """Diverged (reason, time), lost (the error metrics) and oscillating (osc_<lagged input>)
    runs."""
    osc = f"osc_{names.lagged(model)}"
    out: dict[str, list[dict[str, Any]]] = {"diverged": [], "lost": [], "oscillating": []}
    for r in records:
        kind, m = status(r), r["metrics"]
        if kind == "diverged":
            stop = r["divergence"] or {}
            out[kind].append({**_entry(r), "reason": stop.get("reason"), "time": stop.get("time")})
        elif kind == "lost":
            out[kind].append({**_entry(r), **{k: m.get(k) for k in names.lost_metrics(model)}})
        elif kind == "oscillating":
            out[kind].append({**_entry(r), osc: m.get(osc)})
    return out


def identical_classes(records: Sequence[Mapping[str, Any]], model: ModelDefinition
                      ) -> list[list[Mapping[str, Any]]]:
    """Runs of one group whose models are the same (p differing only where the model cannot
    tell: S and rho swapped), two or more to a class, by lowest run."""
    classes: dict[tuple, list[Mapping[str, Any]]] = {}
    for r in sorted(records, key=lambda r: r["run"]):
        d = r["definition"]
        key = (*(d[k] for k in GROUP_KEYS), model_key(d["p"], model))
        classes.setdefault(key, []).append(r)
    return [rs for rs in classes.values() if len(rs) > 1]


def _largest_difference(records: Sequence[Mapping[str, Any]], model: ModelDefinition
                        ) -> float | None:
    """The largest relative difference of a metric between runs of one class (rounding only
    if the model really is the same)."""
    worst = 0.0
    for name in names.metrics(model):
        values = [r["metrics"].get(name) for r in records]
        if any(v is None for v in values):
            continue
        lo, hi = min(values), max(values)
        if math.isfinite(lo) and math.isfinite(hi) and hi != lo:
            worst = max(worst, (hi - lo) / max(abs(lo), abs(hi)))
    return worst


def identical_corners(records: Sequence[Mapping[str, Any]], model: ModelDefinition
                      ) -> list[dict[str, Any]]:
    return [{"runs": [r["run"] for r in rs], "labels": [r["definition"]["label"] for r in rs],
             "statuses": [status(r) for r in rs],
             "largest_relative_metric_difference": _largest_difference(rs, model)}
            for rs in identical_classes(records, model)]


def _counts(records: Sequence[Mapping[str, Any]]) -> dict[str, int]:
    kinds = [status(r) for r in records]
    return {s: kinds.count(s) for s in STATUSES}


def aggregates(definition: Mapping[str, Any], records: Sequence[Mapping[str, Any]]
               ) -> dict[str, Any]:
    """summary.json without "timing": overall and per (delta, controller, t_switch) group."""
    records = sorted(records, key=lambda r: r["run"])
    groups: dict[tuple, list] = {}
    for r in records:
        groups.setdefault(tuple(r["definition"][k] for k in GROUP_KEYS), []).append(r)
    campaign = {k: v for k, v in definition.items() if k != "scenario"}
    campaign["scenario"] = definition["scenario"]["name"]
    model = model_of(definition["scenario"])
    failed = failed_runs(records, model)
    same = identical_corners(records, model)

    def group(key: tuple, rs: list) -> dict[str, Any]:
        f = failed_runs(rs, model)
        return {**dict(zip(GROUP_KEYS, key)), "runs": len(rs), "status_counts": _counts(rs),
                "diverged": len(f["diverged"]),
                **{f"{k}_runs": [e["run"] for e in v] for k, v in f.items()},
                "distinct_models": len(rs) - sum(len(c) - 1 for c in identical_classes(rs, model)),
                "metrics": metric_aggregates(rs, model)}

    return {
        "campaign": campaign, "runs": len(records), "status_counts": _counts(records),
        "diverged": len(failed["diverged"]),
        **{f"{k}_runs": v for k, v in failed.items()},
        "identical_corners": same, "identical_corners_note": identical_note(model),
        "metrics_over": ("every run; a diverged run ranks above every finished run "
                         "(\"diverged\"); null = no data, listed in null_runs, not ranked; "
                         "percentiles: order statistics, index rounded up; worst = largest"),
        "metrics": metric_aggregates(records, model),
        "groups": [group(key, rs) for key, rs in groups.items()],
    }


def write_summary(out: Path, definition: Mapping[str, Any], records: Sequence[Mapping[str, Any]],
                  timing: Mapping[str, Any]) -> tuple[dict[str, Any], list[Path]]:
    summary = {**aggregates(definition, records), "timing": dict(timing)}
    files = [out / "summary.csv", out / "summary.json"]
    write_atomic(files[0], summary_csv(records, model_of(definition["scenario"])).encode())
    write_atomic(files[1], (json.dumps(summary, indent=2) + "\n").encode())
    return summary, files


# --------------------------------------------------------------------------- plots

#: The late part of a run where an oscillation counts as sustained [s]: the trajectory plots
#: pick the oscillating run with the most of it, and say how much each plotted run has.
LATE_S = 10.0


def _plot_cases(summary: Mapping[str, Any], model: ModelDefinition
                ) -> list[tuple[str, int, str]]:
    """(file, run, why): the worst finished rms_<output> of each output and the first diverged
    and lost run (the oscillating one is picked from its trajectory: see
    sustained_oscillation)."""
    cases = []
    for m in (f"rms_{y}" for y in names.outputs(model)):
        run = (summary["metrics"] or {}).get(m, {}).get("worst_not_diverged_run")
        if run is not None:
            cases.append((f"worst_{m}.png", run, f"worst {m} (not diverged)"))
    for kind in ("diverged", "lost"):
        if summary[f"{kind}_runs"]:
            cases.append((f"first_{kind}.png", summary[f"{kind}_runs"][0]["run"], f"first {kind}"))
    return cases


def worst_runs(summary: Mapping[str, Any], model: ModelDefinition = DEFAULT_MODEL) -> list[int]:
    """The runs whose trajectories are simulated again: those plotted and every oscillating run
    (the candidates for the most sustained oscillation)."""
    oscillating = [e["run"] for e in summary["oscillating_runs"]]
    return list(dict.fromkeys([run for _, run, _ in _plot_cases(summary, model)] + oscillating))


def sustained_oscillation(series: Mapping[str, Any], late: float = LATE_S,
                          lagged: str = names.lagged(DEFAULT_MODEL)) -> float:
    """Total variation of the lagged input (the AHV: delta_e) per second over the last `late`
    seconds of the trajectory: a ring that has died out leaves about nothing, a limit cycle its
    whole rate (the osc_<lagged> metric takes the largest window after the switch, which a long
    ring also fills)."""
    import numpy as np

    t, x = np.asarray(series["t"], float), np.asarray(series[lagged], float)
    keep = t >= t[-1] - late
    span = t[keep][-1] - t[keep][0] if keep.sum() > 1 else 0.0
    return float(np.sum(np.abs(np.diff(x[keep]))) / span) if span > 0 else None  # no data


def _most_sustained(summary: Mapping[str, Any], series: Mapping[int, Mapping[str, Any]],
                    lagged: str = names.lagged(DEFAULT_MODEL)) -> list[tuple[str, int, str]]:
    runs = [e["run"] for e in summary["oscillating_runs"]]
    if not runs:
        return []
    def rank(r: int) -> tuple[float, int]:  # a run without the late samples ranks last
        late = sustained_oscillation(series[r], lagged=lagged)
        return (-float("inf") if late is None else late, -r)

    best = max(runs, key=rank)
    return [("most_oscillating.png", best, "the oscillating run most sustained at the end")]


def _save(fig: Any, path: Path) -> Path:
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=110)
    write_atomic(path, buffer.getvalue())
    return path


def _histograms(records: Sequence[Mapping[str, Any]], model: ModelDefinition, plt: Any,
                np: Any) -> Any:
    ys = names.outputs(model)
    fig, axes = plt.subplots(1, len(ys), figsize=(5.5 * len(ys), 4), layout="constrained",
                             squeeze=False)
    axes = axes[0]
    kept = [r for r in records if status(r) != "diverged"]
    groups: dict[tuple, list] = {}
    for r in kept:
        groups.setdefault(tuple(r["definition"][k] for k in GROUP_KEYS), []).append(r)
    for ax, y in zip(axes, ys):
        name, unit = f"rms_{y}", model.unit_of(y)
        values = np.array([r["metrics"][name] for r in kept], dtype=float)
        logscale = values.size and values.min() > 0 and values.max() > 20 * values.min()
        if logscale:
            bins = np.geomspace(values.min(), values.max(), 31)
            ax.set_xscale("log")
        else:
            bins = 30
        for (delta, controller, t_switch), rs in groups.items():
            ax.hist([r["metrics"][name] for r in rs], bins=bins, histtype="step", linewidth=1.5,
                    label=f"{controller}, Delta = {delta:g}, t_s = {t_switch:g} s")
        ax.set_xlabel(f"{name} [{unit}]")
        ax.set_ylabel("runs")
        ax.grid(alpha=0.3)
    if groups:
        axes[0].legend(fontsize=8)
    n_div = len(records) - len(kept)
    fig.suptitle(f"RMS tracking errors of {len(kept)} runs" +
                 (f" ({n_div} diverged runs not shown: they rank worst)" if n_div else ""))
    return fig


def _trajectory(record: Mapping[str, Any], series: Mapping[str, Any], why: str,
                model: ModelDefinition, plt: Any, np: Any) -> Any:
    ys, us = names.outputs(model), model.input_names
    fig, axes = plt.subplots(len(ys) + len(us), 1, figsize=(9, 2.25 * (len(ys) + len(us))),
                             sharex=True, layout="constrained")
    t = np.asarray(series["t"])
    rows = [(f"e_{y}", 1.0, f"e_{y} [{model.unit_of(y)}]") for y in ys]
    for u in us:
        scale, unit = names.plotted(model, u)
        rows.append((u, scale, f"{u} [{unit}]"))
    for ax, (name, scale, label) in zip(axes, rows):
        ax.plot(t, np.asarray(series[name]) * scale, linewidth=1.0)
        ax.axvline(record["definition"]["t_switch"], color="grey", linestyle="--", linewidth=0.8)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("t [s]")
    m = record["metrics"]
    kind = status(record)
    note = f"; diverged: {record['divergence']['reason']}" if m["diverged"] else (
        f"; {kind}" if kind != "ok" else "")
    lag = names.lagged(model)
    late = sustained_oscillation(series, lagged=lag)
    rms = ", ".join(f"rms_{y} = {m[f'rms_{y}']:.4g} {model.unit_of(y)}" for y in ys)
    fig.suptitle(f"{why}: run {record['run']}, {describe(record)}\n{rms}{note}; {lag} "
                 f"oscillation in the last {LATE_S:g} s: "
                 + (f"{late:.3g} {model.unit_of(lag)}/s" if late is not None
                    else "n/a (under two logged samples)"),
                 fontsize=10)
    return fig


def write_plots(out: Path, records: Sequence[Mapping[str, Any]], summary: Mapping[str, Any],
                series: Mapping[int, Mapping[str, Any]],
                model: ModelDefinition = DEFAULT_MODEL) -> list[Path]:
    """plots/hist_rms.png and the worst trajectories (series: time series keyed by run)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    folder = out / "plots"
    folder.mkdir(exist_ok=True)
    by_run = {r["run"]: r for r in records}
    figures = [("hist_rms.png", _histograms(records, model, plt, np))]
    for name, run, why in (_plot_cases(summary, model)
                           + _most_sustained(summary, series, names.lagged(model))):
        figures.append((name, _trajectory(by_run[run], series[run], why, model, plt, np)))
    files = []
    for name, fig in figures:
        files.append(_save(fig, folder / name))
        plt.close(fig)
    return files


# --------------------------------------------------------------------------- console

def shown(value: Any, width: int = 0) -> str:
    """A metric on the console: 4 significant digits, "diverged", or "n/a" for no data."""
    text = "n/a" if value is None else value if isinstance(value, str) else f"{value:.4g}"
    return f"{text:>{width}}"


def _failure_lines(summary: Mapping[str, Any], model: ModelDefinition) -> list[str]:
    ys, lag = names.outputs(model), names.lagged(model)
    osc = f"osc_{lag}"
    lines = []
    for kind in ("diverged", "lost", "oscillating"):
        entries = summary[f"{kind}_runs"]
        for e in entries[:10]:
            if kind == "diverged":
                why = f"{e['reason']} at t = {shown(e['time'])} s"
            elif kind == "lost":
                peaks = ", max ".join(f"|e_{y}| {shown(e[f'max_abs_{y}'])} {model.unit_of(y)}"
                                      for y in ys)
                final = ", ".join(f"{shown(e[f'max_abs_{y}_final'])} {model.unit_of(y)}"
                                  for y in ys)
                why = f"max {peaks}; in the final window {final}"
            else:
                why = f"{osc} = {shown(e[osc])} {model.unit_of(lag)}/s"
            lines.append(f"{kind}: run {e['run']} ({e['case']}): {why}")
        if len(entries) > 10:
            lines.append(f"... and {len(entries) - 10} more {kind} (summary.json)")
    return lines


def _identical_line(summary: Mapping[str, Any]) -> list[str]:
    same = summary["identical_corners"]
    if not same:
        return []
    shown_pairs = ", ".join("=".join(map(str, c["runs"])) for c in same[:4])
    more = f", ... ({len(same)} classes in summary.json)" if len(same) > 4 else ""
    note = summary["identical_corners_note"]
    return [f"identical corners (the same run: {note}): runs {shown_pairs}{more}"]


def print_table(summary: Mapping[str, Any], out: Path, plots: bool = True,
                model: ModelDefinition = DEFAULT_MODEL) -> str:
    """The stdout report: one line per group, worst cases with their runs, every failure."""
    rms = [f"rms_{y}" for y in names.outputs(model)]
    wide = {n: max(13, len(n) + 8) for n in rms}
    p99 = {n: max(11, len(n) + 6) for n in rms}
    t = summary["timing"]
    c = summary["status_counts"]
    rate = f", {t['runs_per_second']:.2f} runs/s" if t["runs_per_second"] else ""
    lines = [f"campaign {out}: {summary['runs']} runs ({t['new_runs']} run now, "
             f"{t['resumed_runs']} already done) in {t['wall_seconds']:.1f} s on "
             f"{t['executor']}{rate}; {c['diverged']} diverged, {c['lost']} lost, "
             f"{c['oscillating']} oscillating",
             f"{'controller':16}{'Delta':>8}{'t_switch':>10}{'runs':>6}{'models':>7}{'div.':>6}"
             f"{'lost':>6}{'osc.':>6}"
             + "".join(f"{'worst ' + n:>{wide[n]}}{'(run)':>7}" for n in rms)
             + "".join(f"{'p99 ' + n:>{p99[n]}}" for n in rms)]
    for g in summary["groups"]:
        m, gc = g["metrics"], g["status_counts"]
        tail = ("".join(f"{shown(m[n]['worst'], wide[n])}{m[n]['worst_run']:7d}" for n in rms)
                + "".join(shown(m[n]['p99'], p99[n]) for n in rms))
        lines.append(f"{g['controller']:16}{g['delta']:>8g}{g['t_switch']:>10g}{g['runs']:>6}"
                     f"{g['distinct_models']:>7}{gc['diverged']:>6}{gc['lost']:>6}"
                     f"{gc['oscillating']:>6}{tail}")
    lines += _failure_lines(summary, model) + _identical_line(summary)
    lines.append(f"wrote {out}/summary.csv, summary.json, runs/" + (", plots/" if plots else ""))
    return "\n".join(lines)
