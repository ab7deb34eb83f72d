"""The emitted C under AddressSanitizer + UndefinedBehaviorSanitizer and Valgrind memcheck."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from ahv_codegen.core import scenario as scenarios
from ahv_codegen.derive.loop_layout import loop_names
from ahv_codegen.derive.loop_layout import net_names
from conftest import RUN_LAYOUT
from ahv_codegen.derive.models import DEFAULT_MODEL
from ahv_codegen.derive.render import environment
from ahv_codegen.compiled.loop_library import load_loop
from ahv_codegen.compiled.params import pack, run_inputs
from ahv_codegen.core.paths import GENERATED_DIR
from ahv_codegen.sim.trim import trim

SANITIZE = ["-fsanitize=address,undefined,float-cast-overflow", "-fno-sanitize-recover=all",
            "-fno-omit-frame-pointer", "-g", "-O1"]


def c_array(values) -> str:
    return "{" + ", ".join(repr(float(v)) for v in np.ravel(values)) + "}"


def render_harness(folder: Path) -> Path:
    point = trim(4590.288, 33528.0)
    s = scenarios.load("paper")
    inputs = run_inputs(s, point.state, point.input)
    loop = load_loop(inputs.structure)
    xi0 = np.asarray(loop.init(point.state, point.input, inputs.P)).ravel()
    names = loop_names(DEFAULT_MODEL)
    noise0 = np.resize([0.3, -1.2, 0.5, 2.0, -0.7], len(DEFAULT_MODEL.loop.noise_states))
    terms0 = np.asarray(ca.external(names.terms, str(loop.library))(xi0, inputs.P, 1.0, 1.0, np.zeros(len(noise0)))[0]).ravel()
    run = pack(RUN_LAYOUT, {"k_start": 0, "k_end": 300, "log_end": 1, "log_every": 7,
                            "k_switch": 100, "V_range": [3500, 6000], "h_range": [25000, 45000],
                            "alpha_max": 0.5, "noise_on": 1, "noise_seed": 12345, "k_final": 200,
                            "k_osc": 120, "osc_sample": 3, "osc_window": 4})
    text = environment().get_template("sanitizer_harness.c.j2").render(
        seed=20261214, x0=c_array(point.state), u0=c_array(point.input), xi0=c_array(xi0),
        n_xi=len(xi0), P=c_array(inputs.P), n_p=len(inputs.P), run=c_array(run),
        n_run=len(run), z0=c_array([point.alpha, point.eta, point.delta_e]),
        vh0=c_array([point.V, point.h]), terms0=c_array(terms0), n_terms=len(terms0),
        prefix=names.prefix, closed_loop=names.closed_loop,
        n_params=DEFAULT_MODEL.n_params, n_dots=3 * len(net_names(DEFAULT_MODEL)),
        noise0=c_array(noise0))
    path = folder / "harness.c"
    path.write_text(text)
    return path


@pytest.mark.slow
def test_generated_c_is_clean_under_asan_and_ubsan(tmp_path: Path) -> None:
    harness = render_harness(tmp_path)
    binary = tmp_path / "harness"
    compile_cmd = ["gcc", "-std=c99", *SANITIZE, "-I", str(GENERATED_DIR), str(harness),
                   str(GENERATED_DIR / "ahv_model.c"), str(GENERATED_DIR / "ahv_closed_loop.c"),
                   "-o", str(binary), "-lm"]
    built = subprocess.run(compile_cmd, capture_output=True, text=True)
    assert built.returncode == 0, built.stderr
    done = subprocess.run([str(binary)], capture_output=True, text=True, timeout=600,
                          env={"ASAN_OPTIONS": "detect_leaks=1:abort_on_error=0",
                               "UBSAN_OPTIONS": "print_stacktrace=1"})
    assert done.returncode == 0, done.stderr[-4000:]
    assert "runtime error" not in done.stderr and "AddressSanitizer" not in done.stderr
    lines = done.stdout.splitlines()
    assert len(lines) == 33
    # typical inputs give finite outputs everywhere, and no call reports an error
    for line in lines:
        if " mode 0:" in line:
            assert line.endswith("0 returned an error, 0 with non-finite outputs"), line
    # non-finite inputs propagate (NaN in, NaN out): the documented behaviour
    assert any(" mode 2:" in l and not l.endswith(" 0 with non-finite outputs") for l in lines)


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("valgrind") is None, reason="valgrind is not installed")
def test_example_program_is_clean_under_valgrind_memcheck(tmp_path: Path) -> None:
    folder = tmp_path / "generated"
    shutil.copytree(GENERATED_DIR, folder, ignore=shutil.ignore_patterns("*.py", "__pycache__"))
    subprocess.run(["make", "--no-print-directory", "ahv_example", "CFLAGS=-O1 -g -std=c99"],
                   cwd=folder, check=True, capture_output=True)
    done = subprocess.run(["valgrind", "--error-exitcode=9", "--leak-check=full",
                           "--errors-for-leak-kinds=all", str(folder / "ahv_example")],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    assert "ERROR SUMMARY: 0 errors" in done.stderr
