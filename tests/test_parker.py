"""Parker et al.'s vehicle (derive/models/parker.py, parker_design.py) against the numbers of
docs/model.md's section "Variant parker", typed here from that text: the transcription's
residuals at the sources' trim, the cruise dynamic pressure, the design model's decoupling
determinant, what the design simplification removes, and the plant refused as a loop model.
The generic checks (sympy, finite differences, strict C, emission) are tests/test_models.py's."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from ahv_codegen.compiled.model import load_model
from ahv_codegen.derive.models import load
from ahv_codegen.derive.terms import derive
from ahv_codegen.sim.trim import trim
from ahv_codegen.studies.cruise import published_point, published_residuals

FT, LBF = 0.3048, 4.4482216


def test_the_transcribed_trim_leaves_the_residuals_the_spec_prints() -> None:
    """V' = +0.348 ft/s^2, gamma' = -3.69e-4 rad/s, Q' = +0.0193 rad/s^2 at alpha = theta =
    1.5153 deg, Phi = 0.2514, delta_e = 11.4635 deg: the transcription of every coefficient
    and conversion, to the digits the spec prints."""
    model = load_model("parker")
    (published,) = model.definition.published_trims
    point = published_point(model, published)
    assert np.degrees([point.theta, point.delta_e]) == pytest.approx([1.5153, 11.4635], abs=1e-12)
    r = published_residuals(model, published)
    assert r["V"] / FT == pytest.approx(0.348, abs=5e-4)
    assert r["gamma"] == pytest.approx(-3.69e-4, abs=5e-7)
    assert r["Q"] == pytest.approx(0.0193, abs=5e-5)


def test_the_cruise_point_has_the_dynamic_pressure_of_2000_psf() -> None:
    t = load("parker").constants
    qbar = 0.5 * t.rho0 * t.V0**2  # at h = h_ref
    assert t.h0 == t.h_ref and qbar / (LBF / FT**2) == pytest.approx(2000.0, abs=0.05)


def test_the_design_model_differs_from_the_plant_only_by_the_elevators_lift_and_drag() -> None:
    """Equal x' at delta_e = 0; with delta_e, only V' and gamma' (lift and drag) differ."""
    plant, design = load_model("parker"), load_model("parker-design")
    rng = np.random.default_rng(3)
    x = trim(*plant.definition.operating_point, model=plant).state + rng.normal(0, 0.01, (50, 7))
    u = np.column_stack([rng.uniform(0.1, 1, 50), np.zeros(50)])
    p = rng.uniform(-0.2, 0.2, 6)
    np.testing.assert_array_equal(plant.dynamics(x, u, p), design.dynamics(x, u, p))
    u[:, 1] = rng.uniform(-0.3, 0.3, 50)
    differ = np.any(plant.dynamics(x, u, p) != design.dynamics(x, u, p), axis=0)
    names = plant.definition.state_names
    assert [n for n, d in zip(names, differ) if d] == ["V", "gamma"]


def test_the_design_models_decoupling_determinant_is_the_spec_formula() -> None:
    """det B = wn^2 (dT/dPhi) c_e qbar S cbar cos(gamma) (cos(a) dL/da + sin(a) dD/da + T)
    / (m^2 I_yy), at points around the design trim (nominal model)."""
    model = load_model("parker-design")
    t = model.definition.constants
    a_, b = t.aero, t.thrust
    rng = np.random.default_rng(5)
    x = trim(*model.definition.operating_point, model=model).state + rng.normal(
        0, [10, 100, 0.02, 0.02, 0.01, 0.05, 0.1], (30, 7))
    V, h, gamma, theta, _, Phi, _ = x.T
    alpha = theta - gamma
    qS = 0.5 * t.rho0 * np.exp(-(h - t.h_ref) / t.h_scale) * V**2 * t.S0
    dT = b.b1 * alpha**3 + b.b3 * alpha**2 + b.b5 * alpha + b.b7
    T = ((b.b1 * Phi + b.b2) * alpha**3 + (b.b3 * Phi + b.b4) * alpha**2
         + (b.b5 * Phi + b.b6) * alpha + b.b7 * Phi + b.b8)
    dL, dD = qS * a_.CL_alpha, qS * (2 * a_.CD_alpha2 * alpha + a_.CD_alpha)
    expected = (t.wn**2 * dT * a_.ce * qS * t.cbar0 * np.cos(gamma)
                * (np.cos(alpha) * dL + np.sin(alpha) * dD + T) / (t.m0**2 * t.Iyy0))
    np.testing.assert_allclose(np.linalg.det(model.lie(x).B), expected, rtol=1e-9)


def test_the_plants_decoupling_matrix_is_singular_and_the_design_models_is_not() -> None:
    """Plant: V of degree 1 and h of 2 (the derivation verifies them), Phi_c in neither row;
    design model: degrees 3 and 4 and B nonsingular at its trim."""
    plant, design = derive(load("parker")), derive(load("parker-design"))
    assert [t.relative_degree for t in plant.towers] == [1, 2]
    assert [t.relative_degree for t in design.towers] == [3, 4]
    assert plant.input_matrix[:, 0].nnz() == 0 and not plant.model.affine
    assert design.model.affine
    model = load_model("parker-design")
    B = model.lie(trim(*model.definition.operating_point, model=model).state).B
    assert abs(np.linalg.det(B)) > 1e-3 * np.prod(np.linalg.norm(B, axis=1))


@pytest.mark.parametrize("argv", [["ahv_codegen.sim", "--model", "parker"],
                                  ["ahv_codegen.fmu", "--model", "parker", "--fmus", "controller"]])
def test_the_plant_as_a_loop_model_is_one_line_exit_2_saying_why(argv: list[str], tmp_path) -> None:
    done = subprocess.run([sys.executable, "-m", *argv, "--out", str(tmp_path / "out")],
                          capture_output=True, text=True, cwd=tmp_path)
    lines = done.stderr.strip().splitlines()
    assert done.returncode == 2 and len(lines) == 1, done.stderr
    assert "decoupling matrix of (V, h) is singular" in lines[0] and "Phi_c" in lines[0], lines
    assert not (tmp_path / "out").exists()


def test_cruise_prints_the_rigid_trim_beside_the_transcribed_one() -> None:
    done = subprocess.run([sys.executable, "-m", "ahv_codegen.cruise", "--model", "parker"],
                          capture_output=True, text=True, check=True)
    model = load_model("parker")
    point = trim(*model.definition.operating_point, model=model)
    thetas = [float(line.split("=")[1].split()[0]) for line in done.stdout.splitlines()
              if line.strip().startswith("theta ")]
    (published,) = model.definition.published_trims
    assert thetas == pytest.approx([point.theta, published_point(model, published).theta],
                                   rel=1e-9)
    assert f"gamma' = {published_residuals(model, published)['gamma']:.4g} rad/s" in done.stdout
    assert "at u = 0 (the model is not control-affine)" in done.stdout
