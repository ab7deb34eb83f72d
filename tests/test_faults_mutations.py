"""Changes to the code that no other test noticed (a fault probe's surviving mutations), each
with the test that tells the code from its mutant: the DSC filters' per-stage time constants,
the lower side of the estimate's box, which product of a sum the stage printer fuses, and the
margin r in the surface-gain design rule."""

from __future__ import annotations

import casadi as ca
import numpy as np

from ahv_codegen.compiled.params import run_inputs, structure_of
from ahv_codegen.core import scenario as scenarios
from ahv_codegen.core.design_rules import broken_rules
from ahv_codegen.derive.loop_layout import loop_state_layout
from ahv_codegen.derive.stage_print import scalar_function
from ahv_codegen.sim.reference_loop import initial_loop_state, run_reference
from ahv_codegen.sim.simulate import simulate


def test_each_dsc_filter_stage_runs_with_its_own_time_constant() -> None:
    """Unequal filter constants within each chain (every other test has them equal): the compiled
    loop follows the numpy reference over 20 s. A loop that filtered every stage with the chain's
    first constant differs from it by tens of times the signal."""
    s = scenarios.load("paper", {"t_final": 20.0, "uncertainty": {"t_switch": 8.0},
                                 "gains": {"tau_v": [0.02, 0.03], "tau_h": [0.02, 0.03, 0.04]}})
    compiled = simulate(s)
    inputs = run_inputs(s, compiled.trim.state, compiled.trim.input)
    xi0 = initial_loop_state(inputs.x0, inputs.u0, inputs.P, inputs.structure)
    reference = run_reference(xi0, inputs.P, inputs.structure, inputs.n_steps, inputs.k_switch,
                              record_every=inputs.log_every, noise_seed=s["noise"]["seed"])
    assert compiled.divergence is None and reference.failed is None
    ours = np.column_stack([compiled[c] for c in ("V", "h", "gamma", "alpha", "q", "eta", "eta_dot")])
    theirs = reference.states[:, :7]
    assert ours.shape == theirs.shape
    scale = np.max(np.abs(theirs), axis=0)
    assert np.all(np.max(np.abs(ours - theirs), axis=0) / scale <= 1e-9)
    scale = np.maximum(np.abs(reference.states).max(axis=0), 1e-12)  # the filters among them
    assert np.max(np.abs(compiled.final_state - reference.states[-1]) / scale) <= 1e-9


def test_the_estimate_stays_inside_the_lower_side_of_its_box() -> None:
    """A small box (0.02) and every parameter below nominal by 30 % after 5 s: the estimate runs
    into -box and is held there (without the lower clamp it goes on to about -0.3)."""
    box = 0.02
    s = scenarios.load("paper", {"controller": "rbf-dsc-robust", "t_final": 40.0,
                                 "uncertainty": {"delta": 0.3, "t_switch": 5.0, "signs": [-1.0] * 6},
                                 "robust": {"estimator_box": box}})
    r = simulate(s)
    p_hat = r.final_state[loop_state_layout(structure_of(r.scenario)).slice("p_hat")]
    assert np.all(p_hat >= -box), p_hat
    assert np.any(p_hat <= -box * (1 - 1e-12)), p_hat  # the lower side is what held it


def test_the_stage_printer_fuses_the_product_it_reads_second() -> None:
    """x*y + z*w: both products are read once; the rule (the second operand first, a + b*c)
    fuses z*w, the printed stage rounds x*y alone. Fusing the other product differs only in the
    last bit, which no tolerance of a run sees: the printed text does."""
    x = ca.SX.sym("x", 4)
    text = scalar_function(ca.Function("s", [x], [x[0] * x[1] + x[2] * x[3]]), "t_s", "t")
    body = [line.strip() for line in text.splitlines() if " = " in line]
    product, fused, out = body
    assert product.endswith(" = (arg0[0]*arg0[1]);"), text
    name = product.split(" = ")[0]
    assert fused.endswith(f" = fma(arg0[2], arg0[3], {name});"), text
    assert out == f"res0[0] = {fused.split(' = ')[0]};", text


def test_the_surface_gain_rule_includes_the_design_margin() -> None:
    """c1 >= 3/2 + r: with r = 1, c1 = 2 breaks it (it would hold without the margin), and
    c1 = 2.5 meets it."""
    def broken(c1: float) -> list[str]:
        s = scenarios.load("paper", {"gains": {"design_r": 1.0, "c_v": [c1, 4.0, 4.0],
                                               "c_h": [4.0, 4.0, 4.0, 4.0]}})
        return [line for line in broken_rules(s) if line.startswith("gains.c_v[0] ")]

    assert broken(2.0) == ["gains.c_v[0] (c1) = 2 breaks c >= 1.5 + r = 2.5"]
    assert broken(2.5) == []
