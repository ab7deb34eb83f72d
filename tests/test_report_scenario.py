"""`ahv report --scenario`: Figures 1-4 of another scenario than the paper's, derived from its
model, for every controller at both Deltas; a run that diverges is drawn up to its stop.

Fast: the parker scenario cut to 1 s (a copy of its file with t_final = 1; its gains are its
own, whatever they are), and that copy once more with an envelope every run must leave.
"""

from __future__ import annotations

import math
import re
import tomllib
from importlib import resources
from pathlib import Path

import numpy as np
import pytest
import tomli_w

from ahv_codegen.cli import report as report_cli
from ahv_codegen.core import scenario as scenarios
from ahv_codegen.core.scenario import model_of
from ahv_codegen.derive.models import load as load_definition
from ahv_codegen.report import writer
from ahv_codegen.report.data import SCENARIO_CONTROLLERS as CONTROLLERS, DELTAS, ReportData, compute, run_key
from ahv_codegen.report.responses import responses
from ahv_codegen.sim.simulate import simulate

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
MODELS = Path(__file__).parent / "models"


def parker_copy(folder: Path, **changes) -> Path:
    """The parker scenario's file with t_final = 1 s and the changes (tables merged)."""
    text = (resources.files("ahv_codegen") / "scenarios" / "parker.toml").read_text()
    data = {**tomllib.loads(text), "t_final": 1.0}
    for key, value in changes.items():
        data[key] = {**data.get(key, {}), **value} if isinstance(value, dict) else value
    path = folder / "parker-short.toml"
    path.write_text(tomli_w.dumps(data))
    return path


def _report(folder: Path, scenario: Path) -> tuple[Path, ReportData, dict]:
    """The CLI's report of scenario into folder/report, then its runs read back from the
    cache (nothing is simulated again) and its figures drawn as objects."""
    out = folder / "report"
    code = report_cli.main(["--scenario", str(scenario), "--out", str(out), "--quiet"])
    data = compute(out / writer.RUNS, scenario=scenario)
    assert code == (3 if data.diverged else 0)
    return out, data, writer.render(data)


@pytest.fixture(scope="module")
def parker(tmp_path_factory) -> tuple[Path, ReportData, dict]:
    folder = tmp_path_factory.mktemp("parker")
    return _report(folder, parker_copy(folder))


@pytest.fixture(scope="module")
def diverging(tmp_path_factory) -> tuple[Path, ReportData, dict]:
    """parker cut to 1 s with V and h held within 5 cm of the trim: following the reference
    steps (both reach 5 cm at 0.32 s) or failing to takes every run out of that envelope."""
    folder = tmp_path_factory.mktemp("diverging")
    start = scenarios.load("parker")["initial"]
    envelope = {"V": [start["V"] - 0.05, start["V"] + 0.05],
                "h": [start["h"] - 0.05, start["h"] + 0.05]}
    return _report(folder, parker_copy(folder, envelope=envelope))


def test_it_writes_four_figures_report_md_and_index_html(parker) -> None:
    out, data, figures = parker
    assert not data.paper and data.base["name"] == "parker" and len(data.runs) == len(CONTROLLERS) * len(DELTAS)
    assert set(data.runs) == {run_key(c, d) for c in CONTROLLERS for d in DELTAS}
    stems = [spec.stem for spec in writer.figure_specs(data)]
    assert len(stems) == 4 and list(figures) == stems
    files = sorted(p.name for p in out.iterdir() if p.is_file())
    assert files == sorted([f"{s}.{f}" for s in stems for f in writer.FORMATS]
                           + [writer.REPORT, writer.PAGE])
    for stem in stems:
        assert (out / f"{stem}.png").read_bytes()[:8] == PNG_MAGIC
        assert (out / f"{stem}.pdf").read_bytes()[:5] == b"%PDF-"
    text = (out / writer.REPORT).read_text()
    assert text.startswith("# Figures 1-4 of the paper's report for scenario `parker`")
    positions = [text.index(f"]({stem}.png)") for stem in stems]
    assert positions == sorted(positions)
    for number, spec in enumerate(writer.figure_specs(data), 1):
        assert spec.number == number and f"## Figure {number}: {spec.title}" in text
    why = [line for line in text.splitlines() if "Figures 5-21" in line]
    assert len(why) == 1 and "paper scenario only" in why[0]
    page = (out / writer.PAGE).read_text()
    assert re.findall(r'<img src="([^"]+)"', page) == [f"{s}.png" for s in stems]
    assert "http" not in page


