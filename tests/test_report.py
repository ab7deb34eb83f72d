"""The figures report: files are real images of the runs' data, report.md lists them, runs cached.

Fast: a 100 s scenario with the switch at 40 s instead of the paper's 200 s / 80 s (the full
report runs from the CLI: `python -m ahv_codegen.report --out DIR`).
"""

from __future__ import annotations

import dataclasses
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from matplotlib.image import AxesImage, imread
from matplotlib.lines import Line2D
from matplotlib.patches import Rectangle

from ahv_codegen.report import data as report_data
from ahv_codegen.report import writer as report
from conftest import NET_NAMES
from ahv_codegen.report.figures import FIGURES
from ahv_codegen.report.labels import SCALE
from ahv_codegen.core.paths import PROJECT_ROOT
from ahv_codegen.report.data import (DELTAS, ReportData, approx_error, approx_errors, compute,
                                     run_key, scaled_count, variant_overrides)
from ahv_codegen.cli import report as report_cli
from ahv_codegen.core.controllers import PAPER_TABLE5

SHORT = {"t_final": 100.0, "uncertainty": {"t_switch": 40.0}}
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def built(tmp_path_factory) -> tuple[Path, ReportData, dict]:
    """The report written once from the short scenario, with the figure objects it saved."""
    out = tmp_path_factory.mktemp("report")
    data = compute(out / "runs", SHORT)
    figures = report.render(data)
    written = report.write_report(out, data, figures)
    return out, data, {"figures": figures, "written": written}


def test_the_short_report_has_its_windows(built) -> None:
    _, data, _ = built
    assert (data.t_final, data.t_switch) == (100.0, 40.0)
    assert data.window == (60.0, 100.0) and data.zoom_from == 38.0
    assert not data.diverged
    assert set(data.runs) == ({run_key(c, d) for c in report_data.CONTROLLERS for d in DELTAS}
                              | {run_key("rbf-dsc", 0.2, v) for v in report_data.VARIANT_FACTORS})


def test_every_figure_file_is_a_non_empty_image(built) -> None:
    out, _, extra = built
    assert len(FIGURES) == 21 and [s.number for s in FIGURES] == list(range(1, 22))
    for spec in FIGURES:
        png, pdf = out / f"{spec.stem}.png", out / f"{spec.stem}.pdf"
        assert png.read_bytes()[:8] == PNG_MAGIC, png
        assert pdf.read_bytes()[:5] == b"%PDF-" and pdf.stat().st_size > 5000, pdf
        pixels = imread(png)[..., :3]
        assert pixels.shape[0] > 300 and pixels.shape[1] > 700, (spec.stem, pixels.shape)
        ink = np.mean(np.any(pixels < 0.9, axis=-1))
        packed = (np.round(pixels * 255).astype(np.uint32) * [65536, 256, 1]).sum(axis=-1)
        colours = len(np.unique(packed))
        assert ink > 0.02 and colours > 50, (spec.stem, ink, colours)  # drawn, not blank
    files = sorted(p.name for p in out.iterdir() if p.is_file())
    expected = sorted([f"{s.stem}.{f}" for s in FIGURES for f in report.FORMATS]
                      + [report.REPORT, report.PAGE])
    assert files == expected  # and nothing else: the temporary files were renamed into place
    assert sorted(p.name for p in extra["written"]) == expected


