"""The closed loop as one FMU: validators accept it, only the FMI API is exported, and stepped by
fmpy it reproduces `python -m ahv_codegen.sim` (the compiled rollout) for the same scenario."""

from __future__ import annotations

import subprocess
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("fmpy")
from fmpy import extract, read_model_description  # noqa: E402
from fmpy.fmi2 import FMU2Slave  # noqa: E402
from fmpy.validation import validate_fmu  # noqa: E402
from test_fmu import STATE, _exported, _fmutool_check, curved_built, valid_fmu_of  # noqa: E402

from ahv_codegen.core import scenario  # noqa: E402
from ahv_codegen.core.scenario import model_of  # noqa: E402
from ahv_codegen.cli.fmu import main as fmu_main  # noqa: E402
from ahv_codegen.sim.simulate import simulate  # noqa: E402

pytestmark = pytest.mark.slow  # compiling the whole loop takes a while


@pytest.fixture(scope="module")
def loop_fmu(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("dist")
    assert fmu_main(["--out", str(out), "--fmus", "closed_loop"]) == 0
    return out / "ahv_closed_loop.fmu"


def _stepped(fmu_path: Path, tmp_path: Path, s: dict, n: int,
             start: dict[str, float] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The closed-loop FMU of s's model (parameters at their start values, or start) stepped n
    times by dt with the uncertainty switch at k_switch: states (n + 1 rows) and errors after
    each step."""
    unzipped = extract(str(fmu_path), str(tmp_path))
    md = read_model_description(unzipped)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzipped, modelIdentifier=md.coSimulation.modelIdentifier,
                    instanceName="loop")
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    if start:
        fmu.setReal([vr[k] for k in start], list(start.values()))
    fmu.exitInitializationMode()
    dt, k_switch = s["dt"], round(s["uncertainty"]["t_switch"] / s["dt"])
    model = model_of(s)
    states = [vr[n_] for n_ in model.state_names]
    error_vrs = [vr[f"e_{o.state}"] for o in model.outputs]
    out, errors = [fmu.getReal(states)], []
    for k in range(n):
        fmu.setReal([vr["uncertainty_on"]], [1.0 if k >= k_switch else 0.0])
        fmu.doStep(k * dt, dt)
        out.append(fmu.getReal(states))
        errors.append(fmu.getReal(error_vrs))
    fmu.terminate()
    fmu.freeInstance()
    return np.array(out), np.array(errors)


def test_validators_report_no_problem_and_only_the_api_is_exported(loop_fmu: Path, tmp_path: Path) -> None:
    assert validate_fmu(str(loop_fmu)) == []
    done = _fmutool_check(loop_fmu)
    assert done.returncode == 0 and "ERROR" not in done.stdout + done.stderr, done.stdout + done.stderr
    (binary,) = Path(extract(str(loop_fmu), str(tmp_path))).glob("binaries/*/*")
    listing = subprocess.run(["nm", "-D", "--defined-only", str(binary)], capture_output=True, text=True, check=True)
    names = {line.split()[-1] for line in listing.stdout.splitlines() if line.strip()}
    assert names and all(n.startswith("fmi2") for n in names)


@pytest.mark.parametrize("overrides", [
    {"t_final": 20.0},
    {"t_final": 3.0, "uncertainty": {"t_switch": 1.0}},  # through the switch, driven by the input
])
def test_the_fmu_reproduces_the_compiled_loop(loop_fmu: Path, tmp_path: Path, overrides: dict) -> None:
    s = scenario.load("paper", overrides | {"log_interval": 0.001})
    r = simulate(s)
    logged = np.column_stack([r[c] for c in STATE])
    out, errors = _stepped(loop_fmu, tmp_path, s, len(logged) - 1)
    worst = np.abs(np.array(out) - logged).max(axis=0) / np.abs(logged).max(axis=0)
    assert np.all(worst <= 1e-9), dict(zip(STATE, worst))
    e = np.column_stack([r["e_V"], r["e_h"]])[1:]
    assert np.abs(np.array(errors) - e).max() <= 1e-9 * np.abs(e).max()
    print(f"worst {dict(zip(STATE, worst))}")


def test_a_communication_step_of_several_loop_steps_is_those_steps(loop_fmu: Path) -> None:
    """fmpy's simulate_fmu at 10 ms: each doStep runs ten loop steps, the same as the compiled loop's."""
    from fmpy import simulate_fmu

    s = scenario.load("paper", {"t_final": 5.0, "log_interval": 0.01})
    r = simulate(s)
    res = simulate_fmu(str(loop_fmu), stop_time=5.0, output_interval=0.01, output=list(STATE))
    assert np.allclose(res["time"], r["t"])
    for n in STATE:
        assert np.abs(res[n] - r[n]).max() <= 1e-9 * np.abs(r[n]).max(), n
    with pytest.raises(Exception):  # 1.5 ms is not a whole number of loop steps
        simulate_fmu(str(loop_fmu), stop_time=0.003, output_interval=0.0015, output=["V"])


def _built_and_reproduced(tmp_path: Path, text: str, t_final: float):
    """The closed-loop FMU built for the scenario text, stepped over t_final: (its scenario, the
    compiled run, the FMU's states, the compiled states), the states checked within 1e-9."""
    toml = tmp_path / "scenario.toml"
    toml.write_text(text)
    assert fmu_main(["--out", str(tmp_path / "out"), "--fmus", "closed_loop", "--scenario", str(toml)]) == 0
    s = scenario.load(str(toml), {"t_final": t_final, "log_interval": 0.001})
    r = simulate(s)
    logged = np.column_stack([r[c] for c in STATE])
    out, _ = _stepped(tmp_path / "out" / "ahv_closed_loop.fmu", tmp_path / "x", s, len(logged) - 1)
    worst = np.abs(out - logged).max(axis=0) / np.abs(logged).max(axis=0)
    assert np.all(worst <= 1e-9), dict(zip(STATE, worst))
    return s, r, out, logged


def test_a_scenario_with_a_command_delay_gets_its_loop_generated_and_reproduced(tmp_path: Path, capsys) -> None:
    _, r, out, logged = _built_and_reproduced(tmp_path, "[delay]\ncommand = 0.002\n", 3.0)
    undelayed = simulate(scenario.load("paper", {"t_final": 3.0, "log_interval": 0.001}))
    assert np.abs(undelayed["q"] - r["q"]).max() > 1e3 * np.abs(out[:, 4] - logged[:, 4]).max()


#: Sensor noise the loop flies for 20 s that moves q by about half its range (0.01 of it at 1e-4).
NOISE = "[noise]\nseed = 11\nV = 1e-3\nh = 1e-3\ngamma = 1e-6\nalpha = 1e-6\nq = 1e-6\n"


def test_a_scenario_with_sensor_noise_is_reproduced_with_the_loops_noise_sequence(tmp_path: Path) -> None:
    """The closed-loop FMU built for a noise scenario passes both validators and draws the
    rollout's samples: states to 1e-9 over 20 s; noise_seed set at initialisation gives that seed's run; a fractional seed is an
    error with a logged message."""
    toml = tmp_path / "noisy.toml"
    toml.write_text(NOISE)
    assert fmu_main(["--out", str(tmp_path / "out"), "--fmus", "closed_loop", "--scenario", str(toml)]) == 0
    fmu = tmp_path / "out" / "ahv_closed_loop.fmu"
    assert validate_fmu(str(fmu)) == []
    done = _fmutool_check(fmu)
    assert done.returncode == 0 and "ERROR" not in done.stdout + done.stderr, done.stdout + done.stderr
    for k, seed in enumerate((None, 12)):
        s = scenario.load(str(toml), {"t_final": 20.0, "log_interval": 0.001}
                          | ({"noise": {"seed": seed}} if seed is not None else {}))
        r = simulate(s)
        assert not r.diverged
        logged = np.column_stack([r[c] for c in STATE])
        out, _ = _stepped(fmu, tmp_path / f"x{k}", s, len(logged) - 1,
                          {"noise_seed": float(seed)} if seed is not None else None)
        worst = np.abs(out - logged).max(axis=0) / np.abs(logged).max(axis=0)
        assert np.all(worst <= 1e-9), (seed, dict(zip(STATE, worst)))
        print(f"seed {seed}: worst {dict(zip(STATE, worst))}")
    quiet = simulate(scenario.load("paper", {"t_final": 20.0, "log_interval": 0.001}))
    assert np.abs(quiet["q"] - r["q"]).max() > 1e6 * np.abs(out[:, 4] - logged[:, 4]).max()  # the noise matters
    other = simulate(scenario.load(str(toml), {"t_final": 20.0, "log_interval": 0.001}))
    assert np.abs(other["q"] - r["q"]).max() > 1e6 * np.abs(out[:, 4] - logged[:, 4]).max()  # and so does the seed
    with pytest.raises(Exception):
        _stepped(fmu, tmp_path / "bad", s, 1, {"noise_seed": 1.5})


def test_the_robust_controllers_loop_with_its_estimator_is_reproduced(tmp_path: Path) -> None:
    """rbf-dsc-robust runs in its own structure (the estimate of p, the authority schedule, the
    observer): the closed-loop FMU built for it reproduces the compiled loop over a switch, 2 s
    past it (the two compilations' rounding, 1e-13 of q before the switch, is amplified by the
    weak corner's re-trim with the tuned default: 2e-11 at 6 s, 8e-9 at 10 s, measured)."""
    s, r, out, logged = _built_and_reproduced(
        tmp_path, 'controller = "rbf-dsc-robust"\n[uncertainty]\nt_switch = 4.0\n'
                  "signs = [1.0, -1.0, -1.0, 1.0, -1.0, -1.0]\n"
                  "[robust]\nobserver = [5.0, 0.5, 10.0, 10.0, 20.0, 0.0, 0.0]\n", 6.0)
    paper = simulate(scenario.load("paper", {"t_final": 6.0, "log_interval": 0.001,
                                             "uncertainty": s["uncertainty"]}))
    assert np.abs(paper["h"] - r["h"]).max() > 1e3 * np.abs(out[:, 1] - logged[:, 1]).max()


def test_the_curved_closed_loop_fmu_reproduces_the_compiled_curved_loop(tmp_path: Path) -> None:
    """`--model curved`: the closed-loop FMU is the compiled curved loop (scenario model "curved",
    what `sim --model curved` flies) to 1e-9 over a switch, its errors e_V, e_h too; the flat
    loop from the same condition is another computation."""
    s = scenario.load("paper", {"model": "curved", "t_final": 3.0, "log_interval": 0.001,
                                "uncertainty": {"t_switch": 1.0}})
    r = simulate(s)
    logged = np.column_stack([r[c] for c in STATE])
    out, errors = _stepped(curved_built() / "ahv_curved_closed_loop.fmu", tmp_path, s, len(logged) - 1)
    worst = np.abs(out - logged).max(axis=0) / np.abs(logged).max(axis=0)
    assert np.all(worst <= 1e-9), dict(zip(STATE, worst))
    e = np.column_stack([r["e_V"], r["e_h"]])[1:]
    assert np.abs(errors - e).max() <= 1e-9 * np.abs(e).max()
    print(f"worst {dict(zip(STATE, worst))}")
    flat = simulate(scenario.load("paper", {"t_final": 3.0, "log_interval": 0.001, "uncertainty": {"t_switch": 1.0},
                                            "initial": s["initial"]}))
    assert np.abs(flat["h"] - r["h"]).max() > 1e3 * np.abs(out[:, 1] - logged[:, 1]).max()


#: The two-link arm of the generic-loop tests, a model file with a loop (not builtin).
ARM2 = str(Path(__file__).parent / "models" / "arm2.py")
ARM2_FILES = ["arm2_closed_loop.fmu", "arm2_controller.fmu", "arm2_loop.ssp", "arm2_plant.fmu"]


@pytest.mark.parametrize("name", [n for n in ARM2_FILES if n.endswith(".fmu")])
def test_a_model_file_with_a_loop_exports_every_fmu_valid_with_the_fmi_api_alone(name: str, tmp_path: Path) -> None:
    """`fmu --model arm2.py`: the plant, controller and closed loop and their SSP, like a builtin
    model with a loop; each passes both validators, is named from the model (its prefix, its
    summary) and exports the FMI API only."""
    out = _exported("--model", ARM2)
    assert sorted(p.name for p in out.iterdir()) == ARM2_FILES
    valid_fmu_of(out / name, "two-link arm", tmp_path)


def test_a_model_files_closed_loop_fmu_reproduces_sim_of_that_file(tmp_path: Path) -> None:
    """The arm's closed-loop FMU, stepped by fmpy over 3 s, is `sim --model arm2.py` (the same
    file's base scenario, its loop generated on demand) to 1e-9 of each state's range, the errors
    too; its default experiment is the base scenario's run; the run moves far beyond that
    tolerance (the reference steps)."""
    fmu = _exported("--model", ARM2) / "arm2_closed_loop.fmu"
    s = scenario.load("paper", {"model": ARM2, "t_final": 3.0, "log_interval": 0.001})
    r = simulate(s)
    assert not r.diverged
    model = model_of(s)
    logged = np.column_stack([r[c] for c in model.state_names])
    out, errors = _stepped(fmu, tmp_path, s, len(logged) - 1)
    worst = np.abs(out - logged).max(axis=0) / np.abs(logged).max(axis=0)
    assert np.all(worst <= 1e-9), dict(zip(model.state_names, worst))
    e = np.column_stack([r[f"e_{o.state}"] for o in model.outputs])[1:]
    assert np.abs(errors - e).max() <= 1e-9 * np.abs(e).max()
    assert np.abs(logged - logged[0]).max(axis=0).min() > 1e6 * np.abs(out - logged).max()
    md = read_model_description(str(fmu))
    base = scenario.load("paper", {"model": ARM2})
    assert float(md.defaultExperiment.stopTime) == base["t_final"] != 200.0
    assert float(md.defaultExperiment.stepSize) == base["dt"]
    print(f"worst {dict(zip(model.state_names, worst))}")
