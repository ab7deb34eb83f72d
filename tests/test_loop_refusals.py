"""Loops the RBF-DSC design cannot fly, given as model files: each refused by `sim --model FILE`
in one line, exit 2, nothing written (not square, relative degrees above the states, B singular
at the trim, an output named like a reserved key, a mistake in the file)."""

from __future__ import annotations

from pathlib import Path

import pytest

from ahv_codegen.cli.sim import main

ARM = (Path(__file__).parent / "models" / "arm2.py").read_text()

#: B = [[y - 1]]: relative degree 1 (not identically zero), but singular at the trim y = 1
SINGULAR = '''
from ahv_codegen.derive.model_def import LoopSpec, ModelDefinition, Output, Quantity, TrimSpec


def equations(m, x, u, p, c):
    return {"y": (x.y - 1) * u.u * (1 + p.d) + x.w, "w": -x.w}


MODEL = ModelDefinition(
    name="flat", prefix="flat", summary="a model singular at its trim",
    states=(Quantity("y", "m"), Quantity("w", "m/s")), inputs=(Quantity("u", "-"),),
    params=(Quantity("d", "-"),), constants={}, equations=equations,
    outputs=(Output("y", 1, "y", "y"),),
    trim=TrimSpec(conditions=("y",), unknowns=("w",), residual=("w",), guess=(0.5,),
                  bounds=(10.0,)),
    operating_point=(1.0,),
    loop=LoopSpec(noise_states=("y",), disturbance=(), disturbance_doc="", lagged_input="u"))
'''

CASES = {
    "not square": (ARM.replace('Output("q2", 2, "elbow", "e")', ""),
                   "needs as many outputs as inputs (1 to 3); model 'arm2' has 1 outputs and 2 "
                   "inputs"),
    "degrees above the states": (ARM.replace('Output("q1", 2,', 'Output("q1", 3,'),
                                 "model 'arm2': its relative degrees sum to 5, above its 4 states"),
    "B singular at the trim": (SINGULAR, "model 'flat': B = [L_G L_f^0 y] is singular at the "
                                         "trim at y = 1 m"),  # refused at derive
    "an output named like a reserved key": (
        ARM.replace('"q2"', '"window"').replace("x.q2", "x.window"),
        "model 'arm2': its names make the scenario key track.final_window twice"),
    "a mistake in the file": (ARM.replace("def equations(", "def equations(("),
                              "model file"),
}


@pytest.mark.parametrize("case", CASES)
def test_an_unsupported_loop_is_refused_in_one_line(case: str, tmp_path: Path, capsys) -> None:
    text, expected = CASES[case]
    path = tmp_path / "arm2.py"
    path.write_text(text)
    out = tmp_path / "out"
    assert main(["--model", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and expected in err[0], err
    assert not out.exists() or list(out.iterdir()) == []


def test_the_same_file_unchanged_flies(tmp_path: Path, capsys) -> None:
    """The refusals above are of the changes: the arm itself flies (exit 0, outputs written)."""
    path = tmp_path / "arm2.py"
    path.write_text(ARM)
    out = tmp_path / "out"
    assert main(["--model", str(path), "--out", str(out), "--t-final", "2", "--quiet"]) == 0
    assert (out / "metrics.json").is_file()
