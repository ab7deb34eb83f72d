"""The closed loop of models that are not the AHV, given by path: one output (degree 1), two
(degrees 2 and 2, the two-link arm with its gravity trim) and three (degrees 1, 2 and 4). Each
flies its compiled loop, equal to the numpy reference within 1e-9 over 20 s, tracks a step in
each output to 1 % of the step, and runs lane-batched as it runs alone."""

from __future__ import annotations

import json
import re
import subprocess
from pathlib import Path

import numpy as np
import pytest

from ahv_codegen.compiled.params import run_inputs
from ahv_codegen.core import scenario as scenarios
from ahv_codegen.core.scenario import model_of
from ahv_codegen.sim.batch import simulate_batch
from ahv_codegen.sim.reference_loop import initial_loop_state, run_reference
from ahv_codegen.sim.simulate import simulate
from conftest import tutorial_argv, tutorial_blocks, tutorial_model_source

MODELS = Path(__file__).parent / "models"
FILES = {name: str(MODELS / f"{name}.py") for name in ("tank1", "arm2", "rig3")}
#: the uncertainty switched on at 8 s, unmodeled terms and the nets learning: every path of the
#: loop acts within the 20 s. 5 %: with the base gains, the rig's degree-4 link loop is unstable
#: from about 10 % of inertia error on (it loses track at 20 %, and two rollouts that differ by
#: rounding then part as fast as the loop diverges: a comparison of nothing)
EXERCISED = {"uncertainty": {"delta": 0.05, "t_switch": 8.0}}