def test_every_axes_holds_data(built) -> None:
    _, _, extra = built
    for stem, fig in extra["figures"].items():
        for ax in fig.axes:
            if ax.get_label() == "<colorbar>":
                continue
            drawn = [ln for ln in ax.get_lines() if len(ln.get_xdata()) > 1
                     and np.isfinite(np.asarray(ln.get_ydata(), float)).any()]
            drawn += ax.get_images() + [p for p in ax.patches if isinstance(p, Rectangle)]
            assert drawn, f"{stem}: an axes without data ({ax.get_title(loc='left')!r})"
        assert fig.get_suptitle().startswith(f"Figure {int(stem[3:5])}:"), stem
        xlabels = [ax.get_xlabel() for ax in fig.axes if ax.get_xlabel()]
        ylabels = [ax.get_ylabel() for ax in fig.axes if ax.get_ylabel()]
        categorical = ("RBF net",)  # Figure 21's bars: one per net, no unit on x
        assert xlabels and all("[" in label or label.startswith(categorical)
                               for label in xlabels), (stem, xlabels)  # units
        assert ylabels and all("[" in label for label in ylabels), (stem, ylabels)


def _contiguous(t: np.ndarray, x: np.ndarray) -> slice:
    """Where x sits in t (x must be a contiguous run of t)."""
    start = int(np.searchsorted(t, x[0]))
    part = slice(start, start + len(x))
    np.testing.assert_array_equal(t[part], x)
    return part


def test_the_lines_drawn_are_the_runs_data(built) -> None:
    """Every tagged artist's data equals the run's log (or weights), column by column."""
    _, data, extra = built
    checked = {stem: 0 for stem in extra["figures"]}
    for stem, fig in extra["figures"].items():
        for ax in fig.axes:
            for artist in [*ax.get_lines(), *ax.get_images(), *ax.patches]:
                gid = artist.get_gid()
                if not gid:
                    continue
                key, what = gid.split("|")
                run = data.runs[key]
                _check_artist(artist, run, what, data)
                checked[stem] += 1
    assert all(n > 0 for n in checked.values()), checked
    assert sum(checked.values()) > 150


def _check_artist(artist, run, what: str, data: ReportData) -> None:
    if isinstance(artist, Line2D):
        x, y = np.asarray(artist.get_xdata(), float), np.asarray(artist.get_ydata(), float)
    if m := re.fullmatch(r"theta_(\w+)\[(\d+)\]", what):
        net, k = m.group(1), int(m.group(2))
        np.testing.assert_array_equal(x, run.weight_t)
        np.testing.assert_array_equal(y, run.weights(net)[:, k])
    elif m := re.fullmatch(r"final_(\w+)", what):
        net = m.group(1)
        if isinstance(artist, AxesImage):
            np.testing.assert_array_equal(np.asarray(artist.get_array()).ravel(),
                                          run.final_weights(net))
        else:
            np.testing.assert_array_equal(x, run.centre_coords(net)[:, 0])
            np.testing.assert_array_equal(y, run.final_weights(net))
    elif m := re.fullmatch(r"normalised_error_(\w+)", what):
        assert isinstance(artist, Rectangle)
        e = approx_error(run, m.group(1), data.window)
        assert e.normalised and artist.get_height() == pytest.approx(e.value, rel=1e-12)
    elif m := re.fullmatch(r"peaks_(\w+)", what):
        np.testing.assert_array_equal(x, run.peaks[m.group(1)][:, 0])
        np.testing.assert_array_equal(y, run.peaks[m.group(1)][:, 1] * SCALE.get(m.group(1), 1.0))
    elif m := re.fullmatch(r"rbf_(\w+)-true_\w+", what):
        part = _contiguous(run["t"], x)
        np.testing.assert_array_equal(y, (run[f"rbf_{m.group(1)}"] - run[f"true_{m.group(1)}"])
                                      [part])
    else:
        assert what in run.columns, what
        part = _contiguous(run["t"], x)
        np.testing.assert_array_equal(y, run[what][part] * SCALE.get(what, 1.0))


