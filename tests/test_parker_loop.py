"""Parker et al.'s vehicle in the closed loop (docs/parker.md): the controllers derived from
parker-design (the elevator in the moment only) flying the plant parker (the elevator also in
lift and drag), scenario `parker`."""

from __future__ import annotations

import numpy as np
import pytest

from ahv_codegen.core import scenario as scenarios
from ahv_codegen.derive.models.parker import FT, SLUG, TABLE
from ahv_codegen.sim.linearised import loop_rates
from ahv_codegen.sim.simulate import simulate
from test_loop_any_model import both  # noqa: E402

#: the start, before any controller has lost the vehicle (the earliest divergence is at 0.56 s)
START = {"t_final": 0.4}


def test_the_nets_meet_the_elevator_forces_the_design_model_leaves_out() -> None:
    """At the first step, what the nets are to learn (true_*: the plant's rates minus the
    design model's) is the elevator's lift and drag per unit mass at the plant's trim, computed
    here from the sources' numbers in their own units (ft, slug, psf)."""
    run = simulate(scenarios.load("parker", {**START, "controller": "dsc"}))
    assert run.scenario["plant"] == "parker" and run.scenario["model"] == "parker-design"
    de = run["delta_e"][0]  # the elevator of the first step
    a = TABLE.aero
    qbar_psf = 0.5 * (TABLE.rho0 * FT**3 / SLUG) * (TABLE.V0 / FT) ** 2  # 2,000 psf
    S_ft, m_slug = TABLE.S0 / FT, TABLE.m0 * FT / SLUG  # 17 ft^2/ft, 300 slug/ft
    lift = qbar_psf * S_ft * a.CL_de * de / m_slug * FT  # m/s^2
    drag = qbar_psf * S_ft * (a.CD_de2 * de**2 + a.CD_de * de) / m_slug * FT
    assert abs(qbar_psf - 2000.0) < 0.5
    assert run["true_h2"][0] == pytest.approx(lift, rel=1e-6)  # h'' = V cos(gamma) gamma'
    assert run["true_v1"][0] == pytest.approx(-drag, rel=1e-6)
    assert lift > 1.0  # m/s^2: no small term (the tests of 1e-9 elsewhere)


@pytest.mark.parametrize("controller", ["rbf-dsc", "rbf-dsc-robust"])
def test_compiled_equals_numpy_on_the_plant_it_was_not_designed_on(controller: str) -> None:
    compiled, reference = both(scenarios.load("parker", {**START, "controller": controller}))
    assert compiled.scenario["plant"] == "parker" and reference.failed is None
    err = np.abs(compiled.final_state - reference.states[-1])
    scale = np.maximum(np.abs(reference.states).max(axis=0), 1e-12)
    assert np.max(err / scale) <= 1e-9


def test_the_robust_controller_flies_the_plant_at_delta_0_2() -> None:
    """The issue's target: rbf-dsc-robust at Delta 0.2, default corner, RMS errors after the
    switch below 1 % of each step."""
    run = simulate(scenarios.load("parker", {"controller": "rbf-dsc-robust", "uncertainty": {"delta": 0.2}}))
    m, ref = run.metrics, run.scenario["reference"]
    assert m["status"] == "ok"
    assert m["rms_V_after"] < 0.01 * ref["dV"] and m["rms_h_after"] < 0.01 * ref["dh"]


#: The AHV's gains (the paper's), which every controller lost the plant's pitch with within a
#: second of the start before parker.toml's own.
PAPER_GAINS = {"c_v": [3.0] * 3, "c_h": [2.0, 2.5, 2.5, 1.5], "tau_v": [0.02] * 2,
               "tau_h": [0.02] * 3}


def test_with_the_paper_gains_the_elevators_lift_makes_a_mode_grow_hundreds_of_times_a_second(
        ) -> None:
    """The linearised loop at its start (sim/linearised.py), dsc with the AHV's gains: on the
    plant a real mode grows faster than 100 /s (the run loses the pitch within a second); on the
    design model, which leaves the elevator's lift out, its fastest grows below 50 /s (that
    loop flies: saturation holds the start's kick); with the scenario's own gains none grows."""
    def fastest(**over) -> float:
        return float(loop_rates(scenarios.load("parker", {"controller": "dsc", **over}))[0].real)

    plant, design = fastest(gains=PAPER_GAINS), fastest(gains=PAPER_GAINS, plant="parker-design")
    assert plant > 100.0 and design < 50.0
    assert round(plant, -1) == 450.0 and round(design, -1) == 20.0  # docs/parker.md quotes them
    assert fastest() <= 1e-6


def test_the_conditions_noise_row_measures_parkers_states_as_the_ahvs_sensors() -> None:
    """Its noise row: V, h, gamma, theta, Q with the AHV's sigmas for their units (0.1 m/s, 1 m,
    1e-4 rad, 1e-4 rad/s), not 1 % of their scales (23 m/s, 259 m), which no sensor is."""
    from ahv_codegen.studies.conditions import model_conditions

    base = scenarios.load("parker")
    rows = model_conditions(scenarios.model_of(base), base)
    (noise,) = [v["noise"] for k, v in rows.items() if k.startswith("sensor noise")]
    assert {k: noise[k] for k in ("V", "h", "gamma", "theta", "Q")} == {
        "V": 0.1, "h": 1.0, "gamma": 1e-4, "theta": 1e-4, "Q": 1e-4}
