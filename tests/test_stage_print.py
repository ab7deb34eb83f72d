"""The stage printer (derive/stage_print.py) on a Function holding every kind of operation it
rewrites or prints: its scalar C and its lane-wise C give the same bits on every input, NaN,
infinities, signed zeros, ties, subnormals and angles beyond pi/4 included, in every lane; and both
are CasADi's own values of the Function to a few roundings on well-conditioned inputs. The
rewrites themselves are checked on the rewritten list (shared reciprocals, constant reciprocals,
fused products), so a printer that stopped rewriting fails here too."""

from __future__ import annotations

import math
import subprocess
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from ahv_codegen.compiled.build import compiler_command, default_flags
from ahv_codegen.derive.math_constants import math_constants
from ahv_codegen.derive.render import environment
from ahv_codegen.derive.stage_print import (lanewise_function, per_lane_helpers, rewrite,
                                            scalar_function)

LANES = 8
N_IN = 6


def _function() -> ca.Function:
    x = ca.SX.sym("x", N_IN)
    d = x[0] + x[1]  # a denominator of two divisions
    outputs = [
        x[2] / d, x[3] / d,  # one reciprocal
        x[4] / 3.0, x[5] / 0.25,  # constant denominators
        x[0] * x[1] + x[2], x[3] - x[4] * x[5], x[4] * x[5] - x[0], x[1] * x[1] + x[3],  # fma
        ca.if_else(x[0] < x[1], x[2], x[3]), ca.if_else(x[2] <= x[3], x[4] * 2.0, -x[5]),
        ca.fmin(x[0], x[1]), ca.fmax(x[2], x[3]), ca.fmin(x[4], 0.0),
        ca.logic_and(x[0] > 0, x[1] != x[2]), ca.logic_or(x[3] == x[4], ca.logic_not(x[5])),
        ca.fabs(x[5]), ca.sqrt(ca.fabs(x[2]) + x[3]), ca.exp(x[0]), ca.exp(-x[4] * x[4]),
        ca.sin(x[1]), ca.cos(x[2]), ca.atan2(x[3], x[4]), x[0] ** 3, 1.0 / x[5], x[2] / x[4],
    ]
    return ca.Function("stage_probe", [x], [ca.vertcat(*outputs)])


HARNESS = """
#include <stdio.h>
#include <math.h>
#if defined(__AVX__) || defined(__AVX512F__)
#include <immintrin.h>
#endif
#include <stdint.h>
#include <string.h>
#define casadi_real double
#define T_RESTRICT restrict
#define T_LANES {lanes}
{fast_math}
{lanes_c}
{helpers}
{scalar}
{lanewise}
int main(void) {{
  double x[{n_in} * T_LANES], xl[{n_in} * T_LANES], y[{n_out}], yl[{n_out} * T_LANES];
  int i, l, n = 0;
  while (scanf("%la", &x[n]) == 1) ++n;
  for (l = 0; l < T_LANES; ++l)
    for (i = 0; i < {n_in}; ++i) xl[i * T_LANES + l] = x[l * {n_in} + i];
  t_lanes(xl, yl);
  for (l = 0; l < T_LANES; ++l) {{
    t_scalar(x + l * {n_in}, y);
    for (i = 0; i < {n_out}; ++i) printf("%a %a\\n", y[i], yl[i * T_LANES + l]);
  }}
  return 0;
}}
"""


@pytest.fixture(scope="module")
def probe(tmp_path_factory: pytest.TempPathFactory) -> Path:
    f = _function()
    math_values = math_constants()
    env = environment()
    calls: set[tuple[str, int]] = set()
    lanewise = lanewise_function(f, "t_lanes", "t", calls)
    text = HARNESS.format(
        lanes=LANES, n_in=N_IN, n_out=f.nnz_out(0),
        fast_math=env.get_template("fast_math.c.j2").render(prefix="t", math=math_values),
        lanes_c=env.get_template("lanes.c.j2").render(prefix="t", PREFIX="T", width=LANES,
                                                      math=math_values),
        helpers=per_lane_helpers(calls, "t"), scalar=scalar_function(f, "t_scalar", "t"),
        lanewise=lanewise)
    folder = tmp_path_factory.mktemp("stage_print")
    (folder / "probe.c").write_text(text)
    strict = ["-std=c99", "-pedantic", "-Wall", "-Wextra", "-Werror", "-Wno-unused-parameter",
              "-Wno-unused-function"]
    flags = [f for f in default_flags() if f not in ("-shared", "-fPIC")]
    done = subprocess.run([*compiler_command(), *flags, *strict, str(folder / "probe.c"), "-o",
                           str(folder / "probe"), "-lm"], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    return folder / "probe"


def _run(probe: Path, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Scalar and lane results, [row][output], of LANES input rows."""
    assert rows.shape == (LANES, N_IN)
    done = subprocess.run([str(probe)], input=" ".join(float(v).hex() for v in rows.ravel()),
                          capture_output=True, text=True, check=True)
    pairs = np.array([[float.fromhex(v) for v in line.split()] for line in done.stdout.splitlines()])
    return pairs[:, 0].reshape(LANES, -1), pairs[:, 1].reshape(LANES, -1)


EDGES = [0.0, -0.0, 1.0, -1.0, math.nan, math.inf, -math.inf, 5e-324, -5e-324, 1e-310, 1e300,
         -1e300, 0.7853981633974483, 0.7853981633974484, 3.0, -100.5, 140.7, 27.0, 745.2, -745.2]


def _edge_batches() -> list[np.ndarray]:
    rng = np.random.default_rng(5)
    batches = []
    for _ in range(40):
        rows = rng.choice(EDGES, size=(LANES, N_IN))
        rows[::3, 1] = rows[::3, 0]  # ties for the comparisons, fmin, fmax
        rows[1::4, 3] = -rows[1::4, 2]
        batches.append(rows)
    return batches


def test_scalar_and_lanes_give_the_same_bits_on_every_input(probe: Path) -> None:
    checked = 0
    for rows in _edge_batches():
        scalar, lanes = _run(probe, rows)
        same = (scalar.view(np.int64) == lanes.view(np.int64)) | (np.isnan(scalar) & np.isnan(lanes))
        assert same.all(), (rows[np.nonzero(~same)[0][0]], np.nonzero(~same))
        checked += scalar.size
    assert checked > 5000


def test_both_are_casadis_values_to_a_few_roundings(probe: Path) -> None:
    f = _function()
    rng = np.random.default_rng(9)
    for _ in range(20):
        rows = rng.uniform(0.5, 2.0, (LANES, N_IN)) * rng.choice([-1.0, 1.0], (LANES, N_IN))
        rows[:, 3] = np.abs(rows[:, 3]) + 3.0  # sqrt(|x2| + x3) of a positive number
        scalar, lanes = _run(probe, rows)
        exact = np.array([np.asarray(f(r)).ravel() for r in rows])
        np.testing.assert_array_equal(scalar, lanes)
        np.testing.assert_allclose(scalar, exact, rtol=1e-14, atol=1e-15)


def test_the_rewrites_are_made() -> None:
    stage = rewrite(_function())
    ops = [n.op for n in stage.nodes]
    assert ops.count(ca.OP_DIV) == 1  # only x2 / x4: its denominator used once, not a constant
    assert ops.count(ca.OP_INV) == 2  # the shared 1/(x0 + x1), and 1/x5 itself
    assert ops.count("fma") == 4
    constants = {a[1] for n in stage.nodes if n.op == ca.OP_MUL for a in n.args if a[0] == "c"}
    assert {1.0 / 3.0, 4.0} <= constants
