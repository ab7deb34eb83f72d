"""ahv oracle --corners: corners of one model share a solve (their compiled dynamics agree), the
bound is the single-corner oracle's, the ratio the controller's own window rms over it, a
rerun solves nothing again, a failed run is a controller's worst corner whatever the ratios
(its bad input: tests/test_oracle.py)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from ahv_codegen.cli.oracle import main as oracle
from ahv_codegen.cli.sim import main as sim
from ahv_codegen.compiled.model import load_model
from ahv_codegen.core.errors import InputError
from ahv_codegen.derive.models import DEFAULT_MODEL
from ahv_codegen.studies import oracle_corners
from ahv_codegen.studies.points import corner_signs

#: The recovery window of the quick checks [s]: the sweep's machinery, not its 20 s numbers.
SHORT = 0.5


def test_corners_of_one_model_share_a_solve() -> None:
    """At Delta 0.2 the AHV's 64 corners are solved as 48 plants (S and rho enter as their
    product): a corner and the representative whose solve it takes have the same dynamics at
    any state and input."""
    model, delta = DEFAULT_MODEL, 0.2
    rep = oracle_corners.representatives(range(64), delta, model)
    assert len(set(rep.values())) == 48 and all(rep[r] == r for r in rep.values())
    compiled = load_model("ahv")
    rng = np.random.default_rng(3)
    for _ in range(3):
        x = np.array([4600.0, 33500.0, 0.01, 0.05, 0.01, 0.3, 0.01]) * (1 + 0.1 * rng.random(7))
        u = np.array([0.2, 0.1]) * (1 + rng.random(2))

        def xdot(k: int) -> np.ndarray:
            return compiled.dynamics(x, u, delta * np.array(corner_signs(k, model.n_params)))

        for k, r in rep.items():
            np.testing.assert_allclose(xdot(k), xdot(r), rtol=1e-12, err_msg=f"corner {k}")
            if k != r:
                assert not np.allclose(xdot(k), xdot(k ^ 1), rtol=1e-9), k  # c_e is seen


def test_the_sweep_is_the_oracles_bound_and_the_controllers_ratio(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Over a 0.5 s recovery window: corners 8 and 16 (S and rho swapped) share a solve, the
    bound of corner 27 is `ahv oracle --corner 27` over the same window, the ratio is the rms_h
    of `ahv sim` stopped at the window's end over it; a rerun solves nothing and gives the
    same table."""
    from ahv_codegen.oracle import recovery

    monkeypatch.setattr(recovery, "RECOVERY", SHORT)
    controller, cache = "rbf-dsc-robust", tmp_path / "corners"
    table = oracle_corners.corner_table("paper", 0.2, [8, 16, 27], [controller], cache, 1)
    assert sorted(p.name for p in cache.iterdir()) == ["c27.json", "c8.json"]
    rows = {r["corner"]: r for r in table["corners"]}
    assert rows[16]["same_as"] == 8 and rows[16]["bound"] == rows[8]["bound"]

    t0 = 80.0
    out = tmp_path / "single"
    assert oracle(["--corner", "27", "--window", str(t0), str(t0 + SHORT), "--out", str(out),
                   "--quiet"]) == 0
    direct = json.loads((out / "oracle.json").read_text())
    for key in ("cost", "rms_V", "rms_h"):
        assert rows[27]["bound"][key] == pytest.approx(direct[key], rel=1e-9), key
    flown = tmp_path / "run"
    signs = ", ".join(f"{s:g}" for s in corner_signs(27, DEFAULT_MODEL.n_params))
    scen = tmp_path / "corner27.toml"
    scen.write_text(f"[uncertainty]\ndelta = 0.2\nsigns = [{signs}]\n")
    assert sim(["--controller", controller, "--scenario", str(scen), "--t-final",
                str(t0 + SHORT), "--out", str(flown), "--quiet"]) == 0
    run = json.loads((flown / "metrics.json").read_text())
    assert rows[27]["ratios"][controller]["h"] == pytest.approx(
        run["rms_h_after"] / direct["rms_h"], rel=1e-9)

    def solve_again(job: tuple) -> dict:
        raise AssertionError(f"solved again: {job}")

    monkeypatch.setattr(oracle_corners, "_solve", solve_again)
    assert oracle_corners.corner_table("paper", 0.2, [8, 16, 27], [controller], cache,
                                       1) == table

    (cache / "c8.json").write_text("{not json")
    with pytest.raises(InputError, match="c8.json: not a kept solve"):
        oracle_corners.corner_table("paper", 0.2, [8], [controller], cache, 1)