def test_key_figures_draw_what_they_say(built) -> None:
    """Spot checks by name: Figure 2's e_V, Figure 4's alpha in degrees, the zoom's start."""
    _, data, extra = built
    figs = extra["figures"]

    def line(stem: str, gid: str) -> Line2D:
        found = [ln for ax in figs[stem].axes for ln in ax.get_lines() if ln.get_gid() == gid]
        assert found, (stem, gid)
        return found[0]

    r20 = data.run("rbf-dsc", 0.2)
    np.testing.assert_array_equal(line("fig02_tracking_errors", "rbf-dsc@0.2|e_V").get_ydata(),
                                  r20["e_V"])
    np.testing.assert_allclose(line("fig04_alpha_gamma", "rbf-dsc@0.1|alpha").get_ydata(),
                               np.degrees(data.run("rbf-dsc", 0.1)["alpha"]), rtol=1e-14)
    zoom = line("fig20_after_switch", "dsc@0.2|e_h")
    assert zoom.get_xdata()[0] == pytest.approx(data.zoom_from)
    for net in NET_NAMES:
        stem = next(s.stem for s in FIGURES if s.stem.endswith(f"rbf_{net}"))
        np.testing.assert_array_equal(line(stem, f"rbf-dsc@0.1|rbf_{net}").get_ydata(),
                                      data.run("rbf-dsc", 0.1)[f"rbf_{net}"])
    wide = data.run("rbf-dsc", 0.2, "wide")
    assert wide.scenario["rbf"]["centres"][:3] == [6, 16, 16]
    line("fig16_variants_v2", "rbf-dsc@0.2+wide|rbf_v2")


def test_the_weight_replay_is_the_same_run(built) -> None:
    """Components over time come from a chunked replay: it ends in the run's final state and
    its norms equal the logged ones at every snapshot."""
    _, data, _ = built
    for delta in DELTAS:
        run = data.run("rbf-dsc", delta)
        np.testing.assert_array_equal(run.weight_xi[-1], run.final_state)
        rows = np.searchsorted(run["t"], run.weight_t)
        np.testing.assert_allclose(run["t"][rows], run.weight_t, rtol=0, atol=1e-9)
        for net in NET_NAMES:
            np.testing.assert_allclose(np.linalg.norm(run.weights(net), axis=1),
                                       run[f"wnorm_{net}"][rows], rtol=1e-12, atol=1e-15)
        dense = np.diff(run.weight_t[run.weight_t <= 10.0])
        assert np.allclose(dense, 0.05) and np.diff(run.weight_t).max() == pytest.approx(0.5)


def test_report_md_lists_every_figure_in_order_and_table_5(built) -> None:
    out, data, _ = built
    text = (out / report.REPORT).read_text()
    positions = [text.index(f"]({spec.stem}.png)") for spec in FIGURES]
    assert positions == sorted(positions)
    for spec in FIGURES:
        assert f"## Figure {spec.number}: {spec.title}" in text
        assert f"({spec.stem}.pdf)" in text
    assert "## Table 5" in text
    for paper_v, paper_h in PAPER_TABLE5.values():
        assert f"{paper_v:.3f} / {paper_h:.3f}" in text
    for delta in DELTAS:
        for c in report_data.CONTROLLERS:
            m = data.run(c, delta).metrics
            row = next(ln for ln in text.splitlines()
                       if f"(`{c}`)" in ln and f"| {delta:.0%}".replace("%", " %") in ln)
            for key in ("rms_V", "rms_h", "rms_V_after", "rms_h_after"):
                assert f"| {m[key]:.3g} |" in row, (c, delta, key)
    table = text[text.index("## RBF approximation error"):text.index("## Figure 1:")]
    for net in NET_NAMES:
        assert f"| f_{net[0]}{net[1]} |" in table
    assert "identically zero" in table


