"""The plant FMU: FMI tools validate it, it exports only the FMI API, it refuses bad use through
the logger, and driven by the compiled closed loop's logged commands it reproduces its states."""

from __future__ import annotations

import ast
import atexit
import functools
import os
import re
import shutil
import subprocess
import sys
import tempfile
import zipfile
from ctypes import c_double
from pathlib import Path

import numpy as np
import pytest

fmpy = pytest.importorskip("fmpy")
from fmpy import extract, read_model_description  # noqa: E402
from fmpy.fmi1 import FMICallException  # noqa: E402
from fmpy.fmi2 import (FMU2Model, FMU2Slave, defaultCallbacks, fmi2CallbackFunctions,  # noqa: E402
                       fmi2CallbackLoggerTYPE)
from fmpy.validation import validate_fmu  # noqa: E402

from ahv_codegen.core import scenario  # noqa: E402
from ahv_codegen.derive.loop_layout import run_layout, summary_fields  # noqa: E402
from ahv_codegen.derive.models import load as load_definition  # noqa: E402
from ahv_codegen.cli.fmu import main as fmu_main  # noqa: E402
from ahv_codegen.compiled.loop_library import load_loop  # noqa: E402
from ahv_codegen.compiled.model import load_model  # noqa: E402
from ahv_codegen.compiled.params import run_inputs  # noqa: E402
from ahv_codegen.core.scenario import model_of  # noqa: E402
from ahv_codegen.sim.simulate import simulate, start_trim  # noqa: E402
from ahv_codegen.sim.trim import TrimPoint, trim  # noqa: E402

STATE = ("V", "h", "gamma", "alpha", "q", "eta", "eta_dot")
FMI2_ERROR, FMI2_DISCARD = 3, 2
BIN = Path(sys.executable).parent


@functools.lru_cache(maxsize=8)
def _exported(*argv: str) -> Path:
    """`python -m ahv_codegen.fmu --out DIR *argv` once per test session and argv."""
    out = Path(tempfile.mkdtemp(prefix="ahv-fmu-test-"))
    atexit.register(shutil.rmtree, out, True)
    assert fmu_main(["--out", str(out), *argv]) == 0
    return out


def built(*fmus: str, model: str | None = None) -> Path:
    """`python -m ahv_codegen.fmu --out DIR --fmus ... [--model model]` once per test session,
    set of FMUs and model (default plant and controller, which also gives the SSP;
    test_fmu_controller and test_fmu_cosim use it too). The plant's tests build the plant alone,
    so they run while a change to the controller's layout is half-way (when the controller build
    is refused)."""
    chosen = ("--model", model) if model else ()
    return _exported("--fmus", *(fmus or ("plant", "controller")), *chosen)


@pytest.fixture(scope="module")
def plant() -> Path:
    return built("plant") / "ahv_plant.fmu"


