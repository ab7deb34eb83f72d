"""The controller FMU: validators accept it, it exports only the FMI API, and coupled with the
plant FMU (controller stepped first, its commands then held over the plant's step) it is the
compiled closed loop."""

from __future__ import annotations

import subprocess
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("fmpy")
from fmpy import extract, read_model_description  # noqa: E402
from fmpy.fmi1 import FMICallException  # noqa: E402
from fmpy.fmi2 import FMU2Slave  # noqa: E402
from fmpy.validation import validate_fmu  # noqa: E402
from test_fmu import FMI2_ERROR, STATE, Recorder, _fmutool_check, built, curved_built  # noqa: E402

from ahv_codegen.core import scenario  # noqa: E402
from ahv_codegen.derive.loop_layout import Structure, controller_param_layout  # noqa: E402
from ahv_codegen.cli.fmu import main as fmu_main  # noqa: E402
from ahv_codegen.fmu.controller import controller_structure  # noqa: E402
from ahv_codegen.core.paths import GENERATED_DIR  # noqa: E402
from ahv_codegen.sim.trim import trim  # noqa: E402
from ahv_codegen.sim.simulate import simulate  # noqa: E402


@pytest.fixture(scope="module")
def fmus(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    out = built()
    return {name: Path(extract(str(out / f"{name}.fmu"), str(tmp_path_factory.mktemp(name))))
            for name in ("ahv_plant", "ahv_controller")} | {"dir": out}


def _open(unzipped: Path, recorder: Recorder | None = None) -> tuple[FMU2Slave, dict[str, int]]:
    md = read_model_description(str(unzipped))
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=str(unzipped), modelIdentifier=md.coSimulation.modelIdentifier,
                    instanceName=md.modelName)
    fmu.instantiate(callbacks=recorder.callbacks if recorder else None)
    return fmu, {v.name: v.valueReference for v in md.modelVariables}


def test_validators_report_no_problem(fmus: dict[str, Path]) -> None:
    fmu = fmus["dir"] / "ahv_controller.fmu"
    assert validate_fmu(str(fmu)) == []
    done = _fmutool_check(fmu)
    assert done.returncode == 0 and "ERROR" not in done.stdout + done.stderr, done.stdout + done.stderr


def test_the_binary_exports_exactly_the_fmi_api(fmus: dict[str, Path]) -> None:
    def exported(unzipped: Path) -> set[str]:
        (binary,) = (unzipped / "binaries").glob("*/*")
        listing = subprocess.run(["nm", "-D", "--defined-only", str(binary)], capture_output=True, text=True,
                                 check=True).stdout
        return {line.split()[-1] for line in listing.splitlines() if line.strip()}

    assert exported(fmus["ahv_controller"]) == exported(fmus["ahv_plant"])  # the plant's is checked against the header
    assert all(name.startswith("fmi2") for name in exported(fmus["ahv_controller"]))


def test_every_parameter_entry_of_the_layout_is_a_variable(fmus: dict[str, Path]) -> None:
    md = read_model_description(str(fmus["ahv_controller"]))
    params = [v for v in md.modelVariables if v.causality == "parameter"]
    layout = controller_param_layout(Structure(centres=tuple(scenario.load("paper")["rbf"]["centres"])))
    assert len(params) == layout.size
    assert params[layout.offsets["dt"]].name == "dt"
    assert params[layout.offsets["width"]].name == "width[1]"


def test_a_step_that_is_not_one_sample_is_an_error_with_a_logged_message(fmus: dict[str, Path]) -> None:
    rec = Recorder()
    fmu, vr = _open(fmus["ahv_controller"], rec)
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    with pytest.raises(FMICallException) as err:
        fmu.doStep(0.0, 0.002)
    assert err.value.status == FMI2_ERROR
    assert any("dt" in m for m in rec.errors()), rec.messages
    with pytest.raises(FMICallException):
        fmu.setReal([vr["V"]], [float("nan")])
    fmu.freeInstance()