def test_rbf_errors_normalised_except_the_zero_term(built) -> None:
    _, data, _ = built
    errors = approx_errors(data)
    run = data.run("rbf-dsc", 0.2)
    sel = (run["t"] >= data.window[0]) & (run["t"] <= data.window[1])
    for net in NET_NAMES:
        e = errors[run.key, net]
        diff = run[f"rbf_{net}"][sel] - run[f"true_{net}"][sel]
        rms_true = np.sqrt(np.mean(run[f"true_{net}"][sel] ** 2))
        if net == "h1":  # h' = V sin(gamma) has no uncertain parameter: the true term is 0
            assert np.all(run["true_h1"] == 0.0) and not e.normalised
            assert e.value == pytest.approx(np.sqrt(np.mean(diff**2)))
        else:
            assert e.normalised and e.value == pytest.approx(np.sqrt(np.mean(diff**2)) / rms_true)
    for net in ("v1", "v2", "v3", "h2", "h4"):  # after convergence these follow their terms
        assert errors[run.key, net].value < 0.1, net


def test_a_second_compute_reads_the_cache(built, monkeypatch) -> None:
    out, data, _ = built

    def no_simulation(*args, **kwargs):
        raise AssertionError("simulated although the run is cached")

    monkeypatch.setattr(report_data, "simulate", no_simulation)
    again = compute(out / "runs", SHORT)
    for key, run in data.runs.items():
        np.testing.assert_array_equal(again.runs[key].log, run.log)
        np.testing.assert_array_equal(again.runs[key].weight_xi if run.weight_xi is not None
                                      else 0, run.weight_xi if run.weight_xi is not None else 0)
        assert again.runs[key].metrics == run.metrics
    assert len(list((out / "runs").glob("*.npz"))) == len(data.runs)


def test_an_unreadable_cache_entry_is_simulated_again(built, tmp_path) -> None:
    out, data, _ = built
    cache = tmp_path / "runs"
    cache.mkdir()
    for path in (out / "runs").glob("*.npz"):
        (cache / path.name).write_bytes(path.read_bytes())
    victim = sorted(cache.glob("*.npz"))[0]
    victim.write_bytes(b"garbage")
    again = compute(cache, SHORT)
    for key, run in data.runs.items():
        np.testing.assert_array_equal(again.runs[key].log, run.log)
    assert victim.read_bytes()[:2] == b"PK"  # rewritten as an npz (a zip file)


def test_structural_variants_round_to_admissible_counts() -> None:
    assert [scaled_count(9, 1, f) for f in (1.3, 0.7)] == [12, 6]
    assert [scaled_count(25, 2, f) for f in (1.3, 0.7)] == [36, 16]
    base = {"rbf": {"centres": [9, 25, 25, 9, 25, 25, 25], "width": [0.6, 0.8, 0.8, 0.6, 0.8,
                                                                      0.8, 0.8]}}
    narrow = variant_overrides(base, "narrow")["rbf"]
    assert narrow["centres"] == [12, 36, 36, 9, 25, 25, 25]
    assert narrow["width"] == pytest.approx([0.42, 0.56, 0.56, 0.6, 0.8, 0.8, 0.8])


def test_main_computes_into_out_runs_and_writes_there(built, tmp_path, monkeypatch,
                                                      capsys) -> None:
    """The CLI's wiring (the real CLI runs the 200 s scenario, see the module docstring)."""
    _, data, _ = built
    calls = []
    monkeypatch.setattr(report, "compute", lambda cache, overrides=None, *, scenario, fresh=False,
                        progress=None: calls.append(("compute", cache, scenario, fresh)) or data)
    monkeypatch.setattr(report, "write_report", lambda out, d, figures=None:
                        calls.append(("write", out, d)) or [out / report.REPORT])
    out = tmp_path / "r"
    assert report_cli.main(["--out", str(out), "--fresh"]) == 0
    assert calls == [("compute", out / "runs", "paper", True), ("write", out, data)]
    assert f"wrote {out / report.REPORT}" in capsys.readouterr().out


