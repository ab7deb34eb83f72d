"""The export folder for a flight computer, its builds, the processor-in-the-loop runs and the
resource report (docs/embedded.md)."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ahv_codegen.cli import entry
from ahv_codegen.compiled.params import run_inputs, structure_of
from ahv_codegen.core import scenario as scenarios
from ahv_codegen.core.paths import GENERATED_DIR
from ahv_codegen.derive.loop_layout import controller_param_layout, default_structure
from ahv_codegen.embedded.export import STACK_BUDGET, prepare
from ahv_codegen.embedded.targets import CROSS, TARGETS
from ahv_codegen.sim.simulate import start_trim

NUMBER = r"(-?[0-9.]+(?:e[-+]?\d+)?|-?inf|nan)"


def header_values(folder: Path) -> tuple[np.ndarray, dict[str, int], np.ndarray]:
    """(P, the named offsets, x0) as the C files of an export state them."""
    source = (folder / "ahv_ctrl_params.c").read_text()
    array = re.search(r"ahv_ctrl_params\[AHV_CP_SIZE\] = \{(.*?)\};", source, re.S)[1]
    P = np.array([float(m) for m in re.findall(rf"^\s*{NUMBER},? /\*", array, re.M)])
    x0 = re.search(r"ahv_ctrl_x0\[AHV_CTRL_N_X\] = \{(.*?)\};", source, re.S)[1]
    offsets = {m[1]: int(m[2]) for m in re.finditer(r"#define (AHV_PARAM_\w+) (\d+)",
                                                    (folder / "ahv_ctrl_params.h").read_text())}
    return P, offsets, np.array([float(m) for m in re.findall(rf"^\s*{NUMBER},? /\*", x0, re.M)])


def export(tmp_path: Path, *args: str) -> Path:
    out = tmp_path / "export"
    assert entry("export")(["--out", str(out), *args]) == 0
    return out


@pytest.mark.parametrize("controller", ["rbf-dsc", "dsc", "rbf-dsc-robust"])
def test_exported_parameters_are_the_sims(tmp_path: Path, controller: str) -> None:
    out = export(tmp_path, "--controller", controller)
    s = scenarios.load("paper", {"controller": controller})
    point = start_trim(s)
    inputs = run_inputs(s, point.state, point.input)  # what the sim's compiled loop gets
    layout = controller_param_layout(structure_of(s))
    P, offsets, x0 = header_values(out)
    assert P.shape == (layout.size,)
    np.testing.assert_array_equal(P, inputs.P[:layout.size])
    np.testing.assert_array_equal(x0, point.state)
    assert len(offsets) == layout.size and sorted(offsets.values()) == list(range(layout.size))
    for f in layout.fields:  # each field's first entry named at the layout's offset
        first = [m for m in offsets if m == f"AHV_PARAM_{f.name.upper()}"
                 or m.startswith(f"AHV_PARAM_{f.name.upper()}_")]
        assert min(offsets[m] for m in first) == layout.offsets[f.name], f.name
    header = (out / "ahv_controller.h").read_text()
    if controller == "rbf-dsc-robust":  # its estimator and observer are in the controller's C
        assert "AHV_CP_EST_RATE" in header and "AHV_CS_X_OBS" in header
    else:
        assert (out / "ahv_controller.c").read_bytes() == (GENERATED_DIR / "ahv_controller.c").read_bytes()


def test_the_readme_says_how_set_points_change(tmp_path: Path) -> None:
    text = (export(tmp_path) / "README.md").read_text()
    assert "## Calling sequence" in text and "ahv_ctrl_init(arg, res, 0, 0, 0)" in text
    assert "## Set-points at run time" in text and "AHV_PARAM_Z_OP_" in text


def _make(folder: Path, *args: str) -> str:
    done = subprocess.run(["make", "-s", *args], cwd=folder, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    return done.stdout


@pytest.mark.slow
def test_the_export_builds_alone_native_and_cross(tmp_path: Path) -> None:
    """Copied elsewhere, the folder builds with its own Makefile (and CMake), natively and for
    every cross target, and the demo prints the same line everywhere."""
    elsewhere = tmp_path / "elsewhere" / "controller"
    shutil.copytree(export(tmp_path), elsewhere)
    shutil.rmtree(tmp_path / "export")
    lines = {t: _make(elsewhere, f"TARGET={t}", "all", "run") for t in TARGETS}
    assert len(set(lines.values())) == 1 and lines["native"].startswith("u "), lines
    for t in TARGETS:
        assert (elsewhere / "build" / t / "libahv_ctrl.a").exists()
    tight = subprocess.run(["make", "-s", "STACK_BUDGET=1024", "B=build/tight",
                            "build/tight/ahv_controller.o"], cwd=elsewhere, capture_output=True,
                           text=True)  # the budget is enforced: a step's frame is over 2 KB
    assert tight.returncode != 0 and "stack usage" in tight.stderr
    if shutil.which("cmake"):
        for toolchain in ([], ["-DCMAKE_TOOLCHAIN_FILE=cmake/aarch64.cmake"]):
            build = elsewhere / f"cmake-{len(toolchain)}"
            subprocess.run(["cmake", "-S", ".", "-B", str(build), *toolchain], cwd=elsewhere,
                           check=True, capture_output=True)
            subprocess.run(["cmake", "--build", str(build)], check=True, capture_output=True)
            assert (build / "ahv_ctrl_demo").exists()


@pytest.mark.slow
@pytest.mark.parametrize("target", CROSS)
def test_pil_is_bit_identical_to_the_host(target: str) -> None:
    from ahv_codegen.embedded.pil import run_pil

    r = run_pil(target, scenarios.load("paper"), 20.0)
    assert r.identical, r.first_difference
    assert r.steps == 20000
    # and the loop is the sim's: the same plant and controller, rounding apart
    assert r.max_dev_sim["V"] < 1e-6 and r.max_dev_sim["h"] < 1e-6, r.max_dev_sim


@pytest.mark.slow
def test_pil_flies_the_robust_controller() -> None:
    from ahv_codegen.embedded.pil import run_pil

    r = run_pil("aarch64", scenarios.load("paper", {"controller": "rbf-dsc-robust"}), 20.0)
    assert r.identical, r.first_difference
    assert r.max_dev_sim["V"] < 1e-6 and r.max_dev_sim["h"] < 1e-6, r.max_dev_sim


@pytest.mark.slow
def test_resource_report() -> None:
    from ahv_codegen.embedded.resources import measure, table

    r = measure(prepare(scenarios.load("paper")), ("native", "cortex-m7"))
    m7 = {f.own_math: f for f in r.footprints if f.target == "cortex-m7"}
    assert "exp" in m7[False].libm and "exp" not in m7[True].libm  # the own exp replaces libm's
    assert "fma" not in m7[True].libm  # an instruction on the M7's FPU, not newlib's
    for f in r.footprints:
        assert 0 < f.stack <= 2 * STACK_BUDGET and f.text > 0, f
        assert f.stack_path[0] == "ahv_ctrl_step"
    text = table(r)
    assert text.count("| cortex-m7 |") == 2 and "Instructions per step" in text


def _cli(*args: str, env: dict | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", *args], capture_output=True, text=True,
                          env=env)


def test_unknown_target_is_one_line_exit_2() -> None:
    done = _cli("ahv_codegen.pil", "--target", "x86")
    assert done.returncode == 2 and done.stderr.count("\n") == 1
    assert "unknown target 'x86'" in done.stderr and "cortex-m7" in done.stderr


def test_a_scenario_the_controller_cannot_export_is_one_line_exit_2(tmp_path: Path) -> None:
    lagged = tmp_path / "lagged.toml"
    lagged.write_text("[actuators]\ndelta_e_bandwidth = 50.0\n")
    out = tmp_path / "out"
    done = _cli("ahv_codegen.export", "--scenario", str(lagged), "--controller",
                "rbf-dsc-robust", "--out", str(out))
    assert done.returncode == 2 and done.stderr.count("\n") == 1, done.stderr
    assert "cannot export" in done.stderr and "delta_e_bandwidth" in done.stderr
    assert not out.exists()  # nothing half-written
    done = _cli("ahv_codegen.pil", "--target", "aarch64", "--scenario", str(lagged))
    assert done.returncode == 2 and "the PIL plant is the ideal loop" in done.stderr


def test_a_missing_cross_tool_names_its_package(tmp_path: Path) -> None:
    bin_dir = tmp_path / "bin"  # make and a native compiler, no cross tools
    bin_dir.mkdir()
    for tool in ("make", "cc"):
        os.symlink(shutil.which(tool), bin_dir / tool)
    env = dict(os.environ, PATH=str(bin_dir))
    for target, package in (("cortex-m7", "gcc-arm-none-eabi"), ("aarch64", "gcc-aarch64-linux-gnu")):
        done = _cli("ahv_codegen.pil", "--target", target, env=env)
        assert done.returncode == 1 and done.stderr.count("\n") == 1, done.stderr
        assert f"apt-get install {package}" in done.stderr


def test_the_default_structure_is_the_committed_controller() -> None:
    e = prepare(scenarios.load("paper"))
    assert e.structure == default_structure(e.model)


@pytest.mark.slow
def test_static_analysis_of_the_export(tmp_path: Path) -> None:
    """cppcheck (warning, style, portability) and clang-tidy (clang-analyzer, cert) find nothing
    in the controller and the project's own files; every MISRA finding in the project's own
    files is a justified one (docs/embedded.md lists them)."""
    from ahv_codegen.embedded.analysis import clang_tidy, cppcheck, kind, unjustified

    out = export(tmp_path)
    (out / "own_math_probe.c").write_text(  # the own exp, sin, cos alone (the wrapper: slow)
        '#include "ahv_own_math.h"\ndouble probe(double x);\ndouble probe(double x) {\n'
        "  return ahv_cl_exp(x) + ahv_cl_exp_estrin(x) + ahv_cl_sin(x) + ahv_cl_cos(x);\n}\n")
    own = ["ahv_ctrl_params.c", "ahv_ctrl_demo.c", "own_math_probe.c", "cortex-m7/start.c",
           *sorted(str(p.relative_to(out)) for p in (out / "pil").glob("*.c"))]
    assert cppcheck(out, ["ahv_controller.c", *own], "--enable=warning,style,portability") == []
    assert clang_tidy(out, ["ahv_controller.c", "ahv_controller_own_math.c", *own]) == []
    misra = cppcheck(out, own, "--addon=misra")
    assert any(kind(f.file, "ahv") == "harness" for f in misra)  # the addon ran
    assert unjustified(misra, "ahv") == []
