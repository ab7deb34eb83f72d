"""The conditions of a flight-control test: another trim point, actuator lag and rate limits,
transport delays, sensor noise; and the metrics that say honestly how a run went."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from ahv_codegen.core import scenario as scenarios
from ahv_codegen.derive.loop_layout import loop_state_layout
from conftest import STEP_METRICS
from ahv_codegen.compiled.loop_library import load_loop
from ahv_codegen.compiled.params import run_inputs
from ahv_codegen.core.sensor_noise import noise_key, standard_normals
from ahv_codegen.cli.sim import main
from ahv_codegen.sim.simulate import simulate
from ahv_codegen.sim.trim import trim

EVERY_STEP = {"log_interval": 0.001}
TINY_NOISE = {"seed": 7, "V": 1e-6, "h": 1e-7, "gamma": 1e-9, "alpha": 1e-9, "q": 1e-9}


def run(**overrides) -> object:
    return simulate(scenarios.load("paper", overrides))


def test_rate_limits_hold_at_every_step() -> None:
    """Logged at every step, what the plant receives never moves faster than its limit, while
    the controller's command does (so the limits bind)."""
    r = run(t_final=3.0, **EVERY_STEP,
            actuators={"delta_e_rate": 1.0, "eta_c_rate": 0.5, "delta_e_bandwidth": 0.0})
    assert not r.diverged and len(r["t"]) == 3001
    for column, rate in (("delta_e", 1.0), ("eta_c", 0.5)):
        moved = np.abs(np.diff(r[column]))
        assert moved.max() <= rate * 1e-3 * (1 + 1e-12), column
        assert moved.max() >= rate * 1e-3 * (1 - 1e-9), column  # the limit is reached
    assert np.abs(np.diff(r["delta_e_cmd"])).max() > 1e-3  # faster than the limit allows


def test_elevator_lag_is_first_order() -> None:
    """With the lag alone, delta_e[k] = delta_e[k-1] + (1 - exp(-w dt)) (cmd[k] - delta_e[k-1])."""
    r = run(t_final=1.0, **EVERY_STEP, actuators={"delta_e_bandwidth": 20.0})
    de, cmd = r["delta_e"], r["delta_e_cmd"]
    gain = -math.expm1(-20.0 * 1e-3)
    np.testing.assert_allclose(de[1:], de[:-1] + gain * (cmd[1:] - de[:-1]), rtol=0, atol=1e-15)
    assert np.abs(de - cmd).max() > 1e-3


def test_a_command_delay_shifts_the_commands_by_whole_steps() -> None:
    """(The logged row recomputes the command in its own compiled function: equal to rounding.)"""
    r = run(t_final=2.0, **EVERY_STEP, delay={"command": 0.005})
    point = trim(4590.288, 33528.0)
    for plant, command, trimmed in (("eta_c", "eta_c_cmd", point.eta),
                                    ("delta_e", "delta_e_cmd", point.delta_e)):
        np.testing.assert_allclose(r[plant][5:], r[command][:-5], rtol=1e-12, atol=1e-12)
        np.testing.assert_array_equal(r[plant][:5], trimmed)  # flown trimmed before t = 0
        assert np.abs(r[plant][6:] - r[command][5:-1]).max() > 1e-6  # a shift of 5, not 4


def _commands_on_a_given_trajectory(s: dict, states: np.ndarray) -> np.ndarray:
    """The plant driven open-loop: each step, the loop state's plant part is overwritten with
    the given trajectory; the controller's commands (after position saturation) per step."""
    point = trim(s["initial"]["V"], s["initial"]["h"])
    inputs = run_inputs(s, point.state, point.input)
    loop = load_loop(inputs.structure)
    x = loop_state_layout(inputs.structure).slice("x")
    xi = np.asarray(loop.init(point.state, point.input, inputs.P)).ravel()
    cmd = [STEP_METRICS.index("eta_c_cmd"), STEP_METRICS.index("delta_e_cmd")]
    out = []
    for k, state in enumerate(states):
        xi[x] = state
        xi_next, metrics = loop.step(xi, inputs.P, k * s["dt"], 0.0, np.zeros(5))
        out.append(np.asarray(metrics).ravel()[cmd])
        xi = np.asarray(xi_next).ravel()
    return np.array(out)