@pytest.fixture(scope="module")
def unzipped(plant: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return Path(extract(str(plant), str(tmp_path_factory.mktemp("unzipped"))))


def applied_commands(s: dict) -> tuple[np.ndarray, np.ndarray]:
    """(states, commands) of the compiled closed loop of the scenario's model run one step per
    rollout call: row k of the
    states at t_k, row k of the commands the plant received over step k (the summary's last
    eta_c, delta_e after the call, from the step's own metrics). The logged eta_c, delta_e come
    from the log function, which computes the law again in other code: they differ from these
    by rounding (up to 2e-13 relative) at about 40 % of the steps, which the open-loop plant's
    unstable altitude mode amplifies (gamma 7e-9 of its range over 20 s)."""
    point, model = start_trim(s), model_of(s)
    fields = summary_fields(model)
    inputs = run_inputs(s, point.state, point.input)
    loop = load_loop(inputs.structure, s["model"])
    f = loop.rollout
    buffer, trigger = f.buffer()
    xi = np.array(loop.init(inputs.x0, inputs.u0, inputs.P), dtype=float).ravel()
    P, run = np.array(inputs.P, dtype=float), np.array(inputs.run, dtype=float)
    acc = np.zeros(len(fields))
    log, xi_out, acc_out = np.zeros(f.size1_out(0) * f.size2_out(0)), np.zeros_like(xi), np.zeros_like(acc)
    for i, array in enumerate((xi, P, run, acc)):
        buffer.set_arg(i, memoryview(array))
    for i, array in enumerate((log, xi_out, acc_out)):
        buffer.set_res(i, memoryview(array))
    n = inputs.n_steps
    n_x, layout = model.n_states, run_layout(model)
    x, u = np.zeros((n + 1, n_x)), np.zeros((n, model.n_inputs))
    x[0] = xi[:n_x]
    last = [fields.index(f"last_{name}") for name in model.input_names]
    for k in range(n):
        run[layout.slice("k_start")], run[layout.slice("k_end")] = k, k + 1
        trigger()
        assert acc_out[fields.index("status")] == 0
        xi[:], acc[:] = xi_out, acc_out
        x[k + 1], u[k] = xi[:n_x], acc[last]
    return x, u


@pytest.fixture(scope="module")
def loop20() -> dict[str, np.ndarray]:
    """The compiled closed loop over 20 s, every step logged (row k: state at t_k, commands over
    step k), and the commands the plant received (see applied_commands)."""
    s = scenario.load("paper", {"t_final": 20.0, "log_interval": 0.001})
    r = simulate(s)
    assert not r.diverged
    x = np.column_stack([r[c] for c in STATE])
    stepped, applied = applied_commands(s)
    assert np.array_equal(stepped, x)  # a run in one-step calls is the run
    return {"x": x, "u": np.column_stack([r["eta_c"], r["delta_e"]]), "u_applied": applied,
            "t": np.asarray(r["t"])}


class Recorder:
    """fmi2 callbacks whose logger keeps every (status, category, message)."""

    def __init__(self) -> None:
        self.messages: list[tuple[int, str, str]] = []
        self._logger = fmi2CallbackLoggerTYPE(
            lambda env, name, status, category, message: self.messages.append(
                (status, category.decode(), message.decode())))
        self.callbacks = fmi2CallbackFunctions()
        self.callbacks.logger = self._logger
        self.callbacks.allocateMemory = defaultCallbacks.allocateMemory
        self.callbacks.freeMemory = defaultCallbacks.freeMemory

    def errors(self) -> list[str]:
        return [m for status, _, m in self.messages if status >= FMI2_DISCARD]


def _vr(unzipped: Path) -> dict[str, int]:
    return {v.name: v.valueReference for v in read_model_description(str(unzipped)).modelVariables}


def _slave(unzipped: Path, recorder: Recorder | None = None, guid: str | None = None,
           kind: type = FMU2Slave):
    md = read_model_description(str(unzipped))
    fmu = kind(guid=guid or md.guid, unzipDirectory=str(unzipped),
               modelIdentifier=md.coSimulation.modelIdentifier, instanceName="plant")
    fmu.instantiate(callbacks=recorder.callbacks if recorder else None)
    return fmu


def _initialised(unzipped: Path, x0: np.ndarray, recorder: Recorder | None = None, kind: type = FMU2Slave):
    vr = _vr(unzipped)
    fmu = _slave(unzipped, recorder, kind=kind)
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.setReal([vr[f"{n}_0"] for n in STATE], [float(v) for v in x0])
    fmu.exitInitializationMode()
    return fmu


def _replay(unzipped: Path, x: np.ndarray, u: np.ndarray, k0: int, k1: int, dt: float) -> np.ndarray:
    """The CS FMU from the logged state at step k0, driven by the logged commands to step k1."""
    vr = _vr(unzipped)
    fmu = _initialised(unzipped, x[k0])
    states, inputs = [vr[n] for n in STATE], [vr["eta_c"], vr["delta_e"]]
    out = [x[k0]]
    for k in range(k0, k1):
        fmu.setReal(inputs, [float(v) for v in u[k]])
        fmu.doStep(k * dt, dt)
        out.append(fmu.getReal(states))
    fmu.terminate()
    fmu.freeInstance()
    return np.array(out)


# ---- validators ---------------------------------------------------------------------------


def test_fmpy_validate_reports_no_problem(plant: Path) -> None:
    assert validate_fmu(str(plant)) == []


def _fmutool_check(fmu: Path) -> subprocess.CompletedProcess:
    tool = shutil.which("fmutool", path=str(BIN)) or shutil.which("fmutool")
    assert tool, "fmutool (fmu-manipulation-toolbox) is not installed"
    return subprocess.run([tool, "-input", str(fmu), "-check"], capture_output=True, text=True)


def test_fmutool_check_reports_no_problem(plant: Path) -> None:
    done = _fmutool_check(plant)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "ERROR" not in done.stdout + done.stderr


def _corrupted(plant: Path, tmp_path: Path, change) -> Path:
    target = tmp_path / "corrupted.fmu"
    with zipfile.ZipFile(plant) as src, zipfile.ZipFile(target, "w") as dst:
        for item in src.infolist():
            data = src.read(item)
            if item.filename == "modelDescription.xml":
                text = data.decode()
                changed = change(text)
                assert changed != text, "the corruption did not apply"
                data = changed.encode()
            dst.writestr(item, data)
    return target


CORRUPTIONS = {
    # an input without its start value
    "missing start": lambda t: re.sub(r'(name="eta_c".*?<Real[^>]*?) start="[^"]*"', r"\1", t, count=1, flags=re.S),
    # an output declared a parameter (continuous parameters do not exist; Outputs then lists a non-output)
    "wrong causality": lambda t: re.sub(r'(name="f_v"[^>]*?)causality="output"', r'\1causality="parameter"', t),
}


@pytest.mark.parametrize("corruption", sorted(CORRUPTIONS))
def test_a_corrupted_model_description_fails_both_validators(plant: Path, tmp_path: Path, corruption: str) -> None:
    bad = _corrupted(plant, tmp_path, CORRUPTIONS[corruption])
    assert validate_fmu(str(bad)), "fmpy validate accepted a corrupted modelDescription.xml"
    done = _fmutool_check(bad)
    assert done.returncode != 0 and "ERROR" in done.stdout + done.stderr


# ---- the binary ---------------------------------------------------------------------------


def fmi2_api(unzipped: Path) -> set[str]:
    """Every function fmi2Functions.h in an FMU's sources/ declares."""
    header = (unzipped / "sources" / "fmi2Functions.h").read_text()
    api = set(re.findall(r"FMI2_Export\s+\w+TYPE\s+(\w+);", header))
    assert len(api) > 40  # common, Model Exchange and Co-Simulation functions
    return api


def exported(binary: Path) -> set[str]:
    """The symbols a shared library defines and exports (`nm -D --defined-only`)."""
    listing = subprocess.run(["nm", "-D", "--defined-only", str(binary)], capture_output=True, text=True, check=True)
    return {line.split()[-1] for line in listing.stdout.splitlines()
            if line.split() and line.split()[-2] in "TtDdBbRrWwVvi"}


def test_the_binary_exports_exactly_the_fmi_api(unzipped: Path) -> None:
    (binary,) = (unzipped / "binaries").glob("*/ahv_plant.*")
    assert exported(binary) == fmi2_api(unzipped)


# ---- bad use ------------------------------------------------------------------------------


def test_a_wrong_guid_is_refused_with_a_logged_message(unzipped: Path) -> None:
    rec = Recorder()
    with pytest.raises(Exception, match="instantiate"):
        _slave(unzipped, rec, guid="{00000000-1111-2222-3333-444444444444}")
    assert any("GUID" in m and "00000000-1111" in m for m in rec.errors()), rec.messages


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf")])
def test_a_non_finite_input_is_an_error_with_a_logged_message(unzipped: Path, bad: float) -> None:
    rec, vr = Recorder(), _vr(unzipped)
    fmu = _initialised(unzipped, np.array([4590.288, 33528.0, 0, 0.04, 0, 0.2, 0]), rec)
    before = fmu.getReal([vr["delta_e"]])
    with pytest.raises(FMICallException) as err:
        fmu.setReal([vr["delta_e"]], [bad])
    assert err.value.status == FMI2_ERROR
    assert any("delta_e" in m and "not finite" in m for m in rec.errors()), rec.messages
    assert fmu.getReal([vr["delta_e"]]) == before  # the value was not taken
    fmu.freeInstance()


@pytest.mark.parametrize("name, value", [("d_m", 0.9), ("d_rho", -1.5), ("rk4_max_step", 0.0)])
def test_an_out_of_range_parameter_is_an_error_with_a_logged_message(unzipped: Path, name: str, value: float) -> None:
    rec, vr = Recorder(), _vr(unzipped)
    fmu = _slave(unzipped, rec)
    with pytest.raises(FMICallException) as err:
        fmu.setReal([vr[name]], [value])
    assert err.value.status == FMI2_ERROR
    assert any(name in m for m in rec.errors()), rec.messages
    fmu.freeInstance()


def test_a_non_finite_state_in_do_step_is_discard_and_keeps_the_last_state(unzipped: Path) -> None:
    rec, vr = Recorder(), _vr(unzipped)
    fmu = _initialised(unzipped, np.array([4590.288, 33528.0, 0, 0.04, 0, 0.2, 0]), rec)
    states = [vr[n] for n in STATE]
    fmu.doStep(0.0, 0.001)
    before = fmu.getReal(states)
    fmu.setReal([vr["eta_c"]], [1e300])  # finite, but the engine's eta'' = wn^2 eta_c overflows
    with pytest.raises(FMICallException) as err:
        fmu.doStep(0.001, 0.001)
    assert err.value.status == FMI2_DISCARD
    assert any("non-finite" in m for m in rec.errors()), rec.messages
    assert fmu.getReal(states) == before
    fmu.freeInstance()


def test_a_step_a_few_ulp_off_one_substep_is_one_rk4_step_of_exactly_the_substep(unzipped: Path) -> None:
    """Masters that count time in nanoseconds pass 1.002 - 1.001 s for a 1 ms step: the same
    RK4 step as 0.001 s exactly (a second substep, or a substep a few ulp long, would not be)."""
    vr = _vr(unzipped)
    x0 = np.array([4590.288, 33528.0, 0.001, 0.04, 0.002, 0.2, 0.1])
    step = 1.002 - 1.001
    assert step != 0.001
    results = []
    for h in (0.001, step, 0.0005):
        fmu = _initialised(unzipped, x0)
        fmu.setReal([vr["eta_c"], vr["delta_e"]], [0.5, 0.1])
        fmu.doStep(1.001, h)
        if h == 0.0005:
            fmu.doStep(1.0015, h)
        results.append(fmu.getReal([vr[n] for n in STATE]))
        fmu.freeInstance()
    assert results[0] == results[1]
    assert results[0] != results[2]  # two half steps differ: the probe is sensitive to the substeps


def test_a_fixed_parameter_cannot_change_after_initialisation(unzipped: Path) -> None:
    rec, vr = Recorder(), _vr(unzipped)
    fmu = _initialised(unzipped, np.array([4590.288, 33528.0, 0, 0.04, 0, 0.2, 0]), rec)
    with pytest.raises(FMICallException):
        fmu.setReal([vr["V_0"]], [4000.0])
    assert any("V_0" in m and "fixed" in m for m in rec.errors()), rec.messages
    fmu.freeInstance()


# ---- the model structure is the model's --------------------------------------------------


def test_declared_dependencies_contain_every_dependency_a_perturbation_shows(unzipped: Path, loop20) -> None:
    """Perturb each state and input of the ME FMU: whatever derivative or output moves must be
    declared as depending on it (the declared structure is from the exact Jacobian sparsity)."""
    md = read_model_description(str(unzipped))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    declared = {(u.variable.valueReference, d.valueReference) for u in md.outputs + md.derivatives
                for d in (u.dependencies or [])}
    unknowns = [u.variable.valueReference for u in md.outputs + md.derivatives]
    x, u = loop20["x"][5000], loop20["u"][5000]
    fmu = _initialised(unzipped, x, kind=FMU2Model)
    fmu.enterContinuousTimeMode()
    inputs = [vr["eta_c"], vr["delta_e"]]

    def evaluate(xs: np.ndarray, us: np.ndarray) -> np.ndarray:
        fmu.setContinuousStates((c_double * len(xs))(*map(float, xs)), len(xs))
        fmu.setReal(inputs, [float(v) for v in us])
        return np.array(fmu.getReal(unknowns))

    base = evaluate(x, u)
    moved = 0
    knowns = [(vr[n], i, None) for i, n in enumerate(STATE)] + [(vr[n], None, j) for j, n in enumerate(("eta_c", "delta_e"))]
    for known, i, j in knowns:
        xs, us = x.copy(), u.copy()
        if i is not None:
            xs[i] += 1e-6 * max(1.0, abs(xs[i]))
        else:
            us[j] += 1e-6
        changed = np.flatnonzero(evaluate(xs, us) != base)
        moved += len(changed)
        for c in changed:
            assert (unknowns[c], known) in declared, f"{md.modelVariables[unknowns[c]].name} moves with {known}"
    assert moved > 2 * len(knowns)  # the probe did move things
    fmu.freeInstance()


# ---- reproduces the compiled closed loop -------------------------------------------------


def test_the_log_holds_the_commands_the_plant_received(loop20) -> None:
    """Row k's eta_c, delta_e are what the plant received over step k (the rollout writes the
    step's values into the row), bit for bit the last commands of one-step rollout calls."""
    assert np.array_equal(loop20["u"][:-1], loop20["u_applied"])


def test_cs_driven_by_the_logged_commands_reproduces_the_closed_loop(unzipped: Path, loop20) -> None:
    """Each 1 ms doStep is the loop's plant step (one RK4 step, inputs held): driven over 20 s in
    one window by the commands of the compiled loop's log, every state agrees to 1e-9 of its
    range (the open-loop plant's unstable altitude mode amplifies rounding by about e^(0.64 t);
    the two RK4 implementations, compiled separately, have parted by up to 3e-11 in gamma and
    agree bit for bit with other builds)."""
    x, dt = loop20["x"], 0.001
    n = len(x) - 1
    scale = np.abs(x).max(axis=0)
    replay = _replay(unzipped, x, loop20["u"], 0, n, dt)
    worst = np.abs(replay - x).max(axis=0) / scale
    assert np.all(worst <= 1e-9), dict(zip(STATE, worst))


# ---- the command -------------------------------------------------------------------------


def _cli(args: list[str], capsys: pytest.CaptureFixture) -> tuple[int, str]:
    """The command in-process: (exit code, stderr)."""
    try:
        code = fmu_main(args)
    except SystemExit as e:  # argparse's own errors
        code = e.code
    return code, capsys.readouterr().err


@pytest.mark.parametrize("args, names", [
    (["--model", "flat-earth"], "--model"),
    (["--fmi", "4"], "--fmi"),
    (["--colour", "red"], "--colour"),
    (["--fmus"], "--fmus"),
    (["--fmus", "everything"], "--fmus"),
    ([], "--out"),
])
def test_bad_arguments_are_one_line_exit_2_and_write_nothing(tmp_path: Path, capsys, args: list[str], names: str) -> None:
    out = tmp_path / "out"
    code, err = _cli((["--out", str(out)] if names != "--out" else []) + args, capsys)
    assert code == 2
    assert len(err.strip().splitlines()) == 1 and names in err, err
    assert "Traceback" not in err
    assert not out.exists()


def test_an_out_one_cannot_look_at_is_one_line_exit_2(tmp_path: Path, capsys) -> None:
    out = tmp_path / ("x" * 300)  # longer than a file name may be
    code, err = _cli(["--out", str(out)], capsys)
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    assert "--out: cannot use" in err and "Traceback" not in err


def test_a_scenario_without_a_trim_is_one_line_exit_2_naming_the_trim(tmp_path: Path, capsys) -> None:
    """The trim's own message, not another option's label: the scenario is what is wrong."""
    high = tmp_path / "high.toml"
    high.write_text('name = "high"\n[initial]\nV = 3600.0\nh = 45000.0\n')
    out = tmp_path / "out"
    code, err = _cli(["--out", str(out), "--scenario", str(high), "--fmus", "controller"], capsys)
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    assert "no trim at V = 3600 m/s" in err and "--fmi" not in err
    assert not out.exists()


def test_an_out_that_is_a_file_is_refused(tmp_path: Path, capsys) -> None:
    target = tmp_path / "file"
    target.write_text("keep")
    code, err = _cli(["--out", str(target)], capsys)
    assert code == 2 and "--out" in err and len(err.strip().splitlines()) == 1
    assert target.read_text() == "keep"


@pytest.mark.slow
def test_the_build_is_deterministic_and_the_guid_is_the_content_hash(plant: Path, tmp_path: Path) -> None:
    assert fmu_main(["--out", str(tmp_path), "--fmus", "plant", "controller"]) == 0
    assert (tmp_path / "ahv_plant.fmu").read_bytes() == plant.read_bytes()
    assert (tmp_path / "ahv_loop.ssp").read_bytes() == (built() / "ahv_loop.ssp").read_bytes()
    with zipfile.ZipFile(plant) as zf:
        names = zf.namelist()
        text = zf.read("modelDescription.xml").decode()
        source = zf.read("sources/ahv_plant_fmu.c").decode()
    guid = read_model_description(str(plant)).guid
    assert f'#define GUID "{guid}"' in source
    assert not re.search(r"20\d\d-\d\d-\d\d", text + source)  # no timestamps
    assert "binaries/linux64/ahv_plant.so" in names or any(n.startswith("binaries/") for n in names)


# ---- slow --------------------------------------------------------------------------------


def _held_input_signal(t: np.ndarray, u: np.ndarray) -> np.ndarray:
    """fmpy's input table for commands held over each step (a step at every t_k)."""
    tt = np.repeat(t, 2)[1:-1]
    sig = np.zeros(len(tt), dtype=[("time", float), ("eta_c", float), ("delta_e", float)])
    sig["time"], sig["eta_c"], sig["delta_e"] = tt, np.repeat(u[:-1, 0], 2), np.repeat(u[:-1, 1], 2)
    return sig


def _me_window(unzipped: Path, loop: dict, k0: int, k1: int, rtol: float) -> np.ndarray:
    """The ME FMU under fmpy's CVode from the logged state at step k0 to k1, commands held."""
    from fmpy import simulate_fmu

    x, u, t = loop["x"], loop["u"], loop["t"]
    res = simulate_fmu(str(unzipped), fmi_type="ModelExchange", stop_time=float(t[k1] - t[k0]),
                       input=_held_input_signal(t[k0:k1 + 1] - t[k0], u[k0:k1 + 1]),
                       relative_tolerance=rtol, output_interval=float(t[1] - t[0]), output=list(STATE),
                       start_values={f"{n}_0": float(v) for n, v in zip(STATE, x[k0])})
    res = res[np.r_[res["time"][1:] != res["time"][:-1], True]]  # the row after each input step
    assert np.allclose(res["time"], t[k0:k1 + 1] - t[k0])
    return np.column_stack([res[n] for n in STATE])


@pytest.mark.slow
def test_me_under_cvode_reproduces_the_closed_loop_to_the_integrators_tolerance(unzipped: Path, loop20) -> None:
    """CVode restarts at every command step (1 ms) and keeps each restart's error near
    rtol |x| + atol (fmpy: atol = rtol x nominal, nominal 1; its error estimate is approximate,
    hence a factor 2), so over W steps from a logged state the ME solution is within
    2 W (rtol |x| + atol) of the log (the loop's RK4 at 1 ms is ~1e-9 of the range from the exact
    flow, below that; measured: 0.92 W (...) at most, in eta_dot). Windows of 1 s, restarted from
    the log, because the open-loop plant's unstable mode would amplify any error over 20 s."""
    x, window, rtol = loop20["x"], 1000, 1e-10
    worst = 0.0
    for k0 in range(0, len(x) - 1, window):
        me = _me_window(unzipped, loop20, k0, k0 + window, rtol)
        bound = 2 * window * rtol * (np.abs(x[k0:k0 + window + 1]) + 1.0)
        worst = max(worst, float((np.abs(me - x[k0:k0 + window + 1]) / bound).max()))
    assert worst <= 1.0, worst
    # and the distance is the integrator's: a looser tolerance gives a proportionally larger one
    loose = _me_window(unzipped, loop20, 0, window, 100 * rtol)
    tight = _me_window(unzipped, loop20, 0, window, rtol)
    assert np.abs(loose - x[:window + 1]).max(axis=0)[-1] > 10 * np.abs(tight - x[:window + 1]).max(axis=0)[-1]


@pytest.mark.slow
def test_an_fmu_rebuilt_from_its_sources_gives_the_same_results(plant: Path, unzipped: Path, tmp_path: Path, loop20) -> None:
    from fmpy.build import build_platform_binary

    rebuilt = Path(extract(str(plant), str(tmp_path / "rebuilt")))
    shutil.rmtree(rebuilt / "binaries")
    build_platform_binary(str(rebuilt))
    assert list((rebuilt / "binaries").glob("*/ahv_plant.*"))
    x, u = loop20["x"], loop20["u"]
    n = 3000
    ours = _replay(unzipped, x, u, 0, n, 0.001)
    theirs = _replay(rebuilt, x, u, 0, n, 0.001)
    scale = np.abs(x).max(axis=0)
    assert np.all(np.abs(theirs - ours).max(axis=0) / scale <= 1e-12)
    listing = subprocess.run(["nm", "-D", "--defined-only", str(next((rebuilt / "binaries").glob("*/ahv_plant.*")))],
                             capture_output=True, text=True, check=True).stdout
    assert not re.search(r"\bahv_(dynamics|lie|model)", listing)  # the model stays hidden whatever the flags


_PROBE = r"""
import ctypes, re, sys
lib = ctypes.CDLL(sys.argv[1])
header = open(sys.argv[2]).read()
types = open(sys.argv[2].replace("fmi2Functions.h", "fmi2FunctionTypes.h")).read()
api = re.findall(r"FMI2_Export\s+\w+TYPE\s+(\w+);", header)
params = {m.group(1): [p.strip() for p in m.group(2).split(",")]
          for m in re.finditer(r"typedef\s+fmi2Status\s+(\w+)TYPE\s*\(([^)]*)\)", types)}
skip = {"fmi2GetTypesPlatform", "fmi2GetVersion", "fmi2Instantiate", "fmi2FreeInstance"}

def arguments(name, instance):
    # instance first; every array or pointer null, every count huge, every real NaN, every enum 0
    out = [ctypes.c_void_p(instance)]
    for p in params[name][1:]:
        if "*" in p or "[]" in p or "fmi2FMUstate " in p:
            out.append(ctypes.c_void_p(None))
        elif p.startswith("size_t"):
            out.append(ctypes.c_size_t(1 << 40))
        elif p.startswith("fmi2Real"):
            out.append(ctypes.c_double(float("nan")))
        else:
            out.append(ctypes.c_int(0))
    return out

bad = {}
for name in api:
    if name in skip:
        continue
    f = getattr(lib, name)
    f.restype = ctypes.c_int
    status = f(*arguments(name, None))
    if status != 3:
        bad[name] = status
logger = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_char_p)(
    lambda *a: None)
class Callbacks(ctypes.Structure):
    _fields_ = [("logger", type(logger)), ("allocate", ctypes.c_void_p), ("free", ctypes.c_void_p),
                ("step_finished", ctypes.c_void_p), ("env", ctypes.c_void_p)]
cb = Callbacks(logger, None, None, None, None)
inst = lib.fmi2Instantiate
inst.restype = ctypes.c_void_p
inst.argtypes = [ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_char_p, ctypes.c_void_p, ctypes.c_int, ctypes.c_int]
c = inst(b"probe", int(sys.argv[4]), sys.argv[3].encode(), b"", ctypes.byref(cb), 0, 0)
assert c, "instantiate failed"
ok = []
for name in api:
    if name in skip:
        continue
    f = getattr(lib, name)
    f.restype = ctypes.c_int
    if f(*arguments(name, c)) == 0:
        ok.append(name)
lib.fmi2FreeInstance.argtypes = [ctypes.c_void_p]
lib.fmi2FreeInstance(c)
print(bad, sorted(ok))
"""


@pytest.mark.parametrize("name, kind", [("ahv_plant", 1), ("ahv_controller", 1)])
def test_every_api_function_survives_null_and_absurd_arguments(name: str, kind: int, tmp_path: Path) -> None:
    """Every exported function with a null instance returns fmi2Error; with a live instance, null
    arrays, huge counts and NaN reals (arguments typed from fmi2FunctionTypes.h) none crashes and
    none that takes such an argument succeeds."""
    dist = built("plant") if name == "ahv_plant" else built()
    unzipped = Path(extract(str(dist / f"{name}.fmu"), str(tmp_path)))
    (binary,) = (unzipped / "binaries").glob("*/*")
    guid = read_model_description(str(unzipped)).guid
    done = subprocess.run([sys.executable, "-c", _PROBE, str(binary), str(unzipped / "sources" / "fmi2Functions.h"),
                           guid, str(kind)], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr[-2000:]
    bad, _, accepted = done.stdout.strip().partition(" ")
    assert bad == "{}", done.stdout  # every null-instance call was fmi2Error
    # with null arrays, huge counts and NaN reals only calls without such arguments may succeed
    assert set(ast.literal_eval(accepted)) <= {"fmi2SetDebugLogging", "fmi2Terminate", "fmi2Reset", "fmi2EnterInitializationMode",
                                   "fmi2EnterEventMode", "fmi2EnterContinuousTimeMode",
                                   "fmi2CompletedIntegratorStep", "fmi2ExitInitializationMode"}, accepted


_HARNESS = r"""
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include "fmi2Functions.h"

static void logger(fmi2ComponentEnvironment e, fmi2String n, fmi2Status s, fmi2String c, fmi2String m, ...) {
    (void)e; (void)n; (void)s; (void)c; (void)m;
}
static double pick(unsigned* seed) {  /* finite, extreme and non-finite values */
    static const double special[] = {0.0, -0.0, 1e308, -1e308, 1e-308, 4.9e-324, 1e20, -1e20, 0.5, 4590.0};
    *seed = *seed * 1103515245u + 12345u;
    switch (*seed % 8) {
    case 0: return NAN;
    case 1: return (*seed & 256) ? INFINITY : -INFINITY;
    case 2: case 3: return special[(*seed >> 8) % 10];
    default: return ((double)(*seed >> 8) / 16777216.0 - 0.5) * 4.0 * pow(10.0, (double)((*seed >> 4) % 8));
    }
}
int main(int argc, char** argv) {
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    unsigned seed = 12345u, n_vars = (unsigned)atoi(argv[2]), k, j;
    int type;
    for (type = 0; type < 2; type++) {
        fmi2Component c;
        if (argv[3][type] != 'y') continue;  /* which interfaces the FMU has: ME, CS */
        c = fmi2Instantiate("h", (fmi2Type)type, argv[1], "", &cb, 0, 0);
        double x[7], dx[7], all[512];
        fmi2ValueReference vr[512];
        if (c == NULL) return 2;
        for (j = 0; j < n_vars && j < 512; j++) vr[j] = j;
        fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0);
        fmi2EnterInitializationMode(c);
        fmi2ExitInitializationMode(c);
        if (type == fmi2ModelExchange) fmi2EnterContinuousTimeMode(c);
        for (k = 0; k < 2000; k++) {
            fmi2ValueReference one = (fmi2ValueReference)(pick(&seed) != 0 ? seed % (n_vars + 3) : 0);
            double value = pick(&seed);
            fmi2SetReal(c, &one, 1, &value);
            if (type == fmi2CoSimulation) {
                fmi2DoStep(c, k * 1e-3, (k % 50 == 0) ? pick(&seed) : 1e-3, fmi2True);
            } else {
                for (j = 0; j < 7; j++) x[j] = pick(&seed);
                fmi2SetContinuousStates(c, x, 7);
                fmi2GetDerivatives(c, dx, 7);
                fmi2GetContinuousStates(c, x, 7);
            }
            fmi2GetReal(c, vr, n_vars, all);
        }
        fmi2Terminate(c);
        fmi2FreeInstance(c);
    }
    puts("done");
    return 0;
}
"""


@pytest.mark.slow
@pytest.mark.parametrize("name, interfaces", [("ahv_plant", "yy"), ("ahv_controller", "ny")])
def test_the_wrappers_are_clean_under_asan_and_ubsan_with_random_extreme_and_non_finite_use(
        name: str, interfaces: str, tmp_path: Path) -> None:
    """Every interface an FMU has, 2000 calls each of SetReal on any (also unknown) value
    reference with NaN, Inf, huge and tiny values, DoStep with such step sizes, ME with such states."""
    dist = built("plant") if name == "ahv_plant" else built()
    unzipped = Path(extract(str(dist / f"{name}.fmu"), str(tmp_path / "fmu")))
    cc = os.environ.get("CC", "cc")
    harness = tmp_path / "harness.c"
    harness.write_text(_HARNESS)
    exe = tmp_path / "harness"
    md = read_model_description(str(unzipped))
    build = subprocess.run([cc, "-std=c99", "-g", "-O1", "-fsanitize=address,undefined", "-fno-sanitize-recover=all",
                            f"-I{unzipped / 'sources'}", str(harness), str(unzipped / "sources" / f"{name}_fmu.c"),
                            "-o", str(exe), "-lm"], capture_output=True, text=True)
    if build.returncode != 0 and "sanitize" in build.stderr:
        pytest.skip(f"no sanitizer runtime: {build.stderr.strip().splitlines()[-1]}")
    assert build.returncode == 0, build.stderr
    run = subprocess.run([str(exe), md.guid, str(len(md.modelVariables)), interfaces], capture_output=True,
                         text=True, timeout=300, env={**os.environ, "ASAN_OPTIONS": "detect_leaks=1"})
    assert run.returncode == 0 and run.stdout.strip() == "done", run.stderr[-3000:]
    assert "runtime error" not in run.stderr


def curved_trim() -> TrimPoint:
    """The curved model's trim at its own operating point."""
    return trim(*load_definition("curved").operating_point, model=load_model("curved"))


def test_the_curved_model_exports_its_own_plant_fmu_that_holds_its_own_trim(tmp_path: Path, cruise: TrimPoint) -> None:
    """--model curved: names and prefix from its definition, the curved trim as start, and the
    ME FMU at that start stays there (x' = 0 at a trim), at another alpha than the flat model's."""
    assert fmu_main(["--out", str(tmp_path), "--model", "curved", "--fmus", "plant"]) == 0
    fmu = tmp_path / "ahv_curved_plant.fmu"
    assert validate_fmu(str(fmu)) == []
    md = read_model_description(str(fmu))
    assert md.modelExchange.modelIdentifier == "ahv_curved_plant"
    start = {v.name: float(v.start) for v in md.modelVariables if v.name.endswith("_0")}
    flat, curved = cruise, curved_trim()
    assert start["alpha_0"] == curved.alpha and abs(curved.alpha - flat.alpha) > 1e-3
    result = fmpy.simulate_fmu(str(fmu), fmi_type="ModelExchange", stop_time=0.5,
                               output=list(STATE))
    np.testing.assert_allclose([result[-1][n] for n in STATE], curved.state, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("name", ["parker", "parker-design"])
def test_parkers_models_export_their_plant_fmu_alone_valid_and_holding_their_trim(
        tmp_path: Path, name: str) -> None:
    """The plant without a loop: `--model parker` alone gives its plant FMU (no scenario of
    another model's lists is asked for); the design model, which has a loop, gives it with
    `--fmus plant`. Both validators pass it, and the ME FMU started at the model's trim stays
    there (the vehicle is open-loop unstable: 0.5 s keeps rounding small)."""
    d = load_definition(name)
    alone = [] if d.loop is None else ["--fmus", "plant"]
    assert fmu_main(["--out", str(tmp_path), "--model", name, *alone]) == 0
    fmu = tmp_path / f"{d.prefix}_plant.fmu"
    assert sorted(p.name for p in tmp_path.iterdir()) == [fmu.name]
    assert validate_fmu(str(fmu)) == []
    done = _fmutool_check(fmu)
    assert done.returncode == 0 and "ERROR" not in done.stdout + done.stderr, done.stdout
    point = trim(*d.operating_point, model=load_model(name))
    start = {v.name: float(v.start) for v in read_model_description(str(fmu)).modelVariables
             if v.name.endswith("_0")}
    assert [start[f"{n}_0"] for n in d.state_names] == point.state.tolist()
    result = fmpy.simulate_fmu(str(fmu), fmi_type="ModelExchange", stop_time=0.5,
                               output=list(d.state_names))
    np.testing.assert_allclose([result[-1][n] for n in d.state_names], point.state, rtol=1e-9,
                               atol=1e-9)


def test_a_model_file_exports_a_plant_fmu_and_a_bad_model_is_one_line_exit_2(
        tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    """Any model file: emitted, compiled and wrapped on demand; units with products and SI
    derived units (N*m, V) are declared to the importer in base units."""
    model = tmp_path / "spring.py"
    model.write_text('''
from ahv_codegen.derive.model_def import ModelDefinition, Output, Quantity, TrimSpec

def equations(m, x, u, p, c):
    return {"y": x.v, "v": (u.F - c["k"] * (1 + p.d_k) * x.y) / c["mass"],
            "w": (u.U - x.w) / c["tau"]}

MODEL = ModelDefinition(
    name="spring", prefix="spring", summary="a mass on a spring and a motor",
    states=(Quantity("y", "m"), Quantity("v", "m/s"), Quantity("w", "rad/s")),
    inputs=(Quantity("F", "N", "force"), Quantity("U", "V", "voltage")),
    params=(Quantity("d_k", "-"),), constants={"k": 2.0, "mass": 0.5, "tau": 0.1},
    equations=equations, outputs=(Output("y", 2, "position", "y"), Output("w", 1, "speed", "w")),
    trim=TrimSpec(conditions=("y", "w"), unknowns=("F", "U"), residual=("v", "w"),
                  guess=(0.0, 0.0), bounds=(100.0, 100.0)),
    operating_point=(0.3, 1.0))
''')
    assert fmu_main(["--out", str(tmp_path), "--model", str(model), "--fmus", "plant"]) == 0
    fmu = tmp_path / "spring_plant.fmu"
    assert validate_fmu(str(fmu)) == []
    md = read_model_description(str(fmu))
    units = {u.name: u.baseUnit for u in md.unitDefinitions}
    assert (units["N"].kg, units["N"].m, units["N"].s) == (1, 1, -2)
    assert (units["V"].kg, units["V"].A) == (1, -1)
    result = fmpy.simulate_fmu(str(fmu), fmi_type="CoSimulation", stop_time=0.2, output=["y", "w"])
    np.testing.assert_allclose([result[-1]["y"], result[-1]["w"]], [0.3, 1.0], rtol=1e-12)
    assert fmu_main(["--out", str(tmp_path), "--model", str(tmp_path / "none.py")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--model" in err[0] and "none.py" in err[0]
    furlong = tmp_path / "furlong.py"  # a unit that is not SI: the unit, not another option
    furlong.write_text(model.read_text().replace('Quantity("w", "rad/s")', 'Quantity("w", "furlong/s")'))
    assert fmu_main(["--out", str(tmp_path / "none"), "--model", str(furlong), "--fmus", "plant"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "unit 'furlong/s'" in err[0] and "--fmi" not in err[0], err
    assert not (tmp_path / "none").exists()
    # a model without a loop: its plant by default, its controller refused
    alone = tmp_path / "alone"
    assert fmu_main(["--out", str(alone), "--model", str(model)]) == 0
    assert sorted(p.name for p in alone.iterdir()) == ["spring_plant.fmu"]
    capsys.readouterr()
    assert fmu_main(["--out", str(tmp_path / "none"), "--model", str(model), "--fmus", "plant", "controller"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--fmus controller" in err[0] and "no closed loop" in err[0], err
    assert not (tmp_path / "none").exists()


# ---- another model: curved -----------------------------------------------------------------

CURVED_FILES = ["ahv_curved_closed_loop.fmu", "ahv_curved_controller.fmu", "ahv_curved_loop.ssp",
                "ahv_curved_plant.fmu"]


def curved_built() -> Path:
    """`--model curved` without --fmus: every FMU the curved model has, and its SSP (the default
    choice of FMUs for a builtin model with a loop)."""
    return _exported("--model", "curved")


def valid_fmu_of(fmu: Path, summary: str, tmp_path: Path) -> Path:
    """fmu, which both validators pass, is identified by its file's name, describes the model
    by summary (not the AHV's) and exports exactly the FMI API: the folder it is extracted to."""
    assert validate_fmu(str(fmu)) == []
    done = _fmutool_check(fmu)
    assert done.returncode == 0 and "ERROR" not in done.stdout + done.stderr, done.stdout + done.stderr
    unzipped = Path(extract(str(fmu), str(tmp_path)))
    md = read_model_description(str(unzipped))
    assert md.coSimulation.modelIdentifier == fmu.name.removesuffix(".fmu")
    assert summary in md.description and "hypersonic" not in md.description
    (binary,) = (unzipped / "binaries").glob("*/*")
    assert exported(binary) == fmi2_api(unzipped)
    return unzipped


@pytest.mark.parametrize("name", [n for n in CURVED_FILES if n.endswith(".fmu")])
def test_every_curved_fmu_validates_and_exports_exactly_the_fmi_api(name: str, tmp_path: Path) -> None:
    out = curved_built()
    assert sorted(p.name for p in out.iterdir()) == CURVED_FILES
    unzipped = valid_fmu_of(out / name, "curved-earth", tmp_path)
    source = (unzipped / "sources" / f"{name.removesuffix('.fmu')}_fmu.c").read_text()
    assert not re.search(r"\bahv_(cl|ctrl)_|\bAHV_(XI|P|CS|CP)_", source)  # the curved loop's names only


def test_the_default_scenario_flown_by_curved_starts_at_curveds_own_trim() -> None:
    """--model curved sets the scenario's model: every FMU starts at the curved trim."""
    curved = curved_trim()
    for name in ("ahv_curved_controller.fmu", "ahv_curved_closed_loop.fmu"):
        md = read_model_description(str(curved_built() / name))
        start = {v.name: float(v.start) for v in md.modelVariables if v.start is not None}
        assert start["alpha"] == curved.alpha and start["delta_e"] == curved.delta_e, name


def test_the_curved_plant_cs_driven_by_the_curved_loops_commands_reproduces_its_states(tmp_path: Path) -> None:
    """The curved plant FMU replays the commands the compiled curved loop applied (5 s, every
    state to 1e-9 of its range); the flat plant driven by the same commands parts from them."""
    s = scenario.load("paper", {"model": "curved", "t_final": 5.0, "log_interval": 0.001})
    x, u = applied_commands(s)
    scale = np.abs(x).max(axis=0)
    curved = Path(extract(str(curved_built() / "ahv_curved_plant.fmu"), str(tmp_path / "curved")))
    worst = np.abs(_replay(curved, x, u, 0, len(u), s["dt"]) - x).max(axis=0) / scale
    assert np.all(worst <= 1e-9), dict(zip(STATE, worst))
    print(f"worst {dict(zip(STATE, worst))}")
    flat = Path(extract(str(built("plant") / "ahv_plant.fmu"), str(tmp_path / "flat")))
    parted = np.abs(_replay(flat, x, u, 0, len(u), s["dt"]) - x).max(axis=0) / scale
    assert parted.max() > 1e3 * max(worst.max(), 1e-15)


def test_the_tutorials_model_file_exports_a_plant_fmu_that_holds_its_trim(tmp_path: Path) -> None:
    """docs/extending.md's gimbal (torque in N m, voltage in V): its plant FMU validates and,
    started at its trim, stays there under Model Exchange."""
    from conftest import tutorial_model_source

    model = tmp_path / "gimbal.py"
    model.write_text(tutorial_model_source())
    assert fmu_main(["--out", str(tmp_path), "--model", str(model), "--fmus", "plant"]) == 0
    fmu = tmp_path / "gimbal_plant.fmu"
    assert validate_fmu(str(fmu)) == [] and sorted(p.name for p in tmp_path.glob("*.fmu")) == [
        "gimbal_plant.fmu"]
    md = read_model_description(str(fmu))
    start = {v.name[:-2]: float(v.start) for v in md.modelVariables if v.name.endswith("_0")}
    result = fmpy.simulate_fmu(str(fmu), fmi_type="ModelExchange", stop_time=1.0,
                               output=list(start))
    np.testing.assert_allclose([result[-1][n] for n in start], list(start.values()), atol=1e-12)