#: The paper report's figures, in order: what `--scenario` (another scenario's Figures 1-4)
#: must leave as it is.
PAPER_STEMS = ["fig01_velocity_altitude", "fig02_tracking_errors", "fig03_controls",
               "fig04_alpha_gamma", "fig05_rbf_v1", "fig06_rbf_v2", "fig07_rbf_v3",
               "fig08_rbf_h1", "fig09_rbf_h2", "fig10_rbf_h3", "fig11_rbf_h4",
               "fig12_weights_v1", "fig13_weights_v2", "fig14_weights_v3", "fig15_variants_v1",
               "fig16_variants_v2", "fig17_variants_v3", "fig18_lyapunov", "fig19_controllers",
               "fig20_after_switch", "fig21_rbf_error"]


def test_the_paper_report_is_the_paper_s_with_the_scenario_flag(built) -> None:
    """The paper scenario's report (the default, or --scenario paper) keeps its 21 figures and
    its text: none of another scenario's report is in it."""
    out, data, extra = built
    assert data.paper and data.base["name"] == "paper"
    assert [s.stem for s in report.figure_specs(data)] == PAPER_STEMS == list(extra["figures"])
    text = (out / report.REPORT).read_text()
    assert text == report.report_markdown(data)
    assert text.startswith("# The paper's figures and Table 5, reproduced\n")
    assert "Figures 5-21" not in text and "for scenario" not in text
    assert report_cli.parser().parse_args([]).scenario == "paper"


def test_a_replayed_run_is_flown_twice_not_three_times(monkeypatch) -> None:
    """An RBF-DSC run of the report keeps its weights at the snapshot steps of the run itself;
    only its per-step peaks need it flown once more (every flight starts with its trim)."""
    from ahv_codegen.sim import simulate as sim_module

    trims = []
    real = sim_module.trim
    monkeypatch.setattr(sim_module, "trim", lambda *a, **k: trims.append(a) or real(*a, **k))
    _, specs = report_data.plan({"t_final": 2.0, "uncertainty": {"t_switch": 1.0}})
    spec = next(s for s in specs if s.weights)
    run = report_data._simulate(spec)
    assert len(trims) == 2
    np.testing.assert_array_equal(run.weight_xi[-1], run.final_state)
    assert run.weight_t[0] == 0.0 and run.weight_t[-1] == 2.0


def test_a_diverged_run_is_reported_and_exits_3(built, tmp_path, monkeypatch, capsys) -> None:
    _, data, _ = built
    key = run_key("dsc", 0.2)
    broken = dataclasses.replace(data.runs[key], metrics={
        **data.runs[key].metrics, "diverged": True,
        "divergence": {"reason": "h outside envelope", "time": 12.5, "step": 12500, "state": []}})
    bad = dataclasses.replace(data, runs={**data.runs, key: broken})
    assert bad.diverged == [broken]
    assert "**Diverged runs:** dsc, Δ = 20 % (h outside envelope at t = 12.5 s)" in \
        report.report_markdown(bad)
    assert "(`dsc`) (diverged)" in report.table5(bad)
    monkeypatch.setattr(report, "compute", lambda *a, **k: bad)
    monkeypatch.setattr(report, "write_report", lambda *a, **k: [])
    assert report_cli.main(["--out", str(tmp_path), "--quiet"]) == 3
    err = capsys.readouterr().err.strip()
    assert err == "diverged: dsc, Δ = 20 %: h outside envelope at t = 12.5 s"


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "ahv_codegen.report", *args],
                          capture_output=True, text=True, cwd=PROJECT_ROOT, timeout=120)


