"""The oracle (python -m ahv_codegen.oracle): its solutions replayed through the compiled plant
(sim --inputs) are the oracle's trajectories and meet every limit at every step; it is below a
controller's cost from the same state; an impossible window ends infeasible; bad input is one
line, exit 2, nothing written."""

from __future__ import annotations

import json
import signal
from pathlib import Path

import casadi as ca

import numpy as np
import pytest

from ahv_codegen.core import scenario as scenarios
from ahv_codegen.cli.oracle import main as oracle
from ahv_codegen.cli.sim import main as sim

#: The elevator with a 20 ms lag and both rate limits: the actuators the oracle must model.
ACTUATORS = "[actuators]\ndelta_e_bandwidth = 50.0\ndelta_e_rate = 0.5\neta_c_rate = 0.5\n"
#: How much the oracle's window cost may exceed a controller's (relative): the oracle's inputs
#: are linear over each 10 ms interval while a controller's change every 1 ms step, so the
#: oracle's optimum over its input class can sit above the true optimum by the discretisation's
#: loss, O(interval^2) and measured far below this (the controller's cost is orders above).
DISCRETISATION_TOL = 0.01
CORNER_27 = "[1.0, -1.0, -1.0, 1.0, -1.0, -1.0]"  # +--+--: the weakest elevator


def _scenario_file(tmp_path: Path, name: str, text: str) -> Path:
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    return path


def _series(folder: Path) -> dict[str, np.ndarray]:
    with np.load(folder / "timeseries.npz") as data:
        return {c: data[c] for c in data["columns"]}


def assert_replay_holds(out: Path, replayed: Path, t1: float) -> None:
    """sim --inputs on the oracle's answer in out: its states are the oracle's (1e-6) and every
    limit holds at every step."""
    record = json.loads((out / "oracle.json").read_text())
    assert record["status"] == "optimal" and record["cost"] > 0
    assert sim(["--scenario", str(out / "scenario.toml"), "--inputs", str(out / "inputs.csv"),
                "--t-final", str(t1), "--out", str(replayed), "--quiet"]) == 0
    a, b = _series(out), _series(replayed)
    s = scenarios.load(out / "scenario.toml")
    assert len(a["t"]) == len(b["t"]) == record["steps"] + 1
    for c in ("V", "h", "gamma", "alpha", "q", "eta", "eta_dot"):
        np.testing.assert_allclose(b[c], a[c], rtol=1e-6, atol=1e-9, err_msg=c)
    env, dt = s["envelope"], s["dt"]
    assert np.all(np.abs(b["alpha"]) <= env["alpha_max"])
    assert np.all((b["V"] >= env["V"][0]) & (b["V"] <= env["V"][1]))
    assert np.all((b["h"] >= env["h"][0]) & (b["h"] <= env["h"][1]))
    for u in ("eta_c", "delta_e"):
        lo, hi = s["limits"][u]
        cmd = b[f"{u}_cmd"][1:]
        assert np.all((cmd >= lo) & (cmd <= hi)), u
        rate = s["actuators"][f"{u}_rate"]
        if rate > 0:  # the applied input never moves faster than the limit
            assert np.abs(np.diff(b[u])).max() <= rate * dt * (1 + 1e-9), u
    if s["actuators"]["delta_e_bandwidth"] > 0:  # the lag sits between command and input
        assert np.abs(b["delta_e_cmd"][1:] - b["delta_e"][1:]).max() > 1e-4
    np.testing.assert_allclose(record["rms_h"], np.sqrt(np.mean(b["e_h"][1:] ** 2)), rtol=1e-6)


@pytest.mark.parametrize("actuators", ["", ACTUATORS], ids=["ideal", "lag-and-rate-limits"])
def test_replay_equals_the_oracle_and_meets_every_limit(tmp_path: Path, actuators: str) -> None:
    scen = _scenario_file(tmp_path, "s", actuators)
    out = tmp_path / "oracle"
    assert oracle(["--scenario", str(scen), "--corner", "27", "--window", "80", "80.4",
                   "--out", str(out), "--quiet"]) == 0
    assert_replay_holds(out, tmp_path / "replay", 80.4)