def test_the_rows_are_the_model_s_outputs_errors_inputs_and_other_states(parker) -> None:
    """Figure by figure, the columns drawn are the model's, named and in its units (angles in
    degrees): nothing is typed per vehicle."""
    _, data, figures = parker
    model = model_of(data.base)
    assert model.name == "parker-design"
    ys, us = [o.state for o in model.outputs], list(model.input_names)
    expected = [ys + [f"{y}_ref" for y in ys], [f"e_{y}" for y in ys],
                us + [f"{u}_cmd" for u in us], [x for x in model.state_names if x not in ys]]
    for fig, columns in zip(figures.values(), expected):
        drawn = {(a.get_gid() or "").split("|peaks_")[-1] for ax in fig.axes
                 for a in ax.get_lines() if a.get_gid()}
        assert drawn == set(columns)
    labels = {stem: [ax.get_ylabel() for ax in fig.axes if ax.get_ylabel()]
              for stem, fig in figures.items()}
    assert labels["fig01_outputs"] == ["V [m/s]", "h [m]"]
    assert labels["fig03_inputs"] == ["Phi_c [–]", "delta_e [deg]"]
    assert labels["fig04_states"] == ["gamma [deg]", "theta [deg]", "Q [deg/s]", "Phi [–]",
                                      "Phi_dot [1/s]"]
    titles = [ax.get_title(loc="left") for ax in figures["fig04_states"].axes]
    assert "pitch angle theta, Δ = 20 %" in titles


def _unit(model, column: str) -> str:
    base = column.removeprefix("e_").removesuffix("_ref").removesuffix("_cmd")
    return model.unit_of(base)


def test_every_line_is_the_run_s_data_and_every_run_is_drawn(parker) -> None:
    _, data, figures = parker
    model = model_of(data.base)
    for stem, fig in figures.items():
        for ax in fig.axes:
            keys = set()
            for line in ax.get_lines():
                if not line.get_gid():
                    continue
                key, what = line.get_gid().split("|peaks_")
                run = data.runs[key]
                rows = run.peaks[what]
                scale = math.degrees(1.0) if _unit(model, what).startswith("rad") else 1.0
                np.testing.assert_array_equal(line.get_xdata(), rows[:, 0])
                np.testing.assert_array_equal(line.get_ydata(), rows[:, 1] * scale)
                keys.add(key)
            delta = float(ax.get_title(loc="left").split("Δ = ")[1].split(" %")[0]) / 100
            assert keys == {run_key(c, delta) for c in CONTROLLERS}, (stem, ax.get_title())


def test_the_peaks_are_the_extremes_of_every_step_of_the_same_run(parker) -> None:
    """What is drawn comes from the run flown again with a row per step: that run's log,
    sampled, is the report's log, and the lines pass its every extreme and end on its last
    row."""
    _, data, _ = parker
    run = data.run("rbf-dsc", 0.2)
    s = run.scenario
    dense = simulate({**s, "log_interval": s["dt"]})
    every = round(s["log_interval"] / s["dt"])
    np.testing.assert_array_equal(dense.log[::every], run.log)
    for column, rows in run.peaks.items():
        x = dense[column]
        assert rows[:, 1].max() == x.max() and rows[:, 1].min() == x.min(), column
        assert rows[-1, 0] == dense["t"][-1] and rows[-1, 1] == x[-1], column
        np.testing.assert_array_equal(np.diff(rows[:, 0]) >= 0, True)


def _marked(gid: str | None) -> bool:
    """A line that carries the stop of its run: a run's own column (not a reference or a
    command drawn with it)."""
    return bool(gid) and not gid.endswith(("_ref", "_cmd"))


