"""The closed loop's own exp (both: Horner's and Estrin's polynomial), sin and cos
(templates/fast_math.c.j2) against exact values."""

from __future__ import annotations

import math
import subprocess
from pathlib import Path

import mpmath
import numpy as np
import pytest

from ahv_codegen.compiled.build import default_flags
from ahv_codegen.core.paths import GENERATED_DIR

HARNESS = """
#include <stdio.h>
#include "ahv_closed_loop.c"
int main(int argc, char** argv) {
  double x;
  char f = argv[1][0];
  while (scanf("%la", &x) == 1)
    printf("%a\\n", f == 'e' ? ahv_cl_exp(x) : f == 'x' ? ahv_cl_exp_estrin(x)
                    : f == 's' ? ahv_cl_sin(x) : ahv_cl_cos(x));
  return 0;
}
"""
QUARTER_PI = math.pi / 4  # the double below pi/4: the polynomials' range ends there


@pytest.fixture(scope="module")
def binary(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("fast_math")
    (folder / "harness.c").write_text(HARNESS)
    flags = [f for f in default_flags() if f not in ("-shared", "-fPIC")]  # as the library is built
    done = subprocess.run(["gcc", *flags, "-I", str(GENERATED_DIR), str(folder / "harness.c"),
                           "-o", str(folder / "fast_math"), "-lm"], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    return folder / "fast_math"


def evaluate(binary: Path, function: str, xs) -> list[float]:
    done = subprocess.run([str(binary), function], input="\n".join(float(x).hex() for x in xs),
                          capture_output=True, text=True, check=True)
    return [float.fromhex(v) for v in done.stdout.split()]


def ulp_errors(xs, got, exact) -> list[float]:
    """|got - exact| in ulps of the correctly rounded result (its binade, or 2^-1074 below)."""
    errors = []
    with mpmath.workprec(200):
        for x, y in zip(xs, got):
            value = exact(mpmath.mpf(float(x)))
            nearest = float(value)
            if math.isinf(nearest) or nearest == 0.0:
                assert y == nearest, (float(x).hex(), y)
                continue
            errors.append(float(abs(mpmath.mpf(y) - value) / math.ulp(nearest)))
    return errors


def exp_points() -> np.ndarray:
    rng = np.random.default_rng(7)
    edges = [0.0, -0.0, 1e-300, -1e-300, 5e-324, math.ulp(1.0), -math.ulp(1.0), 0.5 * math.log(2),
             -0.5 * math.log(2), 709.78, 709.782712893384, 709.7827128933841, 709.79, 710.0, 711.0,
             -708.39, -708.4, -720.0, -740.0, -745.0, -745.1332191019411, -745.1332191019412,
             -745.2, -746.0, -800.0, 1e308, -1e308]
    return np.concatenate([edges, rng.uniform(-40.0, 0.0, 4000),  # the RBF features' range
                           rng.uniform(-1.0, 1.0, 2000), rng.uniform(-745.2, 709.8, 4000),
                           rng.uniform(-745.2, -708.0, 1000),  # subnormal results
                           np.arange(-1076, 1025) * math.log(2)])  # around every k


def angle_points() -> np.ndarray:
    rng = np.random.default_rng(11)
    edges = [0.0, -0.0, 5e-324, -5e-324, 1e-300, 1e-8, -1e-8, 0.04745, -0.3, QUARTER_PI,
             -QUARTER_PI, np.nextafter(QUARTER_PI, 0.0)]
    return np.concatenate([edges, rng.uniform(-QUARTER_PI, QUARTER_PI, 4000),
                           rng.uniform(-0.1, 0.1, 2000)])  # angles of attack and flight path


EXPS = pytest.mark.parametrize("exp", ["e", "x"])  # ahv_cl_exp (Horner), ahv_cl_exp_estrin


@EXPS
def test_exp_is_within_one_ulp_everywhere(binary: Path, exp: str) -> None:
    xs = exp_points()
    errors = ulp_errors(xs, evaluate(binary, exp, xs), mpmath.exp)
    assert len(errors) > 10_000 and max(errors) <= 1.0, max(errors)


@EXPS
def test_exp_of_non_finite_inputs(binary: Path, exp: str) -> None:
    got = evaluate(binary, exp, [math.inf, -math.inf, math.nan])
    assert got[0] == math.inf and got[1] == 0.0 and math.isnan(got[2])


@pytest.mark.parametrize("name, exact", [("s", mpmath.sin), ("c", mpmath.cos)])
def test_sin_and_cos_are_within_one_ulp_on_their_polynomial_range(binary: Path, name, exact) -> None:
    xs = angle_points()
    errors = ulp_errors(xs, evaluate(binary, name, xs), exact)
    assert len(errors) >= len(xs) - 2 and max(errors) <= 1.0, max(errors)  # sin(+-0) = +-0


@pytest.mark.parametrize("name, libm", [("s", math.sin), ("c", math.cos)])
def test_sin_and_cos_beyond_pi_4_are_libm(binary: Path, name, libm) -> None:
    xs = [np.nextafter(QUARTER_PI, 1.0), -np.nextafter(QUARTER_PI, 1.0), 1.0, -2.5, 100.0, 140.7,
          1e6, 1e300, math.inf, -math.inf, math.nan]
    got = evaluate(binary, name, xs)
    for x, y in zip(xs, got):
        expected = libm(x) if math.isfinite(x) else math.nan
        assert (math.isnan(y) and math.isnan(expected)) or y == expected, (x, y, expected)


def test_the_ulp_measure_catches_an_error_of_two_ulp(binary: Path) -> None:
    xs = np.random.default_rng(3).uniform(-40.0, 40.0, 300)
    spoiled = [np.nextafter(np.nextafter(y, np.inf), np.inf) for y in evaluate(binary, "e", xs)]
    assert max(ulp_errors(xs, spoiled, mpmath.exp)) > 1.0