def controller_window_cost(tmp_path: Path, controller: str, signs: str, t1: float,
                           t0: float) -> float:
    """The controller's mean of e_V^2 + e_h^2 over the steps in (t0, t1], from its own time
    series logged at every step."""
    fine = _scenario_file(tmp_path, "fine", f"log_interval = 0.001\n[uncertainty]\n"
                          f"signs = {signs}\n")
    assert sim(["--controller", controller, "--scenario", str(fine), "--t-final", str(t1),
                "--out", str(tmp_path / "fine"), "--quiet"]) == 0
    c = _series(tmp_path / "fine")
    inside = (c["t"] > t0 + 1e-9) & (c["t"] <= t1 + 1e-9)
    assert inside.sum() == round((t1 - t0) / 0.001)
    return float(np.mean(c["e_V"][inside] ** 2 + c["e_h"][inside] ** 2))


def test_the_oracle_is_below_a_controller_that_flies_the_window(tmp_path: Path) -> None:
    """rbf-dsc-robust at Delta = 20 %, corner 27, from its own state at the switch: its window
    cost from its own time series is above the oracle's (within DISCRETISATION_TOL)."""
    run = tmp_path / "run"
    t0, t1 = 80.0, 81.0
    assert sim(["--controller", "rbf-dsc-robust", "--scenario", str(_scenario_file(
        tmp_path, "c", f"[uncertainty]\nsigns = {CORNER_27}\n")),
        "--t-final", str(t1), "--out", str(run), "--state-at", str(t0), "--quiet"]) == 0
    controller_cost = controller_window_cost(tmp_path, "rbf-dsc-robust", CORNER_27, t1, t0)
    out = tmp_path / "oracle"
    assert oracle(["--corner", "27", "--window", str(t0), str(t1), "--from", str(run),
                   "--out", str(out), "--quiet"]) == 0
    record = json.loads((out / "oracle.json").read_text())
    assert record["start"] == str(run)
    assert record["cost"] <= controller_cost * (1 + DISCRETISATION_TOL)
    # the oracle starts where the controller was at T0
    with np.load(run / "states.npz") as logged:
        assert _series(out)["V"][0] == logged["x"][0][0]


@pytest.mark.slow
def test_the_recovery_window_of_corner_27(tmp_path: Path) -> None:
    """The README's case: corner 27 at Delta = 20 % over [80, 100] s from the trim, replayed
    through the compiled plant, below rbf-dsc-robust's cost over the same window."""
    out = tmp_path / "oracle"
    assert oracle(["--corner", "27", "--window", "80", "100", "--out", str(out), "--quiet"]) == 0
    assert_replay_holds(out, tmp_path / "replay", 100.0)
    cost = json.loads((out / "oracle.json").read_text())["cost"]
    assert cost <= controller_window_cost(tmp_path, "rbf-dsc-robust", CORNER_27, 100.0, 80.0) * (
        1 + DISCRETISATION_TOL)


def test_an_alpha_limit_below_the_trim_alpha_is_infeasible(tmp_path: Path, capsys) -> None:
    """|alpha| <= 0.03 rad with the trim at alpha = 0.047 rad: alpha moves by about q dt per step
    and q starts at 0, so no input brings alpha under the limit by the first step."""
    out = tmp_path / "oracle"
    out.mkdir()
    for stale in ("timeseries.csv", "timeseries.npz", "inputs.csv"):
        (out / stale).write_text("an earlier answer\n")
    scen = _scenario_file(tmp_path, "tight", "[envelope]\nalpha_max = 0.03\n")
    assert oracle(["--scenario", str(scen), "--window", "80", "80.1", "--out", str(out),
                   "--quiet"]) == 4
    record = json.loads((out / "oracle.json").read_text())
    assert record["status"] == "infeasible"
    assert record["ipopt_status"] == "Infeasible_Problem_Detected"
    assert not {"cost", "rms_V", "rms_h", "max_abs_V", "max_abs_h", "lower_bound"} & set(record)
    assert sorted(p.name for p in out.iterdir()) == ["oracle.json", "scenario.toml"]


