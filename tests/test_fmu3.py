"""The plant as an FMI 3.0 FMU (`--fmi 3`): validators accept it, it exports exactly the FMI 3
API, it refuses bad use through the logger, and its Co-Simulation step is the loop's plant step."""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("fmpy")
from fmpy import extract, read_model_description  # noqa: E402
from fmpy.fmi3 import FMU3Slave  # noqa: E402
from fmpy.validation import validate_fmu  # noqa: E402
from test_fmu import STATE, _fmutool_check, applied_commands  # noqa: E402
from test_fmu_closed_loop import NOISE  # noqa: E402

from ahv_codegen.core import scenario  # noqa: E402
from ahv_codegen.cli.fmu import main as fmu_main  # noqa: E402
from ahv_codegen.sim.simulate import simulate  # noqa: E402

FMI3_DISCARD, FMI3_ERROR = 2, 3


@pytest.fixture(scope="module")
def plant_dist3(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("plant3")
    assert fmu_main(["--out", str(out), "--fmi", "3", "--fmus", "plant"]) == 0
    return out


@pytest.fixture(scope="module")
def dist3(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("dist3")
    assert fmu_main(["--out", str(out), "--fmi", "3", "--fmus", "plant", "controller"]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["ahv_controller.fmu", "ahv_plant.fmu"]  # no SSP in FMI 3
    return out


@pytest.fixture(scope="module")
def plant3(plant_dist3: Path) -> Path:
    return plant_dist3 / "ahv_plant.fmu"


@pytest.fixture(scope="module")
def unzipped3(plant3: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return Path(extract(str(plant3), str(tmp_path_factory.mktemp("unzipped3"))))


class Log:
    """An FMI 3 logMessage callback that keeps (status, category, message)."""

    def __init__(self) -> None:
        self.messages: list[tuple[int, str, str]] = []

    def __call__(self, env, status, category, message) -> None:
        self.messages.append((status, category.decode(), message.decode()))

    def errors(self) -> list[str]:
        return [m for s, _, m in self.messages if s >= FMI3_DISCARD]


def _slave(unzipped: Path, log: Log | None = None, token: str | None = None) -> tuple[FMU3Slave, dict[str, int]]:
    md = read_model_description(str(unzipped))
    fmu = FMU3Slave(guid=token or md.guid, unzipDirectory=str(unzipped), modelIdentifier="ahv_plant",
                    instanceName="plant3")
    fmu.instantiate(logMessage=log)
    return fmu, {v.name: v.valueReference for v in md.modelVariables}


@pytest.mark.parametrize("name", ["ahv_plant", "ahv_controller"])
def test_validators_report_no_problem(request: pytest.FixtureRequest, name: str) -> None:
    fmu = request.getfixturevalue("plant_dist3" if name == "ahv_plant" else "dist3") / f"{name}.fmu"
    assert validate_fmu(str(fmu)) == []
    done = _fmutool_check(fmu)
    assert done.returncode == 0 and "ERROR" not in done.stdout + done.stderr, done.stdout + done.stderr
    md = read_model_description(str(fmu))
    assert md.fmiVersion == "3.0" and md.coSimulation
    assert (md.modelExchange is not None) == (name == "ahv_plant")
    assert len(md.derivatives) == (len(STATE) if name == "ahv_plant" else 0)


@pytest.mark.parametrize("name", ["ahv_plant", "ahv_controller"])
def test_the_binary_exports_exactly_the_fmi3_api(request: pytest.FixtureRequest, tmp_path: Path, name: str) -> None:
    dist = request.getfixturevalue("plant_dist3" if name == "ahv_plant" else "dist3")
    unzipped = Path(extract(str(dist / f"{name}.fmu"), str(tmp_path)))
    header = (unzipped / "sources" / "fmi3Functions.h").read_text()
    api = set(re.findall(r"FMI3_Export\s+\w+TYPE\s+(\w+);", header))
    assert len(api) > 70
    (binary,) = (unzipped / "binaries").glob(f"*/{name}.*")
    listing = subprocess.run(["nm", "-D", "--defined-only", str(binary)], capture_output=True, text=True, check=True)
    assert {line.split()[-1] for line in listing.stdout.splitlines() if line.strip()} == api


def test_a_wrong_instantiation_token_and_a_nan_input_are_errors_with_logged_messages(unzipped3: Path) -> None:
    log = Log()
    with pytest.raises(Exception, match="instantiate"):
        _slave(unzipped3, log, token="{00000000-1111-2222-3333-444444444444}")
    assert any("00000000-1111" in m for m in log.errors()), log.messages
    log = Log()
    fmu, vr = _slave(unzipped3, log)
    fmu.enterInitializationMode(startTime=0.0)
    fmu.exitInitializationMode()
    with pytest.raises(Exception) as err:
        fmu.setFloat64([vr["eta_c"]], [float("nan")])
    assert getattr(err.value, "status", None) == FMI3_ERROR
    assert any("eta_c" in m and "not finite" in m for m in log.errors()), log.messages
    fmu.freeInstance()


def test_cs_driven_by_the_commands_the_loop_applied_reproduces_the_closed_loop(unzipped3: Path) -> None:
    """As in FMI 2 (tests/test_fmu.py): 20 s in one window, every state to 1e-9 of its range."""
    x, u = applied_commands(scenario.load("paper", {"t_final": 20.0, "log_interval": 0.001}))
    fmu, vr = _slave(unzipped3)
    fmu.enterInitializationMode(startTime=0.0)
    fmu.setFloat64([vr[f"{n}_0"] for n in STATE], [float(v) for v in x[0]])
    fmu.exitInitializationMode()
    states, inputs, dt = [vr[n] for n in STATE], [vr["eta_c"], vr["delta_e"]], 0.001
    out = [x[0]]
    for k in range(len(x) - 1):
        fmu.setFloat64(inputs, [float(v) for v in u[k]])
        _, _, _, last = fmu.doStep(k * dt, dt)
        out.append(fmu.getFloat64(states))
    assert last == pytest.approx((len(x) - 1) * dt)
    assert fmu.getFloat64([vr["time"]])[0] == pytest.approx(last)
    fmu.freeInstance()
    worst = np.abs(np.array(out) - x).max(axis=0) / np.abs(x).max(axis=0)
    assert np.all(worst <= 1e-9), dict(zip(STATE, worst))


@pytest.mark.slow
def test_an_fmi3_fmu_rebuilt_from_its_sources_gives_the_same_model_exchange_results(plant3: Path, tmp_path: Path) -> None:
    """fmpy compiles it from sources/buildDescription.xml; ME under CVode, both binaries alike."""
    from fmpy import simulate_fmu
    from fmpy.build import build_platform_binary

    rebuilt = Path(extract(str(plant3), str(tmp_path / "rebuilt")))
    shutil.rmtree(rebuilt / "binaries")
    build_platform_binary(str(rebuilt))
    start = {"eta_c": 0.3, "delta_e": -0.01}
    results = [simulate_fmu(str(d), fmi_type="ModelExchange", stop_time=2.0, output_interval=0.01,
                            start_values=start, relative_tolerance=1e-10, output=["V", "h", "q"])
               for d in (Path(extract(str(plant3), str(tmp_path / "ours"))), rebuilt)]
    for name in ("V", "h", "q"):
        assert np.array_equal(results[0][name], results[1][name]) or \
            np.allclose(results[0][name], results[1][name], rtol=1e-12, atol=0)
    assert results[0]["V"][-1] > results[0]["V"][0]  # more throttle than trim: it accelerates


_PROBE3 = r"""
import ctypes, re, sys
lib = ctypes.CDLL(sys.argv[1])
api = re.findall(r"FMI3_Export\s+\w+TYPE\s+(\w+);", open(sys.argv[2]).read())
types = open(sys.argv[2].replace("fmi3Functions.h", "fmi3FunctionTypes.h")).read()
params = {m.group(1): [p.strip() for p in m.group(2).split(",")]
          for m in re.finditer(r"typedef\s+fmi3Status\s+(\w+)TYPE\s*\(([^)]*)\)", types)}

def arguments(name, instance):
    out = [ctypes.c_void_p(instance)]
    for p in params[name][1:]:
        if "*" in p or "[]" in p or p.startswith("fmi3FMUState "):
            out.append(ctypes.c_void_p(None))
        elif p.startswith("size_t"):
            out.append(ctypes.c_size_t(1 << 40))
        elif p.startswith("fmi3Float64"):
            out.append(ctypes.c_double(float("nan")))
        else:
            out.append(ctypes.c_int(0))
    return out

status_functions = [n for n in api if n in params]
bad = {}
for name in status_functions:
    f = getattr(lib, name)
    f.restype = ctypes.c_int
    if f(*arguments(name, None)) != 3:
        bad[name] = "not an error"
log = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_char_p)(lambda *a: None)
inst = lib.fmi3InstantiateCoSimulation
inst.restype = ctypes.c_void_p
c = inst(b"probe", sys.argv[3].encode(), b"", 0, 0, 0, 0, None, ctypes.c_size_t(0), None, log, None)
assert c, "instantiate failed"
for name in status_functions:
    f = getattr(lib, name)
    f.restype = ctypes.c_int
    f(*arguments(name, c))
lib.fmi3FreeInstance.argtypes = [ctypes.c_void_p]
lib.fmi3FreeInstance(c)
print(bad)
"""


def test_every_fmi3_function_survives_null_and_absurd_arguments(unzipped3: Path) -> None:
    """Null instance: fmi3Error from every function returning a status; a live instance with null
    arrays, huge counts and NaN reals (typed from fmi3FunctionTypes.h): no crash."""
    import sys

    (binary,) = (unzipped3 / "binaries").glob("*/*")
    done = subprocess.run([sys.executable, "-c", _PROBE3, str(binary), str(unzipped3 / "sources" / "fmi3Functions.h"),
                           read_model_description(str(unzipped3)).guid], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.strip() == "{}", done.stdout


def test_fmi3_plant_and_controller_coupled_are_the_compiled_closed_loop(dist3: Path, tmp_path: Path) -> None:
    """Controller first, then plant, 1 ms each, through the FMI 3 API."""
    s = scenario.load("paper", {"t_final": 2.0, "log_interval": 0.001})
    r = simulate(s)
    logged = np.column_stack([r[c] for c in STATE])
    plant, pv = _slave(Path(extract(str(dist3 / "ahv_plant.fmu"), str(tmp_path / "p"))))
    md = read_model_description(str(dist3 / "ahv_controller.fmu"))
    ctrl = FMU3Slave(guid=md.guid, unzipDirectory=extract(str(dist3 / "ahv_controller.fmu"), str(tmp_path / "c")),
                     modelIdentifier="ahv_controller", instanceName="ctrl")
    ctrl.instantiate()
    cv = {v.name: v.valueReference for v in md.modelVariables}
    for fmu in (plant, ctrl):
        fmu.enterInitializationMode(startTime=0.0)
        fmu.exitInitializationMode()
    reference = [cv[n] for n in ("V_d", "V_d_dot", "h_d", "h_d_dot")]
    a1, a0, dt = s["reference"]["a1"], s["reference"]["a0"], s["dt"]
    x = np.array(plant.getFloat64([pv[n] for n in STATE]))
    ref, cmd = np.array([x[0], 0.0, x[1], 0.0]), np.array([x[0] + s["reference"]["dV"], x[1] + s["reference"]["dh"]])

    def ref_dot(q: np.ndarray) -> np.ndarray:
        return np.array([q[1], a0 * (cmd[0] - q[0]) - a1 * q[1], q[3], a0 * (cmd[1] - q[2]) - a1 * q[3]])

    out = [x]
    for k in range(len(logged) - 1):
        ctrl.setFloat64([cv[n] for n in STATE] + reference, [*map(float, x), *map(float, ref)])
        ctrl.doStep(k * dt, dt)
        plant.setFloat64([pv["eta_c"], pv["delta_e"]], ctrl.getFloat64([cv["eta_c"], cv["delta_e"]]))
        plant.doStep(k * dt, dt)
        x = np.array(plant.getFloat64([pv[n] for n in STATE]))
        out.append(x)
        k1 = ref_dot(ref)
        k2 = ref_dot(ref + dt / 2 * k1)
        k3 = ref_dot(ref + dt / 2 * k2)
        ref = ref + dt / 6 * (k1 + 2 * k2 + 2 * k3 + ref_dot(ref + dt * k3))
    worst = np.abs(np.array(out) - logged).max(axis=0) / np.abs(logged).max(axis=0)
    assert np.all(worst <= 1e-9), dict(zip(STATE, worst))


@pytest.mark.slow
@pytest.mark.parametrize("toml", ["", NOISE], ids=["paper", "sensor-noise"])
def test_the_fmi3_closed_loop_is_the_compiled_loop(tmp_path: Path, toml: str) -> None:
    source = tmp_path / "scenario.toml"
    source.write_text(toml)
    assert fmu_main(["--out", str(tmp_path), "--fmi", "3", "--fmus", "closed_loop", "--scenario", str(source)]) == 0
    fmu_path = tmp_path / "ahv_closed_loop.fmu"
    assert validate_fmu(str(fmu_path)) == []
    s = scenario.load(str(source), {"t_final": 3.0, "log_interval": 0.001})
    r = simulate(s)
    logged = np.column_stack([r[c] for c in STATE])
    md = read_model_description(str(fmu_path))
    fmu = FMU3Slave(guid=md.guid, unzipDirectory=extract(str(fmu_path), str(tmp_path / "u")),
                    modelIdentifier="ahv_closed_loop", instanceName="loop")
    fmu.instantiate()
    vr = {v.name: v.valueReference for v in md.modelVariables}
    fmu.enterInitializationMode(startTime=0.0)
    fmu.exitInitializationMode()
    out = [fmu.getFloat64([vr[n] for n in STATE])]
    for k in range(len(logged) - 1):
        fmu.doStep(k * s["dt"], s["dt"])
        out.append(fmu.getFloat64([vr[n] for n in STATE]))
    worst = np.abs(np.array(out) - logged).max(axis=0) / np.abs(logged).max(axis=0)
    assert np.all(worst <= 1e-9), dict(zip(STATE, worst))