def _coupled(fmus: dict[str, Path], s: dict, n: int) -> dict[str, np.ndarray]:
    """Controller, then plant, each step of 1 ms: commands of sample k held over plant step k.
    The reference filter is the loop's (docs/closed-loop.md step 9), by RK4 here."""
    plant, pv = _open(fmus["ahv_plant"])
    ctrl, cv = _open(fmus["ahv_controller"])
    for fmu in (plant, ctrl):
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
    plant.exitInitializationMode()
    states = [pv[n_] for n_ in STATE]
    x = np.array(plant.getReal(states))
    ref_names = ["V_d", "V_d_dot", "h_d", "h_d_dot"]
    ref = np.array([x[0], 0.0, x[1], 0.0])
    ctrl.setReal([cv[n_] for n_ in STATE] + [cv[r] for r in ref_names], [*x, *ref])
    ctrl.exitInitializationMode()
    a1, a0 = s["reference"]["a1"], s["reference"]["a0"]
    cmd = np.array([x[0] + s["reference"]["dV"], x[1] + s["reference"]["dh"]])
    dt = s["dt"]

    def ref_dot(r: np.ndarray) -> np.ndarray:
        return np.array([r[1], a0 * (cmd[0] - r[0]) - a1 * r[1], r[3], a0 * (cmd[1] - r[2]) - a1 * r[3]])

    xs, us = [x], []
    x_in, r_in = [cv[n_] for n_ in STATE], [cv[r] for r in ref_names]
    u_out, u_in = [cv["eta_c"], cv["delta_e"]], [pv["eta_c"], pv["delta_e"]]
    for k in range(n):
        ctrl.setReal(x_in + r_in, [*map(float, x), *map(float, ref)])
        ctrl.doStep(k * dt, dt)
        u = ctrl.getReal(u_out)
        plant.setReal(u_in, u)
        plant.doStep(k * dt, dt)
        x = np.array(plant.getReal(states))
        k1 = ref_dot(ref)
        k2 = ref_dot(ref + dt / 2 * k1)
        k3 = ref_dot(ref + dt / 2 * k2)
        k4 = ref_dot(ref + dt * k3)
        ref = ref + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        xs.append(x)
        us.append(u)
    for fmu in (plant, ctrl):
        fmu.terminate()
        fmu.freeInstance()
    return {"x": np.array(xs), "u": np.array(us)}


@pytest.mark.parametrize("t_final", [3.0, pytest.param(20.0, marks=pytest.mark.slow)])
def test_plant_and_controller_fmus_coupled_are_the_compiled_closed_loop(fmus: dict[str, Path], t_final: float) -> None:
    s = scenario.load("paper", {"t_final": t_final, "log_interval": 0.001})
    r = simulate(s)
    logged = np.column_stack([r[c] for c in STATE])
    commands = np.column_stack([r["eta_c"], r["delta_e"]])[:-1]
    n = len(logged) - 1
    got = _coupled(fmus, s, n)
    worst_x = np.abs(got["x"] - logged).max(axis=0) / np.abs(logged).max(axis=0)
    span = np.ptp(commands, axis=0)
    worst_u = np.abs(got["u"] - commands).max(axis=0) / span
    assert np.all(worst_x <= 1e-9), dict(zip(STATE, worst_x))
    assert np.all(worst_u <= 1e-9), worst_u
    assert np.ptp(logged[:, 0]) > 0.5  # the velocity step is under way: the loop is doing something
    print(f"worst states {dict(zip(STATE, worst_x))}, commands {worst_u}")


def test_the_curved_plant_and_controller_fmus_coupled_are_the_compiled_curved_loop(tmp_path: Path) -> None:
    """`--model curved`: its plant and controller FMUs, coupled like the default model's, are the
    compiled curved loop (3 s, states to 1e-9); the default model's plant under the curved
    controller is not."""
    s = scenario.load("paper", {"model": "curved", "t_final": 3.0, "log_interval": 0.001})
    r = simulate(s)
    logged = np.column_stack([r[c] for c in STATE])
    curved = {name: Path(extract(str(curved_built() / f"{name}.fmu"), str(tmp_path / name)))
              for name in ("ahv_curved_plant", "ahv_curved_controller")}
    got = _coupled({"ahv_plant": curved["ahv_curved_plant"], "ahv_controller": curved["ahv_curved_controller"]},
                   s, len(logged) - 1)
    worst = np.abs(got["x"] - logged).max(axis=0) / np.abs(logged).max(axis=0)
    assert np.all(worst <= 1e-9), dict(zip(STATE, worst))
    print(f"worst {dict(zip(STATE, worst))}")
    flat_plant = Path(extract(str(built() / "ahv_plant.fmu"), str(tmp_path / "flat")))
    mixed = _coupled({"ahv_plant": flat_plant, "ahv_controller": curved["ahv_curved_controller"]}, s, len(logged) - 1)
    assert np.abs(mixed["x"] - logged).max() > 1e3 * np.abs(got["x"] - logged).max()