@pytest.mark.parametrize("flags, says", [
    (["--window", "190", "210"], "--window"),
    (["--window", "80", "80.5", "--interval", "0.0015"], "--interval"),
    (["--window", "80", "80.5", "--interval", "0.3"], "--interval"),
    (["--corner", "64"], "--corner"),
    (["--window", "80", "80.5", "--weights", "1"], "--weights"),
    (["--signs", "1", "1"], "--signs"),
    (["--corners", "64"], "--corners"),
    (["--corners", "x"], "--corners"),
    (["--corners", "3", "3"], "--corners"),
    (["--corners", "all", "--window", "80", "100"], "--window"),
    (["--corners", "all", "--interval", "0.02"], "--interval"),
    (["--corners", "all", "--workers", "0"], "--workers"),
    (["--corners", "1", "--controller", "pid"], "--controller"),
    (["--corner", "3", "--workers", "2"], "--workers"),
    (["--corner", "3", "--controller", "dsc"], "--controller"),
], ids=["window-outside", "interval-not-steps", "interval-not-dividing", "corner", "weights",
        "signs", "corners-64", "corners-not-a-number", "corners-twice", "corners-window",
        "corners-interval", "corners-workers-0", "corners-controller",
        "workers-without-corners", "controller-without-corners"])
def test_bad_input_is_one_line_and_exit_2(tmp_path: Path, capsys, flags: list[str],
                                          says: str) -> None:
    out = tmp_path / "out"
    assert oracle([*flags, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and says in err and "Traceback" not in err
    assert not out.exists()


def test_from_a_run_without_the_state_at_t0_is_bad_input(tmp_path: Path, capsys) -> None:
    run = tmp_path / "run"
    assert sim(["--t-final", "2", "--state-at", "1", "--out", str(run), "--quiet"]) == 0
    out = tmp_path / "out"
    assert oracle(["--window", "1.5", "2", "--from", str(run), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--from" in err and "t = 1.5 s" in err
    assert oracle(["--window", "1.5", "2", "--from", str(tmp_path), "--out", str(out)]) == 2
    assert "--from" in capsys.readouterr().err
    assert not out.exists()


def test_sim_inputs_off_the_step_grid_is_bad_input(tmp_path: Path, capsys) -> None:
    path = tmp_path / "in.csv"
    path.write_text("t,eta_c,delta_e\n0,0.2,0\n0.0005,0.2,0\n")
    assert sim(["--inputs", str(path), "--t-final", "1", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--inputs" in err


def test_the_compiled_derivatives_are_casadis(monkeypatch: pytest.MonkeyPatch) -> None:
    """The NLP's Jacobian, gradient and Lagrangian Hessian assembled from the compiled interval
    blocks equal CasADi's own derivatives of the same NLP (values by the SX interval)."""
    import dataclasses

    import casadi as ca

    from ahv_codegen.studies.points import corner_signs
    from ahv_codegen.oracle import compiled, problem
    from ahv_codegen.sim.open_loop import drive, trim_start
    from ahv_codegen.sim.simulate import start_trim

    real = problem.local_functions

    def with_sx_values(model, plant, dt, m):
        sx = compiled.local_sx(problem.shooting_function(model, plant, dt, m))[0]
        return dataclasses.replace(real(model, plant, dt, m), local=sx)

    monkeypatch.setattr(problem, "local_functions", with_sx_values)
    s = scenarios.load("paper", {"uncertainty": {"signs": list(corner_signs(27, 6))},
                                 "actuators": {"delta_e_bandwidth": 50.0, "delta_e_rate": 0.5,
                                               "eta_c_rate": 0.5}})
    start = trim_start(s, start_trim(s), 80000)
    nlp = problem.build(s, problem.Window(start, 30, 10, (1.0, 2.0)), drive(s, start, 30))
    z, g, f = nlp.problem["x"], nlp.problem["g"], nlp.problem["f"]
    rng = np.random.default_rng(1)
    z0, lam, lam_f = rng.normal(size=z.shape[0]) * 0.1, rng.normal(size=g.shape[0]), 0.7

    def dense(value) -> np.ndarray:
        return np.array(ca.densify(value))

    J = dense(nlp.options["jac_g"](z0, [])[1])
    J_ref = dense(ca.Function("J", [z], [ca.jacobian(g, z)])(z0))
    np.testing.assert_allclose(J, J_ref, rtol=1e-9, atol=1e-9 * np.abs(J_ref).max())
    grad = dense(nlp.options["grad_f"](z0, [])[1])
    grad_ref = dense(ca.Function("G", [z], [ca.gradient(f, z)])(z0))
    np.testing.assert_allclose(grad, grad_ref, rtol=1e-9, atol=1e-12)
    H = dense(nlp.options["hess_lag"](z0, [], lam_f, lam))
    H_ref = dense(ca.Function("H", [z], [ca.hessian(lam_f * f + ca.dot(ca.DM(lam), g), z)[0]])(z0))
    np.testing.assert_allclose(H, np.triu(H_ref), rtol=1e-9, atol=1e-9 * np.abs(H_ref).max())


@pytest.mark.slow
def test_the_flyable_ceiling_bisects_over_the_corners(monkeypatch: pytest.MonkeyPatch) -> None:
    """margin --oracle's bisection on a 0.1 s recovery window: Delta 0.45 holds in every corner
    (nothing leaves the envelope in 0.1 s: the trim's commands held fly it, replayed); with
    alpha_max below the trim's, Delta 0.45 and then Delta 0 fail at their first corner (the one
    that failed first) and no other is started."""
    from concurrent.futures import ThreadPoolExecutor

    from ahv_codegen.oracle import recovery
    from ahv_codegen.studies import flyable

    monkeypatch.setattr(recovery, "RECOVERY", 0.1)
    base = scenarios.load("paper")
    with ThreadPoolExecutor(1) as pool:
        held = flyable.oracle_ceiling(base, 0.2, (0.0, 0.45), pool, 1, quiet=True)
        tight = scenarios.load("paper", {"envelope": {"alpha_max": 0.03}})
        failed = flyable.oracle_ceiling(tight, 0.2, (0.0, 0.45), pool, 1, quiet=True)
    assert held["delta_ceiling"] == 0.45 and held["upper_bound"] is None
    corners = held["tried"][0]["corners"]
    assert len(corners) == 64 and all(c["status"] == "feasible" for c in corners)
    assert all(c["by"] == "replay of the trim's commands held" for c in corners)
    assert failed["delta_ceiling"] is None and failed["upper_bound"] == 0.0
    statuses = [c["status"] for t in failed["tried"] for c in t["corners"]]
    assert statuses == ["infeasible", "infeasible"]


def test_the_conditions_oracle_column_is_the_oracles_and_the_ratio_the_controllers(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """conditions --oracle on a 0.5 s recovery window: the column's numbers are those of `ahv
    oracle` over the same window, the ratio is the controller's rms over that window (from its
    own time series) over the oracle's; an infeasible window is a word, never a number."""
    import re

    from ahv_codegen.oracle import recovery
    from ahv_codegen.studies import conditions

    monkeypatch.setattr(recovery, "RECOVERY", 0.5)
    condition, controller = "paper (50 m/s and 50 m steps)", "rbf-dsc-robust"
    (s,) = [s for cond, c, s in conditions.jobs("paper", {}, (controller,)) if cond == condition]
    t0 = s["uncertainty"]["t_switch"]
    row = conditions.oracle_condition((condition, s))
    out = tmp_path / "oracle"
    assert oracle(["--window", str(t0), str(t0 + 0.5), "--out", str(out), "--quiet"]) == 0
    direct = json.loads((out / "oracle.json").read_text())
    assert row["status"] == direct["status"] == "optimal"
    for key in ("cost", "rms_V", "rms_h", "max_abs_V", "max_abs_h"):
        assert row[key] == pytest.approx(direct[key], rel=1e-9), key
    assert conditions.oracle_cell(row) == (
        f"peak {direct['max_abs_V']:.2g} m/s, {direct['max_abs_h']:.2g} m; "
        f"RMS {direct['rms_V']:.2g}, {direct['rms_h']:.2g}")

    fine = _scenario_file(tmp_path, "fine", "log_interval = 0.001\n")
    assert sim(["--controller", controller, "--scenario", str(fine), "--t-final", str(t0 + 0.5),
                "--out", str(tmp_path / "fine"), "--quiet"]) == 0
    c = _series(tmp_path / "fine")
    inside = (c["t"] > t0 + 1e-9) & (c["t"] <= t0 + 0.5 + 1e-9)
    expected = [np.sqrt(np.mean(c[f"e_{y}"][inside] ** 2)) / direct[f"rms_{y}"] for y in "Vh"]
    text = conditions.ratio_text(conditions.window_run((condition, controller, s)), row)
    shown = [float(x) for x in re.fullmatch(r"; rms x (\S+), (\S+) the oracle's", text).groups()]
    np.testing.assert_allclose(shown, expected, rtol=5e-3)

    tight = scenarios.load("paper", {"envelope": {"alpha_max": 0.03}})
    infeasible = conditions.oracle_condition((condition, tight))
    assert infeasible["status"] == "infeasible"
    assert not re.search(r"\d", conditions.oracle_cell(infeasible).replace(
        infeasible["ipopt_status"], ""))
    assert conditions.ratio_text(conditions.window_run((condition, controller, s)),
                                 infeasible) == ""


class _SignalInTheSolve(ca.Callback):
    """IPOPT's iteration callback raising signum at the first iteration: a Ctrl-C (or a SIGTERM)
    arriving while IPOPT runs, inside CasADi, deterministically."""

    def __init__(self, signum: int, nx: int, ng: int) -> None:
        ca.Callback.__init__(self)
        self.signum, self.nx, self.ng, self.calls = signum, nx, ng, 0
        self.construct("signal_in_the_solve", {})

    def get_n_in(self) -> int:
        return ca.nlpsol_n_out()

    def get_n_out(self) -> int:
        return 1

    def get_name_in(self, i: int) -> str:
        return ca.nlpsol_out(i)

    def get_name_out(self, i: int) -> str:
        return "ret"

    def get_sparsity_in(self, i: int) -> ca.Sparsity:
        n = {"f": 1, "x": self.nx, "lam_x": self.nx, "g": self.ng, "lam_g": self.ng}
        name = ca.nlpsol_out(i)
        return ca.Sparsity.dense(n[name]) if name in n else ca.Sparsity(0, 0)

    def eval(self, arg: list) -> list:
        self.calls += 1
        if self.calls == 1:
            signal.raise_signal(self.signum)
        return [0]


@pytest.mark.parametrize("signum, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)],
                         ids=["SIGINT", "SIGTERM"])
def test_a_signal_during_the_solve_is_an_interruption_not_a_failed_answer(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys, signum: int, code: int) -> None:
    """CasADi turns what the handler raises inside IPOPT into a status: without the solve's
    own handling the command wrote oracle.json `failed` and exited 1."""
    from ahv_codegen.oracle import solve as solving

    callbacks = []  # alive while IPOPT calls them
    real = solving.ca.nlpsol

    def nlpsol(name: str, plugin: str, problem: dict, options: dict) -> ca.Function:
        callbacks.append(_SignalInTheSolve(signum, problem["x"].numel(), problem["g"].numel()))
        return real(name, plugin, problem, {**options, "iteration_callback": callbacks[-1]})

    monkeypatch.setattr(solving.ca, "nlpsol", nlpsol)
    out = tmp_path / "oracle"
    assert oracle(["--window", "80", "80.1", "--out", str(out), "--quiet"]) == code
    assert callbacks and callbacks[-1].calls >= 1
    assert not out.exists() or not any(out.iterdir())
    err = capsys.readouterr().err
    assert "Traceback" not in err and err.count("\n") <= 1


@pytest.mark.slow
def test_a_flyable_window_is_proved_by_its_replay(tmp_path: Path) -> None:
    """The flyable ceiling's question at Delta = 0.45 (beyond the trim ceiling) in corner 27
    (+--+--): IPOPT's commands, run through `sim --inputs`, keep the compiled plant inside the
    envelope at every step of [80, 100] s; given again as a witness they are the proof, after a
    witness that leaves the envelope (the elevator held at its upper limit) is refused."""
    from ahv_codegen.oracle.feasible import Witness, flyable

    s = scenarios.load("paper", {"uncertainty": {"delta": 0.45, "signs": json.loads(CORNER_27)}})
    record, cmd = flyable(s)
    assert record["status"] == "feasible" and record["by"].startswith("IPOPT, zero cost")
    assert record["replay"] == "the whole window from the start"
    scen = tmp_path / "s.toml"
    scen.write_text(scenarios.dumps(s))
    path = tmp_path / "inputs.csv"
    t = 80.0 + 0.001 * np.arange(len(cmd))
    np.savetxt(path, np.column_stack([t, cmd]), delimiter=",", header="t,eta_c,delta_e",
               comments="", fmt="%.17g")
    assert sim(["--scenario", str(scen), "--inputs", str(path), "--t-final", "100",
                "--out", str(tmp_path / "replay"), "--quiet"]) == 0
    b, env = _series(tmp_path / "replay"), s["envelope"]
    assert len(b["t"]) == 20001 and b["t"][-1] == pytest.approx(100.0)
    assert np.all(np.abs(b["alpha"]) <= env["alpha_max"])
    assert np.all((b["V"] >= env["V"][0]) & (b["V"] <= env["V"][1]))
    assert np.all((b["h"] >= env["h"][0]) & (b["h"] <= env["h"][1]))

    banging = cmd.copy()
    banging[:, 1] = s["limits"]["delta_e"][1]
    record, again = flyable(s, [Witness("full up elevator", banging), Witness("the answer", cmd)])
    assert record == {"status": "feasible", "by": "replay of the answer",
                      "seconds": record["seconds"]}
    assert again is cmd


@pytest.mark.slow
def test_the_relaxed_solve_is_the_full_problems_optimum(tmp_path: Path) -> None:
    """The tracking solve first drops the per-step envelope rows (the nodes keep it); where its
    answer meets every step it must be the full problem's optimum: corner 27 at Delta = 0.2 over
    [80, 82] s, the cost of both within 1e-6."""
    from ahv_codegen.oracle import solve as solving
    from ahv_codegen.oracle.request import request, scenario_with
    from ahv_codegen.sim.open_loop import drive

    req = request(scenario_with("paper", 0.2, [1.0, -1.0, -1.0, 1.0, -1.0, -1.0]),
                  (80.0, 82.0), 0.01, None, None)
    dr = drive(req.scenario, req.window.start, req.window.n_steps)
    relaxed = solving.solve(req.scenario, req.window, dr)
    full = solving._solve(req.scenario, req.window, dr, True, None)
    assert relaxed.status == full.status == "optimal"
    assert relaxed.cost == pytest.approx(full.cost, rel=1e-6)


@pytest.mark.slow
def test_an_open_loop_unstable_corner_is_proved_interval_by_interval(tmp_path: Path) -> None:
    """Corner 1 (+++++-) at Delta = 0.45: the plant is so unstable open-loop that IPOPT's
    commands, replayed from the start (`sim --inputs`), leave the envelope before 100 s; each
    10 ms interval replayed from its shooting node stays inside and meets the next node, and
    nodes moved by 1e-6 rad of alpha are no such proof."""
    from ahv_codegen.oracle.feasible import GAP, flies_per_interval
    from ahv_codegen.oracle.recovery import recovery_window
    from ahv_codegen.oracle.solve import solve
    from ahv_codegen.sim.open_loop import drive
    from ahv_codegen.studies.points import corner_signs

    s = scenarios.load("paper", {"uncertainty": {"delta": 0.45, "signs": list(corner_signs(1, 6))}})
    w = recovery_window(s, (0.0, 0.0))
    sol = solve(s, w, drive(s, w.start, w.n_steps))
    assert sol.ipopt_status == "Solve_Succeeded" and sol.nodes is not None
    scen, path = tmp_path / "s.toml", tmp_path / "inputs.csv"
    scen.write_text(scenarios.dumps(s))
    np.savetxt(path, np.column_stack([80.0 + 0.001 * np.arange(len(sol.cmd)), sol.cmd]),
               delimiter=",", header="t,eta_c,delta_e", comments="", fmt="%.17g")
    assert sim(["--scenario", str(scen), "--inputs", str(path), "--t-final", "100",
                "--out", str(tmp_path / "replay"), "--quiet"]) == 3
    miss, gap = flies_per_interval(s, w, sol.nodes, sol.u, sol.cmd)
    assert miss is None and gap <= GAP
    moved = sol.nodes.copy()
    moved[1000, 3] += 1e-6
    assert flies_per_interval(s, w, moved, sol.u, sol.cmd)[1] > GAP


@pytest.mark.slow
def test_the_bound_is_the_trajectory_ipopt_optimised_where_its_commands_drift(
        tmp_path: Path) -> None:
    """Corner 1 (+++++-) at Delta = 0.2: the plant is open-loop unstable, and IPOPT's commands
    replayed from the start stay in the envelope but drift from its trajectory (0.61 m of rms
    altitude error against its 0.0018 m). The bound is the trajectory it optimised, proved
    interval by interval, and it lies below rbf-dsc-robust's run over the window, which the
    drift's cost did not."""
    from ahv_codegen.oracle.problem import rollout
    from ahv_codegen.oracle.recovery import recovery_window
    from ahv_codegen.oracle.request import DEFAULT_WEIGHTS
    from ahv_codegen.oracle.solve import solve, window_cost
    from ahv_codegen.sim.open_loop import drive, plant_model
    from ahv_codegen.studies.points import corner_signs

    signs = list(corner_signs(1, 6))
    s = scenarios.load("paper", {"uncertainty": {"delta": 0.2, "signs": signs}})
    w = recovery_window(s, DEFAULT_WEIGHTS)
    dr = drive(s, w.start, w.n_steps)
    sol = solve(s, w, dr)
    model = scenarios.model_of(s)
    assert sol.status == "optimal" and "interval from its shooting node" in sol.replay
    np.testing.assert_array_equal(sol.x, sol.shooting)
    assert sol.cost == pytest.approx(window_cost(model, sol.shooting, dr, w), rel=1e-12)
    drifted = rollout(model, plant_model(s), s["dt"], w.start.x, sol.u, dr)
    assert window_cost(model, drifted, dr, w) > 100 * sol.cost
    t0 = s["uncertainty"]["t_switch"]
    controller = controller_window_cost(tmp_path, "rbf-dsc-robust", str(signs), t0 + 20.0, t0)
    assert sol.cost <= controller * (1 + DISCRETISATION_TOL)