def test_a_run_that_diverges_is_drawn_to_its_stop_and_captioned(diverging) -> None:
    out, data, figures = diverging
    assert len(data.diverged) == len(data.runs) == len(CONTROLLERS) * len(DELTAS)
    captions = [spec.caption(data) for spec in writer.figure_specs(data)]
    text = (out / writer.REPORT).read_text()
    assert "**Diverged runs:**" in text
    for run in data.runs.values():
        stop = run.metrics["divergence"]
        assert stop["reason"] in ("V outside envelope", "h outside envelope",
                                  "|theta| above limit"), stop
        said = f"`{run.controller}` stopped at t = {stop['time']:.4g} s: {stop['reason']}"
        for c in captions:
            assert said in c
        last = (stop["step"] - 1) * run.scenario["dt"]  # the last step before the stop
        for column, rows in run.peaks.items():
            assert rows[-1, 0] == pytest.approx(last, abs=1e-9), (run.key, column)
        assert run.log[-1, 0] <= last
    for fig in figures.values():
        for ax in fig.axes:
            for line in ax.get_lines():
                if _marked(line.get_gid()):
                    assert line.get_marker() == "x" and \
                        list(line.get_markevery()) == [len(line.get_xdata()) - 1], line.get_gid()
    caption4 = captions[3]
    run = data.run("rbf-dsc", 0.1)
    theta = run.metrics["divergence"]["state"][model_of(data.base).state_names.index("theta")]
    assert f"theta {math.degrees(theta):.3g} deg" in caption4


def test_no_run_that_ends_is_marked_as_stopped(parker, diverging) -> None:
    """The cross is where a run diverged, only there."""
    for _, data, figures in (parker, diverging):
        for fig in figures.values():
            for ax in fig.axes:
                for line in ax.get_lines():
                    gid = line.get_gid()
                    if _marked(gid):
                        stopped = data.runs[gid.split("|")[0]].metrics["diverged"]
                        assert (line.get_marker() == "x") == stopped, gid


def test_figure_4_is_left_out_when_every_state_is_an_output() -> None:
    tank = load_definition(str(MODELS / "tank1.py"))
    assert [r.number for r in responses(tank)] == [1, 2, 3]
    ahv = load_definition("ahv")
    assert [row.column for row in responses(ahv)[3].rows] == ["gamma", "alpha", "q", "eta",
                                                               "eta_dot"]


@pytest.mark.parametrize("content, message", [
    (None, "neither a builtin scenario"),
    ('model = "parker"\n', "cannot be flown by the RBF-DSC loop"),
])
def test_bad_scenario_is_one_line_exit_2_and_nothing_written(tmp_path, capsys, content,
                                                            message) -> None:
    scenario = "no-such-scenario"
    if content is not None:
        scenario = str(tmp_path / "plant.toml")
        Path(scenario).write_text(content)
    out = tmp_path / "out"
    code = report_cli.main(["--scenario", scenario, "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and message in err[0], err
    assert "Traceback" not in err[0] and not out.exists()


def test_the_default_folder_is_named_by_the_scenario(tmp_path, monkeypatch) -> None:
    """results/report-<name> for another scenario (a file's name if it gives one, else its
    stem), results/report for the paper's."""
    seen = []

    class Chosen(Exception):
        """Raised where the folder is checked: the run stops before any work."""

    def check(out: Path) -> None:
        seen.append(out)
        raise Chosen

    monkeypatch.setattr(report_cli, "check_writable", check)
    named = tmp_path / "anything.toml"
    named.write_text('name = "tried"\nmodel = "curved"\n')
    unnamed = tmp_path / "stem.toml"
    unnamed.write_text('model = "curved"\n')
    for argv in (["--scenario", "parker"], ["--scenario", str(named)],
                 ["--scenario", str(unnamed)], []):
        with pytest.raises(Chosen):
            report_cli.run(report_cli.parser().parse_args(argv))
    assert seen == [Path("results/report-parker"), Path("results/report-tried"),
                    Path("results/report-stem"), Path("results/report")]