def test_parameters_start_from_the_scenario(tmp_path: Path) -> None:
    toml = tmp_path / "gains.toml"
    toml.write_text("[gains]\nc_v = [4.0, 5.0, 6.0]\n\n[rbf]\nwidth = [0.5, 0.7, 0.7, 0.5, 0.7, 0.7, 0.9]\n")
    s = scenario.load(str(toml))
    point = trim(s["initial"]["V"], s["initial"]["h"])
    header = (GENERATED_DIR / "ahv_controller.h").read_text()
    table = controller_structure(s, Structure(centres=tuple(s["rbf"]["centres"])), header,
                                 point.state, point.input).table
    start = {v.name: v.start for v in table.variables}
    assert [start[f"c_v[{i}]"] for i in (1, 2, 3)] == [4.0, 5.0, 6.0]
    assert start["width[7]"] == 0.9 and start["dt"] == s["dt"]


@pytest.mark.parametrize("content", ["[gains]\nc_v = [4.0]\n", "[gains]\nno_such_gain = 1\n", None])
def test_a_bad_scenario_is_one_line_exit_2_and_writes_nothing(tmp_path: Path, capsys, content: str | None) -> None:
    toml = tmp_path / "bad.toml"
    if content is not None:
        toml.write_text(content)
    out = tmp_path / "out"
    assert fmu_main(["--out", str(out), "--scenario", str(toml)]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "--scenario" in err, err
    assert not out.exists()


@pytest.mark.slow
def test_a_controller_rebuilt_from_its_sources_gives_the_same_loop(fmus: dict[str, Path], tmp_path: Path) -> None:
    import shutil

    from fmpy.build import build_platform_binary

    rebuilt = Path(extract(str(fmus["dir"] / "ahv_controller.fmu"), str(tmp_path / "rebuilt")))
    shutil.rmtree(rebuilt / "binaries")
    build_platform_binary(str(rebuilt))
    s = scenario.load("paper", {"t_final": 2.0})
    ours = _coupled(fmus, s, 2000)
    theirs = _coupled(fmus | {"ahv_controller": rebuilt}, s, 2000)
    scale = np.abs(ours["x"]).max(axis=0)
    assert np.all(np.abs(theirs["x"] - ours["x"]).max(axis=0) <= 1e-12 * scale)
    assert np.abs(theirs["u"] - ours["u"]).max() <= 1e-12


@pytest.mark.slow
def test_a_scenario_with_other_centres_gets_its_controller_generated_and_it_is_the_loop(
        fmus: dict[str, Path], tmp_path: Path) -> None:
    toml = tmp_path / "centres.toml"
    toml.write_text("[rbf]\ncentres = [6, 16, 16, 6, 16, 16, 16]\n")
    assert fmu_main(["--out", str(tmp_path / "out"), "--fmus", "controller", "--scenario", str(toml)]) == 0
    controller = Path(extract(str(tmp_path / "out" / "ahv_controller.fmu"), str(tmp_path / "c")))
    md = read_model_description(str(controller))
    names = {v.name for v in md.modelVariables}
    assert "axes_v1[6]" in names and "axes_v1[7]" not in names  # 6 centres on the grid of net v1
    s = scenario.load(str(toml), {"t_final": 2.0, "log_interval": 0.001})
    r = simulate(s)
    logged = np.column_stack([r[c] for c in STATE])
    got = _coupled(fmus | {"ahv_controller": controller}, s, len(logged) - 1)
    worst = np.abs(got["x"] - logged).max(axis=0) / np.abs(logged).max(axis=0)
    assert np.all(worst <= 1e-9), dict(zip(STATE, worst))


def test_under_fmpys_simulate_ssp_the_controller_refuses_the_zeroed_connectors(fmus: dict[str, Path], capsys) -> None:
    """fmpy (0.3) simulate_ssp sets every connector to 0 before the first step and reads no start
    values from the SSD (it has no ParameterBindings support; connections are applied after all
    components have stepped), so the controller's first sample measures V = h = 0: it discards
    that sample with a message (a non-finite law) instead of passing non-finite commands to the
    plant, and fmpy stops. libcosim runs the same SSP (tests/test_fmu_cosim.py)."""
    from fmpy.ssp.simulation import simulate_ssp

    with pytest.raises(FMICallException) as err:
        simulate_ssp(str(fmus["dir"] / "ahv_loop.ssp"), stop_time=0.005, step_size=0.001)
    assert "fmi2DoStep" in str(err.value) and "discard" in str(err.value)
    printed = capsys.readouterr().out
    assert "[DISCARD]" in printed and "non-finite in the sample at t = 0 s" in printed, printed
