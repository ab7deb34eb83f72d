"""An importer that is not fmpy: OSP libcosim runs ahv_loop.ssp (plant and controller FMUs
coupled at 1 ms) and reproduces the compiled closed loop.

libcosim's fixed-step master steps both FMUs, then passes values along the connections: the
plant's step k gets the commands of sample k - 1, a one-step command delay. The compiled loop it
reproduces is therefore the paper scenario with [delay] command = one step (dt). The reference
inputs of the controller are driven through libcosim's override manipulator with the loop's
reference filter (docs/closed-loop.md step 9), by RK4 here.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("libcosimpy")
from libcosimpy.CosimExecution import CosimExecution  # noqa: E402
from libcosimpy.CosimLogging import CosimLogLevel, log_output_level  # noqa: E402
from libcosimpy.CosimManipulator import CosimManipulator  # noqa: E402
from libcosimpy.CosimObserver import CosimObserver  # noqa: E402
from test_fmu import STATE, built, curved_built  # noqa: E402

from ahv_codegen.core import scenario  # noqa: E402
from ahv_codegen.derive.models import load  # noqa: E402
from ahv_codegen.fmu.ssp import ssp_name  # noqa: E402
from ahv_codegen.sim.simulate import simulate  # noqa: E402

REFERENCE = ("V_d", "V_d_dot", "h_d", "h_d_dot")


def _text(value) -> str:
    return value.decode() if isinstance(value, bytes) else value


def _ssp(model: str) -> Path:
    """The SSP `python -m ahv_codegen.fmu` writes for model (ahv_loop.ssp for the default)."""
    return {"ahv": built, "curved": curved_built}[model]() / f"{ssp_name(load(model))}.ssp"


def _run_ssp(s: dict, n: int) -> np.ndarray:
    """Plant states after each of n steps of libcosim's fixed-step master over the SSP of the
    scenario's model."""
    log_output_level(CosimLogLevel.WARNING)
    dt = s["dt"]
    ex = CosimExecution.from_ssp_file(str(_ssp(s["model"])), step_size=round(dt * 1e9))
    index = {_text(i.name): i.index for i in ex.slave_infos()}
    vr = {name: {_text(v.name): v.reference for v in ex.slave_variables(i)} for name, i in index.items()}
    observer, override = CosimObserver.create_last_value(), CosimManipulator.create_override()
    ex.add_observer(observer)
    ex.add_manipulator(override)
    states = [vr["plant"][n_] for n_ in STATE]
    reference = [vr["controller"][r] for r in REFERENCE]
    a1, a0, (dV, dh) = s["reference"]["a1"], s["reference"]["a0"], (s["reference"]["dV"], s["reference"]["dh"])
    ref = np.array([s["initial"]["V"], 0.0, s["initial"]["h"], 0.0])  # the loop's: at the trim, at rest
    cmd = np.array([ref[0] + dV, ref[2] + dh])

    def ref_dot(r: np.ndarray) -> np.ndarray:
        return np.array([r[1], a0 * (cmd[0] - r[0]) - a1 * r[1], r[3], a0 * (cmd[1] - r[2]) - a1 * r[3]])

    out = []
    for _ in range(n):
        override.slave_real_values(index["controller"], reference, [float(v) for v in ref])
        ex.step()
        out.append(observer.last_real_values(index["plant"], states))
        k1 = ref_dot(ref)
        k2 = ref_dot(ref + dt / 2 * k1)
        k3 = ref_dot(ref + dt / 2 * k2)
        k4 = ref_dot(ref + dt * k3)
        ref = ref + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return np.array(out)


@pytest.mark.parametrize("model, t_final", [("ahv", 2.0), pytest.param("ahv", 20.0, marks=pytest.mark.slow),
                                            ("curved", 2.0)])
def test_libcosim_runs_the_ssp_and_reproduces_the_loop_with_a_one_step_command_delay(model: str, t_final: float) -> None:
    s = scenario.load("paper", {"model": model, "t_final": t_final, "log_interval": 0.001,
                                "delay": {"command": 0.001}})
    r = simulate(s)
    logged = np.column_stack([r[c] for c in STATE])
    got = _run_ssp(s, len(logged) - 1)
    worst = np.abs(got - logged[1:]).max(axis=0) / np.abs(logged).max(axis=0)
    assert np.all(worst <= 1e-9), dict(zip(STATE, worst))
    undelayed = simulate(scenario.load("paper", {"model": model, "t_final": t_final, "log_interval": 0.001}))
    assert np.abs(undelayed["q"] - r["q"]).max() > 1e3 * np.abs(got[:, 4] - logged[1:, 4]).max()  # the delay matters
    print(f"worst {dict(zip(STATE, worst))}")


def test_the_ssp_validates_against_the_ssp_schema_and_couples_by_name() -> None:
    from fmpy.ssp.ssd import read_ssd

    ssd = read_ssd(str(built() / "ahv_loop.ssp"), validate=True)  # SSP 1.0 SystemStructureDescription.xsd
    pairs = {(c.startElement, c.startConnector, c.endElement, c.endConnector) for c in ssd.system.connections}
    assert pairs == {("plant", n, "controller", n) for n in STATE} | {("controller", n, "plant", n)
                                                                     for n in ("eta_c", "delta_e")}
