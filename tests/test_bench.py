"""`python -m ahv_codegen.bench` runs all four ways and writes every key the speed issue names
(a smoke test on tiny horizons: the suite never times anything)."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

KEYS = ("compiled_us_per_step", "percall_us_per_step", "numpy_us_per_step", "vm_us_per_step",
        "percall_over_compiled", "numpy_over_compiled", "vm_over_compiled", "n_instructions",
        "n_exp", "compiled_ns_per_op", "sim_cli_seconds", "generate_from_clean_seconds",
        "runs_per_second_1_worker", "runs_per_second_2_workers", "conditions_us_per_step",
        "conditions_over_compiled", "long_run_sliced_seconds", "long_run_one_call_seconds",
        "sliced_over_one_call", "long_run_sliced_same_library_seconds",
        "sliced_default_library_over_one_call", "long_run_slices", "slice_call_us",
        "campaign_runs_per_second", "campaign_scalar_runs_per_second",
        "lanes", "batched_run_step_ns", "batched_over_scalar", "batched_over_scalar_least",
        "batched_over_scalar_most")


@pytest.mark.slow
def test_bench_writes_every_number_and_consistent_ratios(tmp_path: Path) -> None:
    out = tmp_path / "sub" / "bench.json"
    done = subprocess.run([sys.executable, "-m", "ahv_codegen.bench", "--json", str(out),
                           "--repeats", "1", "--short-steps", "20", "--numpy-steps", "20",
                           "--parallel-runs", "2", "--long-seconds", "250"], capture_output=True,
                          text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    result = json.loads(out.read_text())
    assert all(math.isfinite(result[k]) and result[k] > 0 for k in KEYS)
    a = result["compiled_us_per_step"]
    assert result["percall_over_compiled"] == pytest.approx(result["percall_us_per_step"] / a)
    assert result["numpy_over_compiled"] == pytest.approx(result["numpy_us_per_step"] / a)
    assert result["conditions_over_compiled"] == pytest.approx(result["conditions_us_per_step"] / a)
    assert result["compiled_ns_per_op"] == pytest.approx(a * 1e3 / result["n_instructions"])
    assert result["n_exp"] < result["n_instructions"]
    assert result["batched_over_scalar"] == pytest.approx(
        result["compiled_us_per_step"] * 1e3 / result["batched_run_step_ns"])
    # one round: the ratio of the medians is that round's ratio
    assert result["batched_over_scalar_least"] == pytest.approx(result["batched_over_scalar"])
    assert result["batched_over_scalar_most"] == pytest.approx(result["batched_over_scalar"])
    assert result["sliced_over_one_call"] == pytest.approx(
        result["long_run_sliced_same_library_seconds"] / result["long_run_one_call_seconds"])
    assert "(a) compiled rollout" in done.stdout and "x (a)" in done.stdout


@pytest.mark.parametrize("args", [["--repeats", "0"], ["--repeats", "abc"],
                                  ["--numpy-steps", "-3"], ["--json", "{tmp}"],
                                  ["--json", "{tmp}/file/bench.json"]])
def test_bad_arguments_are_one_line_and_exit_2(tmp_path: Path, args: list[str]) -> None:
    (tmp_path / "file").write_text("")
    args = [a.format(tmp=tmp_path) for a in args]
    done = subprocess.run([sys.executable, "-m", "ahv_codegen.bench", *args],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 2 and len(done.stderr.strip().splitlines()) == 1, done.stderr
    assert args[0] in done.stderr and "Traceback" not in done.stderr
    assert done.stdout == "" and sorted(p.name for p in tmp_path.iterdir()) == ["file"]


@pytest.mark.parametrize("failure", ["build", "write"])
def test_a_toolchain_or_write_failure_is_one_line_and_exit_1(tmp_path: Path, monkeypatch,
                                                             capsys, failure: str) -> None:
    """A compiler that refuses (BuildError) or a --json file that cannot be written (WriteError,
    after the minute of measuring) is one line, exit 1, not a traceback."""
    from ahv_codegen.cli import bench as bench_cli
    from ahv_codegen.studies import bench
    from ahv_codegen.compiled.build import BuildError

    def measure(*args) -> dict:
        if failure == "build":
            raise BuildError("cc: not found\nsecond line")
        return {"n_exp": 1}

    target = tmp_path / "gone" / "bench.json"
    monkeypatch.setattr(bench, "measure", measure)
    monkeypatch.setattr(bench, "table", lambda result: "the table")
    monkeypatch.setattr(bench_cli, "_json_target_error", lambda path: None)  # the write fails
    assert bench_cli.main(["--json", str(target)]) == 1
    captured = capsys.readouterr()
    err = captured.err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: "), err
    if failure == "build":
        assert err[0] == "error: cc: not found" and captured.out == ""
    else:
        assert str(target) in err[0] and "No such file or directory" in err[0], err
        assert captured.out == "the table\n" and not target.parent.exists()