def test_a_failed_solve_is_not_kept(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A failed solve is in the table (no bound) but not in the cache: a rerun tries it again."""
    monkeypatch.setattr(oracle_corners, "_solve", lambda job: {
        "corner": job[2], "status": "failed", "ipopt_status": "Maximum_Iterations_Exceeded",
        "iterations": 500, "solve_seconds": 1.0})
    monkeypatch.setattr(oracle_corners, "fly", lambda spec, delta, corners, cs: {
        c: {k: {"status": "ok", "rms_V_after": 0.01, "rms_h_after": 0.1} for k in corners}
        for c in cs})
    table = oracle_corners.corner_table("paper", 0.2, [3], ["rbf-dsc"], tmp_path / "c", 1)
    assert table["worst"]["rbf-dsc"]["h"]["unbounded"] == 1
    assert not (tmp_path / "c").exists()


def _row(corner: int, status: str, rms_h: float, bound: str = "optimal",
         divergence: float | None = None) -> dict:
    run = {"status": status, "rms_V_after": 0.01, "rms_h_after": rms_h,
           "divergence": None if divergence is None else {"time": divergence}}
    b = {"status": bound, "rms_V": 0.01, "rms_h": 0.1, "cost": 0.0101, "outputs": ["V", "h"],
         "weights": [1.0, 1.0]} if bound == "optimal" else {"status": bound}
    return {"corner": corner, "runs": {"c": run},
            "ratios": {"c": oracle_corners.ratios(run, b, DEFAULT_MODEL)}, "bound": b,
            "below_bound": ["c"] if oracle_corners.below_bound(run, b) else []}


def test_a_failed_run_is_the_worst_corner_whatever_the_ratios() -> None:
    """A diverged run ranks above a finished one with a ratio of 1e6 (the earliest divergence
    first), a lost one too; without a failure the largest ratio is the worst; a corner without
    a bound is counted, never compared."""
    finished = [_row(1, "ok", 1e5), _row(2, "oscillating", 2.0), _row(3, "ok", 0.5,
                                                                      bound="infeasible")]
    table = {"corners": finished + [_row(4, "diverged", 0.1, divergence=90.0),
                                    _row(5, "diverged", 0.1, divergence=85.0)]}
    w = oracle_corners.worst(table, "c", "h")
    assert (w["corner"], w["status"], w["ratio"], w["failed"], w["unbounded"]) == (
        5, "diverged", None, 2, 1)
    w = oracle_corners.worst({"corners": finished + [_row(6, "lost", 0.1)]}, "c", "h")
    assert (w["corner"], w["status"], w["failed"]) == (6, "lost", 1)
    w = oracle_corners.worst({"corners": finished}, "c", "h")
    assert (w["corner"], w["ratio"], w["unbounded"], w["below_bound"]) == (
        1, pytest.approx(1e6), 1, 0)
    w = oracle_corners.worst({"corners": finished + [_row(7, "ok", 0.05)]}, "c", "h")
    assert w["below_bound"] == 1  # its cost 0.0026 against the bound's 0.0101


def test_gather_hands_each_result_over_as_it_arrives() -> None:
    """The sweep keeps each solve as it ends (a stopped sweep keeps them): gather's each sees
    every result once, and its return is still in the items' order."""
    from concurrent.futures import ThreadPoolExecutor

    from ahv_codegen.studies.pool import gather

    seen: list[int] = []
    with ThreadPoolExecutor(2) as pool:
        out = gather(pool, lambda k: k * k, range(7), seen.append)
    assert out == [k * k for k in range(7)] and sorted(seen) == out