def _relative(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    scale = np.max(np.abs(b), axis=0)
    return np.max(np.abs(a - b), axis=0) / np.where(scale > 0, scale, 1.0)


@pytest.fixture(scope="module", params=[f"{m}+{c}" for m in FILES
                                        for c in ("rbf-dsc", "rbf-dsc-robust")])
def runs(request):
    name, _, controller = request.param.partition("+")
    extra = {}
    model = scenarios.model_of({"model": FILES[name]})
    if model.loop.disturbance:
        n = len(model.loop.disturbance)
        extra["unmodeled"] = {"amplitude": [1e-3] * n, "frequency": [0.7] * n}
    if controller == "rbf-dsc-robust":  # the estimator moving p_hat, kappa adapting
        extra["robust"] = {"estimator_rate": 5.0, "estimator_scale": [1.0] * model.n_states,
                           "kappa_rate": [1e-3] * len(model.outputs), "priority": False}
    return both(scenarios.load("paper", {"model": FILES[name], "controller": controller,
                                         **EXERCISED, **extra}))


def both(s: dict):
    """(the compiled run, the numpy reference run) of scenario s."""
    compiled = simulate(s)
    inputs = run_inputs(s, compiled.trim.state, compiled.trim.input)
    xi0 = initial_loop_state(inputs.x0, inputs.u0, inputs.P, inputs.structure, s["model"])
    reference = run_reference(xi0, inputs.P, inputs.structure, inputs.n_steps, inputs.k_switch,
                              record_every=inputs.log_every, model_name=s["model"])
    return compiled, reference


def assert_equal_within_1e_9(compiled, reference) -> None:
    """Plant states at every logged row and the whole loop state at the end, relative to each
    component's scale over the run."""
    assert compiled.scenario["t_final"] == 20.0
    assert reference.failed is None and not compiled.diverged
    model = model_of(compiled.scenario)
    x_compiled = np.column_stack([compiled[c] for c in model.state_names])
    assert x_compiled.shape == reference.states[:, :model.n_states].shape
    worst = _relative(x_compiled, reference.states[:, :model.n_states])
    assert np.all(worst <= 1e-9), worst
    err = np.abs(compiled.final_state - reference.states[-1])
    scale = np.maximum(np.abs(reference.states).max(axis=0), 1e-12)
    assert np.max(err / scale) <= 1e-9


def test_compiled_equals_numpy_within_1e_9_over_20_s(runs) -> None:
    compiled, reference = runs
    assert_equal_within_1e_9(compiled, reference)
    # the loop did something: every input moved off the trim and the nets learned
    model = model_of(compiled.scenario)
    for j, u in enumerate(model.input_names):
        assert np.max(np.abs(compiled[u] - compiled.trim.input[j])) > 0, u
    assert max(compiled[c].max() for c in compiled.columns if c.startswith("wnorm_")) > 0


@pytest.mark.parametrize("name", FILES)
def test_a_step_in_each_output_is_tracked_to_1_percent(name: str) -> None:
    """The model's base scenario (a step of a tenth of each output's scale), nominal: by the end
    of 20 s each output is within 1 % of the step from its command."""
    s = scenarios.load("paper", {"model": FILES[name]})
    result = simulate(s)
    assert result.metrics["status"] == "ok"
    model = model_of(s)
    for o, i in zip(model.outputs, model.output_indices):
        step = s["reference"][f"d{o.state}"]
        command = result.trim.state[i] + step
        assert abs(step) > 0
        assert abs(result[o.state][-1] - command) <= 0.01 * abs(step), o.state
        # and it moved: the step was not tracked by standing still
        assert abs(result[o.state][-1] - result.trim.state[i]) > 0.9 * abs(step)


@pytest.mark.parametrize("name", FILES)
def test_lane_batched_rollout_equals_the_scalar_one(name: str) -> None:
    runs = [scenarios.load("paper", {"model": FILES[name], "t_final": 5.0,
                                     "uncertainty": {"delta": d, "t_switch": 1.0}})
            for d in (0.0, 0.1, 0.2)]
    batched = simulate_batch(runs, lanes=2)
    for s, b in zip(runs, batched):
        alone = simulate(s)
        np.testing.assert_array_equal(b.final_state, alone.final_state)
        assert b.metrics["rms_" + model_of(s).outputs[0].state] == \
            alone.metrics["rms_" + model_of(s).outputs[0].state]


def _tutorial_run(folder: Path, command: str, results: str) -> tuple[str, dict, np.lib.npyio.NpzFile]:
    """docs/extending.md's command as printed, run in folder: (stdout, metrics, timeseries)."""
    done = subprocess.run(tutorial_argv(command), cwd=folder, capture_output=True, text=True,
                          timeout=600)
    assert done.returncode == 0, done.stderr
    out = folder / "results" / results
    return (done.stdout, json.loads((out / "metrics.json").read_text()),
            np.load(out / "timeseries.npz"))


def test_the_tutorial_gimbal_flies_its_closed_loop_as_the_doc_says(tmp_path: Path) -> None:
    """docs/extending.md, "Flying it in the closed loop", followed literally: its model file,
    its sim command, the lines it prints (but the wall time), both steps tracked to 1 %; then
    its scenario file and the command that flies it."""
    (tmp_path / "gimbal.py").write_text(tutorial_model_source())
    stdout, metrics, series = _tutorial_run(tmp_path, "python -m ahv_codegen.sim --model gimbal.py",
                                            "gimbal")
    shown = next(b for _, b in tutorial_blocks() if b.startswith("gimbal: rbf-dsc")).splitlines()
    printed = stdout.splitlines()
    assert re.fullmatch(re.escape(shown[0]).replace(r"\.\.\.", ".*"), printed[0]), printed[0]
    assert printed[1:3] == shown[1:3]  # the header and the whole-run RMS errors
    assert metrics["status"] == "ok"
    s = scenarios.load("paper", {"model": str(tmp_path / "gimbal.py")})
    for state in ("psi", "theta"):
        step = s["reference"][f"d{state}"]
        start = series[state][0]
        assert abs(series[state][-1] - (start + step)) <= 0.01 * abs(step)
    toml = next(b for language, b in tutorial_blocks() if language == "toml")
    (tmp_path / "gimbal-step.toml").write_text(toml)
    _, metrics, series = _tutorial_run(tmp_path, "python -m ahv_codegen.sim --scenario "
                                                 "gimbal-step.toml", "gimbal-step-gimbal")
    assert metrics["status"] == "ok"
    assert abs(series["theta"][-1] - (series["theta"][0] + 0.2)) <= 0.01 * 0.2


def test_the_gimbal_loop_equals_the_numpy_reference(tmp_path: Path) -> None:
    """The tutorial's loop (degrees 2 and 3) against the numpy reference, 1e-9 over 20 s, with
    an uncertainty switched on at 8 s."""
    (tmp_path / "gimbal.py").write_text(tutorial_model_source())
    assert_equal_within_1e_9(*both(scenarios.load("paper", {"model": str(tmp_path / "gimbal.py"),
                                                           **EXERCISED})))


# --------------------------------------------------------------------------- the studies

#: a short arm run: the uncertainty on at 2 s of 4 (the studies' numbers are not the point)
SHORT_ARM = 't_final = 4.0\n[uncertainty]\nt_switch = 2.0\n'


def _arm_scenario(folder: Path) -> Path:
    """A scenario file naming the arm by path (`model = "FILE"`)."""
    path = folder / "arm-short.toml"
    path.write_text(f'model = "{FILES["arm2"]}"\n' + SHORT_ARM)
    return path


def test_a_campaign_over_the_arms_corners_by_path_names_its_columns_from_its_outputs(
        tmp_path: Path, capsys) -> None:
    """`campaign --model FILE --corners`: the 2^2 corners of the arm's d_m2, d_b, summary.csv's
    columns and summary.json's metrics named from its outputs and inputs (rms_q1, tv_tau2,
    osc_tau2), each cell the run file's number, the plots per output; a rerun resumes (its run
    files pass the arm's record schema)."""
    from ahv_codegen.cli.campaign import main as campaign
    from ahv_codegen.studies.campaign_summary import csv_columns
    from ahv_codegen.studies.names import metrics

    arm = model_of({"model": FILES["arm2"]})
    out = tmp_path / "c"
    argv = ["--model", FILES["arm2"], "--corners", "--delta", "0.2", "--t-final", "4",
            "--t-switch", "2", "--workers", "2", "--out", str(out)]
    assert campaign(argv) == 0
    table = capsys.readouterr().out
    assert "worst rms_q1" in table and "worst rms_q2" in table and "rms_V" not in table
    rows = (out / "summary.csv").read_text().splitlines()
    header = rows[0].split(",")
    assert tuple(header) == csv_columns(arm)
    assert {"p_m2", "p_b", "rms_q1", "rms_q2", "tv_tau1", "sat_tau2", "osc_tau2"} <= set(header)
    assert not {"rms_V", "rms_h", "p_rho"} & set(header) and len(rows) == 1 + 4
    for row in rows[1:]:
        cells = dict(zip(header, row.split(",")))
        record = json.loads((out / "runs" / f"{int(cells['run']):06d}.json").read_text())
        for name in ("rms_q1", "rms_q2", "max_abs_q2"):
            assert float(cells[name]) == record["metrics"][name] > 0
    summary = json.loads((out / "summary.json").read_text())
    assert list(summary["metrics"]) == [m for m in metrics(arm) if m in summary["metrics"]]
    assert summary["metrics"]["rms_q2"]["worst_run"] in range(4)
    assert {"worst_rms_q1.png", "worst_rms_q2.png", "hist_rms.png"} <= \
        {p.name for p in (out / "plots").iterdir()}
    assert campaign([*argv, "--no-plots"]) == 0
    assert "(0 run now, 4 already done)" in capsys.readouterr().out


def test_margin_on_the_arm_returns_a_margin_statement(tmp_path: Path) -> None:
    """`margin` on a scenario naming the arm by path: the bisection over its 4 corners and the
    trim ceiling of its pose, in margin.json; a failure's reason is in the arm's errors."""
    from ahv_codegen.cli.margin import main as margin

    out = tmp_path / "m"
    assert margin(["--controller", "rbf-dsc", "--scenario", str(_arm_scenario(tmp_path)),
                   "--tol", "0.2", "--bracket", "0", "0.4", "--workers", "2", "--quiet",
                   "--out", str(out)]) == 0
    report = json.loads((out / "margin.json").read_text())
    assert re.fullmatch(r"(margin >= 0\.4 .*|margin < 0 .*|[0-9.]+ <= margin < [0-9.]+)",
                        report["statement"]), report["statement"]
    assert report["criterion"].startswith("all 4 corners status ok")
    assert all(sum(t["status_counts"].values()) == 4 for t in report["tried"])
    ceiling = report["trim_ceiling"]
    assert (ceiling["q1"], ceiling["q2"]) == (0.6, 0.4)  # the arm's pose, its trim conditions
    assert "trim ceiling" in ceiling["statement"]
    failure = report["first_failure"]
    if failure and failure["status"] == "lost":
        assert "max_abs_q1" in failure["reason"] and "V" not in failure["reason"]
    assert (out / "margin.png").stat().st_size > 0


def test_conditions_on_the_arm_gives_its_rows(tmp_path: Path, capsys) -> None:
    """`conditions --model FILE`: a step of each output alone (both signs, 1 and 2 times the
    base step), noise on its noise states, a lag of its lagged input, rate limits of each input,
    a measurement delay and all at once, each an ordinary run with the arm's metrics."""
    from ahv_codegen.cli.conditions import main as conditions
    from ahv_codegen.studies.conditions import CONDITIONS

    scenario = tmp_path / "short.toml"
    scenario.write_text(SHORT_ARM)
    out = tmp_path / "t"
    assert conditions(["--model", FILES["arm2"], "--scenario", str(scenario), "--controller",
                       "rbf-dsc", "--workers", "2", "--out", str(out)]) == 0
    table = capsys.readouterr().out
    records = json.loads((out / "conditions.json").read_text())
    rows = list(dict.fromkeys(r["condition"] for r in records))
    ahv_only = [r for r in CONDITIONS if "step" in r or "elevator" in r or "start" in r]
    assert not set(rows) & set(ahv_only)  # none of the AHV's steps, elevator or start
    base = scenarios.load(str(scenario), {"model": FILES["arm2"]})
    for y in ("q1", "q2"):
        step = base["reference"][f"d{y}"]
        assert [r for r in rows if r.startswith(f"{y} step ")] == \
            [f"{y} step {k * step:+.3g} rad" for k in (1, -1, 2, -2)]
    assert "tau2 lag 20 ms" in rows and "measurement delay 10 ms" in rows
    assert any(r.startswith("rate limits tau1 ") and ", tau2 " in r for r in rows)
    assert any(r.startswith("sensor noise") for r in rows) and len(rows) == 1 + 8 + 5
    for r in records:
        assert r["status"] in ("ok", "lost", "oscillating", "diverged")
        assert {"rms_q1_after", "max_abs_q2", "sat_tau1"} <= set(r) and "rms_V" not in r
        assert f"| {r['condition']} | {r['status']}" in table
    assert (out / "conditions.md").read_text().strip() == table.strip()


def test_too_many_corners_are_refused_in_one_line(monkeypatch, capsys) -> None:
    """More uncertain parameters than MAX_CORNER_PARAMS: --corners is refused (exit 2, one
    line naming the count and --samples); samples of the same model still run."""
    from ahv_codegen.cli.campaign import main as campaign
    from ahv_codegen.studies import spec

    monkeypatch.setattr(spec, "MAX_CORNER_PARAMS", 1)  # the arm's 2 are then too many
    assert campaign(["--model", FILES["arm2"], "--corners", "--out", "never"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "2 uncertain parameters" in err
    assert "--corners" in err and "--samples" in err and not Path("never").exists()
    assert len(spec.CampaignSpec.create(model=FILES["arm2"], samples=3, t_final=4.0,
                                        t_switch=2.0)) == 3