def test_a_measurement_delay_shifts_the_commands_when_the_plant_is_driven_open_loop() -> None:
    """Zero references from the trim: the controller rests until the trajectory moves; the
    delayed controller sees the same sequence D steps later and so commands the same, D steps
    later."""
    moving = run(t_final=0.6, **EVERY_STEP, uncertainty={"t_switch": 0.0, "delta": 0.2})
    states = np.column_stack([moving[c] for c in ("V", "h", "gamma", "alpha", "q", "eta",
                                                  "eta_dot")])
    quiet_refs = {"reference": {"dV": 0.0, "dh": 0.0}}
    plain = _commands_on_a_given_trajectory(scenarios.load("paper", quiet_refs), states)
    delayed = _commands_on_a_given_trajectory(
        scenarios.load("paper", {**quiet_refs, "delay": {"measurement": 0.007}}), states)
    assert np.abs(np.diff(plain[:, 1])).max() > 1e-4  # the commands do move
    np.testing.assert_allclose(delayed[7:], plain[:-7], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(delayed[:7], np.tile(plain[0], (7, 1)), rtol=1e-9, atol=1e-12)


def test_the_same_seed_gives_the_same_run_and_another_seed_another() -> None:
    args = dict(t_final=2.0, uncertainty={"t_switch": 1.0})
    a = run(**args, noise=TINY_NOISE)
    b = run(**args, noise=TINY_NOISE)
    c = run(**args, noise={**TINY_NOISE, "seed": 8})
    quiet = run(**args)
    np.testing.assert_array_equal(a.log, b.log)
    assert a.metrics["rms_h"] == b.metrics["rms_h"]
    assert not np.array_equal(a.log, c.log) and a.metrics["rms_h"] != c.metrics["rms_h"]
    assert not np.array_equal(a.log, quiet.log)
    # the noise reaches the controller, not the metrics' truth: e_h is x_h - h_ref of the plant
    np.testing.assert_array_equal(a["e_h"], a["h"] - a["h_ref"])


def test_the_sensor_noise_is_standard_normal_and_counter_based() -> None:
    key = noise_key(3)
    samples = np.array([standard_normals(key, k, 5) for k in range(40_000)])
    assert samples.shape == (40_000, 5)
    assert np.abs(samples.mean(axis=0)).max() < 0.02
    assert np.abs(samples.std(axis=0) - 1).max() < 0.02
    assert np.abs(np.corrcoef(samples.T) - np.eye(5)).max() < 0.03
    assert standard_normals(key, 123, 5) == standard_normals(noise_key(3), 123, 5)
    assert standard_normals(key, 123, 5) != standard_normals(noise_key(4), 123, 5)


@pytest.mark.parametrize("V, h", [(4000.0, 30000.0), (5200.0, 36000.0)])
def test_a_run_started_at_another_trim_point_holds_it(V: float, h: float) -> None:
    point = trim(V, h)
    r = run(t_final=5.0, initial={"V": V, "h": h}, reference={"dV": 0.0, "dh": 0.0})
    assert not r.diverged
    np.testing.assert_allclose(r.trim.state, point.state)
    assert abs(point.alpha - trim(4590.288, 33528.0).alpha) > 1e-3  # another trim indeed
    for i, column in enumerate(("V", "h", "gamma", "alpha", "q", "eta")):
        np.testing.assert_allclose(r[column], point.state[i], rtol=1e-9, atol=1e-9)
    assert r["V_ref"][-1] == V and r["h_ref"][-1] == h


def test_references_step_from_the_initial_point() -> None:
    r = run(t_final=40.0, initial={"V": 4000.0, "h": 30000.0})
    assert not r.diverged
    assert 4030 < r["V_ref"][-1] < 4050 and 30030 < r["h_ref"][-1] < 30050  # 50 m/s, 50 m steps


BAD = [
    ("[actuators]\ndelta_e_bandwidth = -1.0", "actuators.delta_e_bandwidth"),
    ("[actuators]\ndelta_e_rate = -0.5", "actuators.delta_e_rate"),
    ("[actuators]\neta_c_rate = \"fast\"", "actuators.eta_c_rate"),
    ("[actuators]\nlag = 1.0", "actuators.lag"),
    ("[delay]\nmeasurement = 0.0015", "delay.measurement"),
    ("[delay]\ncommand = -0.001", "delay.command"),
    ("[delay]\nmeasurement = 2.0", "delay.measurement"),
    ("[noise]\nseed = -1", "noise.seed"),
    ("[noise]\nseed = 1.5", "noise.seed"),
    ("[noise]\nseed = 18014398509481984", "noise.seed"),
    ("[noise]\nh = -1.0", "noise.h"),
    ("[noise]\nq = nan", "noise.q"),
    ("[noise]\neta = 0.1", "noise.eta"),
    ("[initial]\nV = 3000.0", "initial.V"),
    ("[initial]\nh = 50000.0", "initial.h"),
    ("[initial]\nV = 0.0", "initial.V"),
    ("[initial]\nV = 100.0\n[envelope]\nV = [50.0, 6000.0]", "no trim"),
    ("[track]\nfinal_window = 0.0", "track.final_window"),
    ("[track]\nosc_window = 1.01", "track.osc_window"),
    ("[track]\nosc_sample = 0.0205", "track.osc_sample"),
    ("t_final = 1.0005", "t_final"),
    ("log_interval = 0.0015", "log_interval"),
]


@pytest.mark.parametrize("text, named", BAD, ids=[b[1] + str(i) for i, b in enumerate(BAD)])
def test_every_new_key_refuses_bad_values_in_one_line(tmp_path: Path, capsys, text: str,
                                                      named: str) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(text + "\n")
    out = tmp_path / "out"
    assert main(["--scenario", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("error: ") and named in err, err
    assert not out.exists() or not any(out.iterdir())


def test_a_scenario_file_without_a_name_writes_under_its_own_stem(tmp_path: Path,
                                                                  monkeypatch) -> None:
    (tmp_path / "gusty.toml").write_text("t_final = 1.0\n")
    (tmp_path / "named.toml").write_text("name = \"mine\"\nt_final = 1.0\n")
    monkeypatch.chdir(tmp_path)
    assert main(["--scenario", "gusty.toml", "--quiet"]) == 0
    assert main(["--scenario", "named.toml", "--quiet"]) == 0
    assert sorted(p.name for p in (tmp_path / "results").iterdir()) == ["gusty", "mine"]


def test_after_switch_metrics_are_null_without_samples_after_the_switch(tmp_path: Path,
                                                                        capsys) -> None:
    """A run that stops before the switch reports no after-switch numbers, not zeros."""
    path = tmp_path / "early.toml"
    path.write_text("t_final = 30.0\n[uncertainty]\nt_switch = 25.0\n[envelope]\n"
                    "h = [25000.0, 33530.0]\n")  # leaves the envelope before 10 s
    assert main(["--scenario", str(path), "--out", str(tmp_path / "o")]) == 3
    captured = capsys.readouterr()
    metrics = json.loads((tmp_path / "o" / "metrics.json").read_text())
    assert metrics["status"] == "diverged" and metrics["divergence"]["time"] < 10.0
    for key in ("rms_V_after", "rms_h_after", "max_abs_V_after", "max_abs_h_after",
                "osc_delta_e", "max_abs_V_final", "max_abs_h_final"):
        assert metrics[key] is None, key
    assert "n/a" in captured.out


def test_lost_track_and_oscillation_are_their_own_status() -> None:
    tight = run(t_final=3.0, track={"final_h": 1e-9, "final_window": 1.0})
    assert tight.metrics["lost_track"] and tight.metrics["status"] == "lost"
    assert not tight.diverged and run(t_final=3.0).metrics["status"] == "ok"


def test_a_late_switch_does_not_dilute_the_oscillation_measure() -> None:
    """The corner with an elevator limit cycle at Delta = 20 %: switched at 80 s or at 150 s of
    200 s, its total variation over the run drops by more than half, its oscillation measure
    stays far above the bound (the cycle grows for a minute after the switch)."""
    corner = {"delta": 0.2, "signs": [-1.0, -1.0, -1.0, 1.0, -1.0, -1.0]}
    early = run(uncertainty={**corner, "t_switch": 80.0})
    late = run(uncertainty={**corner, "t_switch": 150.0})
    quiet = run()
    assert early.metrics["status"] == late.metrics["status"] == "oscillating"
    assert quiet.metrics["status"] == "ok"
    assert late.metrics["tv_delta_e"] < 0.5 * early.metrics["tv_delta_e"]
    assert late.metrics["osc_delta_e"] > 0.6 * early.metrics["osc_delta_e"]
    assert late.metrics["osc_delta_e"] > 5 * late.scenario["track"]["osc_delta_e"]
    assert quiet.metrics["osc_delta_e"] < 0.1 * late.metrics["osc_delta_e"]


def test_the_conditions_table_runs_each_condition_and_says_how_it_went(tmp_path: Path,
                                                                        monkeypatch, capsys) -> None:
    from ahv_codegen.cli import conditions as conditions_cli
    from ahv_codegen.studies import conditions

    monkeypatch.setattr(conditions, "CONDITIONS", {
        "short": {"t_final": 2.0},
        "leaves the h envelope": {"t_final": 5.0, "envelope": {"h": [25000.0, 33530.0]}}})
    assert conditions_cli.main(["--controller", "dsc", "rbf-dsc", "--workers", "1",
                            "--out", str(tmp_path)]) == 0
    records = json.loads((tmp_path / "conditions.json").read_text())
    assert [(r["condition"], r["controller"], r["status"]) for r in records] == [
        ("short", "dsc", "ok"), ("short", "rbf-dsc", "ok"),
        ("leaves the h envelope", "dsc", "diverged"), ("leaves the h envelope", "rbf-dsc", "diverged")]
    table = (tmp_path / "conditions.md").read_text()
    assert table == capsys.readouterr().out
    assert table.count("diverged at") == 2 and "h outside envelope" in table


@pytest.mark.parametrize("args", [["--controller", "pid"], ["--delta", "0.9"], ["--workers", "0"],
                                  ["--scenario", "nowhere.toml"]])
def test_the_conditions_table_refuses_bad_arguments_in_one_line(args, capsys) -> None:
    from ahv_codegen.cli import conditions as conditions_cli

    assert conditions_cli.main(args) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("error: ")


def test_no_condition_carries_a_tuning_of_its_own() -> None:
    """Every row flies the base scenario's controller keys (rbf-dsc-robust's observer follows
    the declared noise by itself): the noisy rows resolve to the default [robust] section."""
    from ahv_codegen.studies import conditions

    assert all(set(keys) <= {"reference", "noise", "actuators", "delay", "initial", "envelope"}
               for keys in conditions.CONDITIONS.values())
    default = scenarios.load("paper")["robust"]
    for condition, _, s in conditions.jobs("paper", {}, ("rbf-dsc-robust",)):
        assert s["robust"] == default, condition
