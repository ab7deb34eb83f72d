"""The oracle on Parker et al.'s vehicle (scenario parker: the controller's model parker-design,
the plant parker): it solves the plant's problem, not the design model's (its start is the
plant's trim, each of its steps a step of the plant's equations, its replay through the
compiled plant its own trajectory), its bound is below what a feasible input achieves, and
over the whole recovery window, which no open-loop commands can be followed through from the
start (the plant is unstable open-loop), its answer is the shooting trajectory, proved."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from ahv_codegen.cli.oracle import main as oracle
from ahv_codegen.cli.sim import main as sim
from ahv_codegen.compiled.model import load_model
from ahv_codegen.core import scenario as scenarios
from ahv_codegen.core.scenario import model_of
from ahv_codegen.derive.models import load as load_definition
from ahv_codegen.oracle.feasible import trim_held
from ahv_codegen.oracle.request import request
from ahv_codegen.sim.open_loop import drive, replay
from test_oracle import _series  # noqa: E402

#: A short window after the switch: seconds to solve once the interval library is built (its
#: first build, about half a minute of compiler time, is what marks the test slow).
WINDOW = (80.0, 80.4)
STATES = load_definition("parker").state_names


def _rk4(f, x: np.ndarray, u: np.ndarray, p: np.ndarray, dt: float) -> np.ndarray:
    k1 = f(x, u, p)
    k2 = f(x + dt / 2 * k1, u, p)
    k3 = f(x + dt / 2 * k2, u, p)
    k4 = f(x + dt * k3, u, p)
    return x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def step_miss(out: Path, model_name: str, window: tuple[float, float]) -> float:
    """How far (relative to each state's range, at most over the steps) the oracle's trajectory
    in out is from an RK4 step of model_name's compiled equations with its applied inputs and
    p, step by step (this scenario has no unmodeled terms to add)."""
    s = scenarios.load(out / "scenario.toml")
    assert s["unmodeled"]["amplitude"] == [0.0, 0.0, 0.0]
    c = _series(out)
    x = np.column_stack([c[n] for n in STATES])
    u = np.column_stack([c[n] for n in model_of(s).input_names])
    p = drive(s, request(s, window, 0.01, None, None).window.start, len(x) - 1).p
    f = load_model(model_name).dynamics
    nxt = np.array([_rk4(f, x[k], u[k + 1], p[k], s["dt"]) for k in range(len(x) - 1)])
    return float(np.max(np.abs(nxt - x[1:]) / (np.abs(x).max(axis=0) + 1e-12)))


@pytest.fixture(scope="module")
def answer(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("parker") / "oracle"
    assert oracle(["--scenario", "parker", "--window", *map(str, WINDOW), "--out", str(out),
                   "--quiet"]) == 0
    return out


@pytest.mark.slow
def test_the_oracle_steps_the_plant_not_the_design_model(answer: Path) -> None:
    """Its start is the plant's trim (the design model's is another: no elevator lift), and each
    step of its trajectory is an RK4 step of the plant's compiled equations, far from one of
    the design model's."""
    record = json.loads((answer / "oracle.json").read_text())
    assert record["status"] == "optimal" and "replay" not in record
    assert (record["model"], record["plant"]) == ("parker-design", "parker")
    c = _series(answer)
    x0 = np.array([c[n][0] for n in STATES])
    u0 = np.array([c[n][0] for n in model_of(scenarios.load("parker")).input_names])
    assert np.abs(load_model("parker").dynamics(x0, u0)).max() < 1e-9 * np.abs(x0).max()
    assert np.abs(load_model("parker-design").dynamics(x0, u0)).max() > 1e-3
    assert step_miss(answer, "parker", WINDOW) < 1e-12
    assert step_miss(answer, "parker-design", WINDOW) > 1e-9


@pytest.mark.slow
def test_the_bound_is_below_the_trim_held_and_its_replay_is_its_trajectory(
        answer: Path, tmp_path: Path) -> None:
    """The oracle's cost is below that of the plant held at its trim's commands from the same
    start (a feasible input: its replay stays in the envelope), and its own commands replayed
    by sim --inputs through the compiled plant give its states."""
    record = json.loads((answer / "oracle.json").read_text())
    s = scenarios.load(answer / "scenario.toml")
    w = request(s, WINDOW, 0.01, None, None).window
    held = replay(s, w.start, trim_held(s, w).cmd)
    assert held.violation is None and len(held.x) == w.n_steps
    model = model_of(s)
    e = held.x[:, list(model.output_indices)] - held.ref
    held_cost = float(np.mean(e**2 @ np.asarray(w.weights)))
    assert 0 < record["cost"] < held_cost
    replayed = tmp_path / "replay"
    assert sim(["--scenario", str(answer / "scenario.toml"), "--inputs",
                str(answer / "inputs.csv"), "--t-final", str(WINDOW[1]), "--out",
                str(replayed), "--quiet"]) == 0
    a, b = _series(answer), _series(replayed)
    for name in STATES:
        np.testing.assert_allclose(b[name], a[name], rtol=1e-6, atol=1e-9, err_msg=name)


@pytest.mark.slow
def test_the_recovery_window_is_answered_by_its_proved_shooting_trajectory(
        tmp_path: Path) -> None:
    """Over [t_switch, t_switch + 20 s] the oracle's commands replayed from the start leave the
    envelope (IPOPT's continuity residuals grow e-fold in under a second), so its answer is the
    shooting trajectory, said in `replay`: a trajectory of the plant to within the gaps at its
    nodes, every step an RK4 step of the plant's equations to 1e-8."""
    out = tmp_path / "oracle"
    assert oracle(["--scenario", "parker", "--out", str(out), "--quiet"]) == 0
    record = json.loads((out / "oracle.json").read_text())
    assert record["status"] == "optimal" and record["window"] == [80.0, 100.0]
    assert "from its shooting node" in record["replay"]
    assert sim(["--scenario", str(out / "scenario.toml"), "--inputs", str(out / "inputs.csv"),
                "--t-final", "100", "--out", str(tmp_path / "replay"), "--quiet"]) == 3
    assert step_miss(out, "parker", (80.0, 100.0)) < 1e-8
