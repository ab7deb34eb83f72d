"""Design != plant: the controller (and the numpy reference's controller) derived from `model`,
the plant integrating `plant`, here the flat-earth AHV's controller flying the curved-earth
AHV. Both take the same inputs and states."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ahv_codegen.cli.sim import main
from ahv_codegen.compiled.params import run_inputs
from ahv_codegen.core import scenario as scenarios
from ahv_codegen.sim.reference_loop import initial_loop_state, run_reference
from ahv_codegen.sim.simulate import simulate

SHORT = {"t_final": 20.0, "uncertainty": {"t_switch": 8.0}}
NETS = ("true_v1", "true_v2", "true_v3", "true_h1", "true_h2", "true_h3", "true_h4")


@pytest.fixture(scope="module")
def flown():
    """The flat-earth controller on its own plant, on the curved plant, and the curved-earth
    controller on its own plant."""
    return {(m, p): simulate(scenarios.load("paper", {**SHORT, "model": m, "plant": p}))
            for m, p in (("ahv", "ahv"), ("ahv", "curved"), ("curved", "curved"))}


def test_the_controller_meets_the_plant_it_was_not_designed_on(flown) -> None:
    """What the nets are to learn (the log's true_* columns: the plant's rates minus the
    controller's nominal model's, along each chain) is zero before the switch when the plant is
    the controller's model, and not zero when the plant is the curved earth's."""
    before = flown["ahv", "ahv"]["t"] < 8.0
    own = np.abs(np.column_stack([flown["ahv", "ahv"][c] for c in NETS]))[before]
    other = np.abs(np.column_stack([flown["ahv", "curved"][c] for c in NETS]))[before]
    assert own.max() < 1e-12  # rounding
    assert other.max() > 1e-6
    # neither the flat loop nor the curved one: the curved plant under the flat controller
    for k in (("ahv", "ahv"), ("curved", "curved")):
        assert not np.allclose(flown[k]["h"], flown["ahv", "curved"]["h"], rtol=0, atol=1e-9)
    assert flown["ahv", "curved"].metrics["status"] == "ok"


def test_compiled_equals_numpy_with_another_plant(flown) -> None:
    compiled = flown["ahv", "curved"]
    s = compiled.scenario
    inputs = run_inputs(s, compiled.trim.state, compiled.trim.input)
    assert inputs.structure.plant == "curved"
    xi0 = initial_loop_state(inputs.x0, inputs.u0, inputs.P, inputs.structure)
    reference = run_reference(xi0, inputs.P, inputs.structure, inputs.n_steps, inputs.k_switch,
                              record_every=inputs.log_every)
    assert reference.failed is None
    err = np.abs(compiled.final_state - reference.states[-1])
    scale = np.maximum(np.abs(reference.states).max(axis=0), 1e-12)
    assert np.max(err / scale) <= 1e-9


def test_a_plant_with_other_states_is_refused_in_one_line(tmp_path: Path, capsys) -> None:
    arm = str(Path(__file__).parent / "models" / "arm2.py")
    out = tmp_path / "out"
    assert main(["--plant", arm, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "plant: plant 'arm2' has the states (q1, q1_dot, q2, q2_dot)" in err[0]
    assert not out.exists() or list(out.iterdir()) == []


MODELS = Path(__file__).parent / "models"
DESIGN, PLANT = str(MODELS / "pendulum_momentum.py"), str(MODELS / "pendulum_rate.py")


@pytest.fixture(scope="module")
def mapped():
    """The pendulum's controller designed in (angle, momentum) on the plant in (angle, rate)."""
    return simulate(scenarios.load("paper", {"model": DESIGN, "plant": PLANT}))


def test_a_state_map_reads_the_design_state_off_the_plant(mapped) -> None:
    """The log's design states are the map's image of the plant's: theta' (the plant's omega)
    equals L / J along the run; logging or reading the plant's omega as L would be off by J."""
    t, theta, L = mapped["t"], mapped["theta"], mapped["L"]
    rate = np.gradient(theta, t)[5:-5]
    assert np.max(np.abs(rate - L[5:-5] / 0.3)) < 1e-2 * np.max(np.abs(rate))
    assert np.abs(mapped["true_a1"]).max() < 1e-12  # theta' = L / J = omega: exact
    assert np.abs(mapped["true_a2"]).max() > 1e-3  # the design is not the plant (mass, friction)
    assert mapped.metrics["status"] == "ok"


def test_compiled_equals_numpy_through_a_state_map(mapped) -> None:
    s = mapped.scenario
    inputs = run_inputs(s, mapped.trim.state, mapped.trim.input)
    xi0 = initial_loop_state(inputs.x0, inputs.u0, inputs.P, inputs.structure, s["model"])
    reference = run_reference(xi0, inputs.P, inputs.structure, inputs.n_steps, inputs.k_switch,
                              record_every=inputs.log_every, model_name=s["model"])
    assert reference.failed is None
    err = np.abs(mapped.final_state - reference.states[-1])
    scale = np.maximum(np.abs(reference.states).max(axis=0), 1e-12)
    assert np.max(err / scale) <= 1e-9


def _refused(argv: list[str], out: Path, capsys) -> str:
    assert main([*argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and (not out.exists() or list(out.iterdir()) == [])
    return err[0]


def test_differing_states_without_a_map_are_refused(tmp_path: Path, capsys) -> None:
    line = _refused(["--model", PLANT, "--plant", DESIGN], tmp_path / "out", capsys)
    assert ("plant 'pendulum_momentum' has the states (theta, L), the controller's model "
            "'pendulum_rate' (theta, omega)") in line and "state_map" in line


def test_a_map_reading_a_state_the_plant_lacks_is_refused(tmp_path: Path, capsys) -> None:
    text = Path(PLANT).read_text().replace('"omega"', '"rate"').replace("x.omega", "x.rate")
    other = tmp_path / "pendulum_rate2.py"
    other.write_text(text.replace('name="pendulum_rate"', 'name="pendulum_rate2"'))
    line = _refused(["--model", DESIGN, "--plant", str(other)], tmp_path / "out", capsys)
    assert ("state_map reads state 'omega', which plant 'pendulum_rate2' does not have (its "
            "states: theta, rate)") in line


def test_the_oracle_refuses_a_plant_in_other_states_in_one_line(tmp_path: Path, capsys) -> None:
    """The oracle steps the plant with its controller's model's outputs, envelope and actuators
    read by state name: a plant in other states (a state_map) is bad input, nothing written."""
    from ahv_codegen.cli.oracle import main as oracle

    scen = tmp_path / "mapped.toml"
    scen.write_text(f'model = "{DESIGN}"\nplant = "{PLANT}"\n')
    out = tmp_path / "out"
    assert oracle(["--scenario", str(scen), "--window", "0", "0.1", "--weights", "1",
                   "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "its states (theta, omega) are not those of" in err[0]
    assert not out.exists()
