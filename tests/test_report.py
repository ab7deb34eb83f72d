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
    expected = sorted([f"{s.stem}.{f}" for s in FIGURES for f in report.FORMATS] + [report.REPORT])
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
    monkeypatch.setattr(report_data, "replay_weights", no_simulation)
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
    monkeypatch.setattr(report, "compute", lambda cache, overrides=None, *, fresh=False,
                        progress=None: calls.append(("compute", cache, fresh)) or data)
    monkeypatch.setattr(report, "write_report", lambda out, d, figures=None:
                        calls.append(("write", out, d)) or [out / report.REPORT])
    out = tmp_path / "r"
    assert report_cli.main(["--out", str(out), "--fresh"]) == 0
    assert calls == [("compute", out / "runs", True), ("write", out, data)]
    assert f"wrote {out / report.REPORT}" in capsys.readouterr().out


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