def test_bad_out_exits_2_with_one_line_and_no_traceback(tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    done = _cli("--out", str(blocker / "report"))
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: --out"), done.stderr
    assert "Traceback" not in done.stderr and done.stdout == ""
    assert blocker.read_text() == "not a folder"


@pytest.mark.parametrize("args, message", [
    (["--out", "{file}"], "exists and is not a folder"),
    (["--out", "{file}/sub"], "cannot create it"),
    (["--colour", "red"], "unrecognized arguments"),
    (["--out"], "expected one argument"),
])
def test_bad_input_exits_2(tmp_path: Path, capsys, args: list[str], message: str) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("")
    argv = [a.format(file=blocker) for a in args]
    try:
        code = report_cli.main(argv)
    except SystemExit as exc:  # argparse errors
        code = exc.code
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and message in err[0], err


# --------------------------------------------------------------------------- faithful figures

def _figure_line(figures: dict, stem: str, gid: str) -> Line2D:
    found = [ln for ax in figures[stem].axes for ln in ax.get_lines() if ln.get_gid() == gid]
    assert found, (stem, gid)
    return found[0]


@pytest.fixture(scope="module")
def every_step(built) -> dict[float, "object"]:
    """The RBF-DSC runs once more, here, with a logged row per step."""
    from ahv_codegen.sim.simulate import simulate

    _, data, _ = built
    runs = {}
    for delta in DELTAS:
        s = data.run("rbf-dsc", delta).scenario
        runs[delta] = simulate({**s, "log_interval": s["dt"]})
    return runs


def test_figure_3_draws_the_extremes_of_every_step(built, every_step) -> None:
    """The log samples every 50 ms; the elevator's swing after the switch and its saturation at
    the start last a few steps. The curves must reach the extremes over every step, and the
    caption must quote those extremes."""
    _, data, extra = built
    caption = next(s for s in FIGURES if s.number == 3).caption(data)
    for delta, dense in every_step.items():
        run = data.run("rbf-dsc", delta)
        every = round(run.scenario["log_interval"] / run.scenario["dt"])
        np.testing.assert_array_equal(dense.log[::every], run.log)  # the same run
        for column in ("eta_c", "delta_e"):
            y = _figure_line(extra["figures"], "fig03_controls",
                             f"{run.key}|peaks_{column}").get_ydata() / SCALE.get(column, 1.0)
            x = dense[column]
            assert np.max(y) == pytest.approx(np.max(x), rel=1e-12, abs=1e-15)
            assert np.min(y) == pytest.approx(np.min(x), rel=1e-12, abs=1e-15)
        t, de = dense["t"], np.degrees(dense["delta_e"])
        for t0 in (data.t_switch, 0.0):
            part = (t >= t0) & (t <= t0 + 1.0)
            lo, hi = np.argmin(np.where(part, de, np.inf)), np.argmax(np.where(part, de, -np.inf))
            assert f"{de[lo]:.3g} deg at t = {t[lo]:.4g} s" in caption, (delta, t0, de[lo])
            assert f"{de[hi]:+.3g} deg at t = {t[hi]:.4g} s" in caption, (delta, t0, de[hi])
        log_after = np.degrees(run["delta_e"][run["t"] >= data.t_switch])
        assert de[(t >= data.t_switch)].min() < log_after.min() - 1.0  # the log alone misses it


def test_table_5_and_figure_19_do_not_call_the_ablation_the_paper_s_ref_22(built) -> None:
    """rbf-dsc-nodamp is RBF-DSC without the damping terms: it stands beside the paper's row
    for ref. [22], whose scheme is not available, and nothing may say it is that scheme."""
    out, data, _ = built
    table = report.table5(data)
    for line in table.splitlines()[2:]:
        label, paper = line.split("|")[1], line.split("|")[-2]
        assert "[22]" not in label, line
        if "rbf-dsc-nodamp" in label:
            assert "without damping" in label
            if "[22]" in paper:
                assert "another scheme, not reproduced here" in paper, line
    caption = next(s for s in FIGURES if s.number == 19).caption(data)
    sentence = caption[:caption.index("[22]") + 60]
    assert "damping switched off" in sentence and "another scheme, not reproduced" in sentence
    assert "scheme of the paper's reference" not in (out / report.REPORT).read_text()


def test_figure_2_says_which_delta_each_pair_is(built) -> None:
    _, data, _ = built
    caption = next(s for s in FIGURES if s.number == 2).caption(data)
    after = caption[caption.index("after the switch:"):]
    for d in DELTAS:
        m = data.run("rbf-dsc", d).metrics
        pair = f"{m['max_abs_V_after']:.2g} m/s and {m['max_abs_h_after']:.2g} m"
        assert f"Δ = {d:.0%}: {pair}".replace("%", " %") in after, (d, pair)


def _drawn(fig):
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    return canvas.get_renderer(), np.asarray(canvas.buffer_rgba())[..., :3]


def test_figure_21_bar_labels_do_not_overlap(built) -> None:
    _, _, extra = built
    fig = extra["figures"]["fig21_rbf_error"]
    renderer, _ = _drawn(fig)
    ax = fig.axes[0]
    labels = [t for t in ax.texts if t.get_text() and not t.get_text().startswith("1:")]
    assert len(labels) >= 2 * 5
    others = [ax.get_legend(), *(t for t in ax.texts if t.get_text().startswith("1:"))]
    for label in labels:  # nor do they run into the legend or the note on the line at 1
        for other in others:
            assert not label.get_window_extent(renderer).overlaps(
                other.get_window_extent(renderer)), (label.get_text(), other)
    boxes = [t.get_window_extent(renderer) for t in labels]
    # side by side, not only where this run's heights happen to differ: two labels whose
    # horizontal extents meet would collide on bars of about the same height
    for i, a in enumerate(boxes):
        for j in range(i + 1, len(boxes)):
            b = boxes[j]
            assert a.x1 + 1 < b.x0 or b.x1 + 1 < a.x0, (labels[i].get_text(), labels[j].get_text())


def test_figure_13_legend_follows_its_axes_and_every_component_shows(built) -> None:
    """Panel (c) puts a 2-D net's second input on x: the legend names the x input first. Every
    component line of panel (b) must show in the picture (v2's θ[1] and θ[7] are close)."""
    from matplotlib.colors import to_rgb

    _, data, extra = built
    fig = extra["figures"]["fig13_weights_v2"]
    ax_comp, ax_final = fig.axes[1], fig.axes[2]
    x_name = ax_final.get_xlabel().split("normalised ")[1].split(" ")[0]
    y_name = ax_final.get_ylabel().split("normalised ")[1].split(" ")[0]
    run = data.run("rbf-dsc", 0.2)
    components = [ln for ln in ax_comp.get_lines() if (ln.get_gid() or "").startswith(run.key)]
    assert len(components) == 4
    for line in components:
        k = int(re.search(r"\[(\d+)\]", line.get_gid()).group(1))
        centre = run.centre_coords("v2")[k]  # (V, V'): the net's input order
        assert line.get_label() == f"θ[{k}]: {x_name} {centre[1]:+.1f}, {y_name} {centre[0]:+.1f}"
    renderer, pixels = _drawn(fig)
    legend = ax_comp.get_legend().get_window_extent(renderer)
    box = ax_comp.get_window_extent(renderer)
    height = pixels.shape[0]
    rows, cols = np.mgrid[0:height, 0:pixels.shape[1]]
    inside = ((cols >= box.x0) & (cols <= box.x1) & (height - rows >= box.y0)
              & (height - rows <= box.y1))
    inside &= ~((cols >= legend.x0) & (cols <= legend.x1) & (height - rows >= legend.y0)
                & (height - rows <= legend.y1))
    shown = {}
    for line in components:
        colour = np.array(to_rgb(line.get_color())) * 255
        near = np.all(np.abs(pixels.astype(float) - colour) < 12, axis=-1) & inside
        shown[line.get_label()] = int(near.sum())
    assert min(shown.values()) > 0.1 * np.median(list(shown.values())), shown


def test_a_second_report_draws_nothing_unless_something_changed(built, tmp_path,
                                                                  monkeypatch) -> None:
    """Redrawing costs the figures; with the same runs and code they are kept. A figure file
    edited or removed is drawn again, and fresh data (no digest) draws everything."""
    out, data, _ = built
    folder = tmp_path / "r"
    (folder / report.RUNS).mkdir(parents=True)
    report.write_report(folder, data)
    drawn_now: list[str] = []
    real = report.figure_bytes
    monkeypatch.setattr(report, "figure_bytes",
                        lambda fig, fmt: drawn_now.append(fig.get_suptitle()) or real(fig, fmt))
    before = {p.name: p.read_bytes() for p in folder.iterdir() if p.is_file()}
    report.write_report(folder, data)
    assert drawn_now == []
    assert {p.name: p.read_bytes() for p in folder.iterdir() if p.is_file()} == before
    (folder / "fig05_rbf_v1.png").write_bytes(b"edited")
    (folder / "fig21_rbf_error.pdf").unlink()
    report.write_report(folder, data)
    assert sorted(set(t.split(":")[0] for t in drawn_now)) == ["Figure 21", "Figure 5"]
    assert (folder / "fig05_rbf_v1.png").read_bytes() == before["fig05_rbf_v1.png"]
    drawn_now.clear()
    report.write_report(folder, dataclasses.replace(data, digest=""))
    assert len(drawn_now) == 2 * len(FIGURES)


# --------------------------------------------------------------------------- the page in a browser

def page_problems(page_file: Path) -> tuple[list[str], int]:
    """Open page_file in Debian's chromium (headless, through Playwright: its own browser
    download is not used) and list what went wrong: images not loaded (naturalWidth 0), console
    errors, page errors and failed requests; and the number of images."""
    import shutil

    from playwright.sync_api import sync_playwright

    browser_path = shutil.which("chromium") or shutil.which("chromium-browser")
    assert browser_path, "no chromium on PATH: apt-get install chromium (.ci/run does)"
    problems: list[str] = []
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=browser_path, headless=True,
                                    args=["--no-sandbox"])
        try:
            page = browser.new_page()
            page.on("console", lambda m: problems.append(f"console {m.type}: {m.text}")
                    if m.type == "error" else None)
            page.on("pageerror", lambda e: problems.append(f"page error: {e}"))
            page.on("requestfailed", lambda r: problems.append(f"request failed: {r.url}"))
            page.goto(page_file.resolve().as_uri(), wait_until="load")
            images = page.evaluate("Array.from(document.images).map(i => "
                                   "[i.getAttribute('src'), i.complete, i.naturalWidth])")
        finally:
            browser.close()
    problems += [f"image not loaded: {src}" for src, complete, width in images
                 if not complete or width == 0]
    return problems, len(images)


def test_the_html_page_shows_every_figure_in_a_browser(built, tmp_path) -> None:
    """index.html opened from the folder, no server: every figure loads, the console is
    clean; a folder with one figure missing or broken is caught."""
    out, data, _ = built
    page = out / report.PAGE
    text = page.read_text()
    srcs = re.findall(r'<img src="([^"]+)"', text)
    assert srcs == [f"{spec.stem}.png" for spec in FIGURES]  # relative, in order
    assert "<table>" in text and "rbf-dsc-nodamp" in text and "http" not in text
    problems, images = page_problems(page)
    assert problems == [] and images == len(FIGURES), problems
    broken = tmp_path / "broken"
    broken.mkdir()
    for path in out.iterdir():
        if path.is_file():
            (broken / path.name).write_bytes(path.read_bytes())
    (broken / "fig07_rbf_v3.png").write_bytes(b"not a png")
    (broken / "fig12_weights_v1.png").unlink()
    problems, _ = page_problems(broken / report.PAGE)
    assert "image not loaded: fig07_rbf_v3.png" in problems
    assert "image not loaded: fig12_weights_v1.png" in problems
    assert any(p.startswith("console error") for p in problems), problems
