"""The closed loop's layouts, names and emitted identifiers come from the model definition."""

from __future__ import annotations

import re
from dataclasses import replace

import pytest

from ahv_codegen.derive.loop_layout import loop_names
from ahv_codegen.derive.loop_layout import (DEFAULT_STRUCTURE, Structure, channel_state_names,
                                            default_structure,
                                            controller_param_layout, loop_state_layout,
                                            net_inputs, net_names, run_layout, status_texts)
from ahv_codegen.derive.model_def import Limit, ModelDefinitionError, Output
from ahv_codegen.derive.models import DEFAULT_MODEL, load
from ahv_codegen.core.paths import GENERATED_DIR


def test_nets_follow_each_output_chain() -> None:
    # net 1 of a chain reads its first state, net k >= 2 states k-2 and k-1 (seed eq. 7)
    assert net_inputs(DEFAULT_MODEL) == ((0,), (0, 1), (1, 2), (3,), (3, 4), (4, 5), (5, 6))
    short = replace(DEFAULT_MODEL, name="short", outputs=(Output("V", 2, "velocity", "v"),
                                                          Output("h", 3, "altitude", "h")))
    assert net_names(short) == ("v1", "v2", "h1", "h2", "h3")
    assert net_inputs(short) == ((0,), (0, 1), (2,), (2, 3), (3, 4))
    assert channel_state_names(short) == ("V", "V_d1", "h", "h_d1", "h_d2")
    s = Structure(centres=(9, 25, 9, 25, 25))
    params = controller_param_layout(s, model=short)
    assert (params.sizes["c_v"], params.sizes["tau_h"], params.sizes["z_op"]) == (2, 2, 5)
    assert loop_state_layout(s, model=short).sizes["filters_v"] == 1
    with pytest.raises(ValueError, match="5 positive counts"):
        loop_state_layout(DEFAULT_STRUCTURE, model=short)
    # the default structure follows the nets: 9 centres on one input, a 5 x 5 grid on two
    assert default_structure(short) == s and default_structure(DEFAULT_MODEL) == DEFAULT_STRUCTURE


def test_a_model_the_design_cannot_fly_is_refused_in_one_line() -> None:
    one = replace(DEFAULT_MODEL, name="one", outputs=DEFAULT_MODEL.outputs[:1])
    with pytest.raises(ModelDefinitionError, match=r"needs as many outputs as inputs \(1 to 3\); "
                                                   "model 'one' has 1 outputs and 2 inputs"):
        loop_state_layout(Structure(centres=(9, 25, 25)), model=one)
    with pytest.raises(ModelDefinitionError, match="has no loop"):
        loop_state_layout(DEFAULT_STRUCTURE, model=replace(DEFAULT_MODEL, loop=None))


def test_run_vector_and_status_follow_the_envelope() -> None:
    fields = [f.name for f in run_layout(DEFAULT_MODEL).fields]
    assert fields[5:8] == [limit.field for limit in DEFAULT_MODEL.envelope if limit.field]
    extra = Limit("gamma", "abs", 6, "|gamma| above limit", "gamma_max", "|gamma| limit [rad]")
    wider = replace(DEFAULT_MODEL, envelope=(extra, *DEFAULT_MODEL.envelope))
    layout = run_layout(wider)
    assert layout.fields[5].name == "gamma_max" and layout.size == run_layout().size + 1
    assert status_texts(wider)[6] == "|gamma| above limit"
    assert list(status_texts(wider)) == sorted(status_texts(wider))


def test_every_emitted_identifier_carries_the_model_prefix() -> None:
    curved = load("curved")
    names = loop_names(curved)
    assert (names.step, names.closed_loop, names.PREFIX) == (
        "ahv_curved_cl_step", "ahv_curved_closed_loop", "AHV_CURVED")
    folder = GENERATED_DIR / curved.name
    assert f"int {names.rollout}(" in (folder / f"{names.closed_loop}.h").read_text()
    assert f"int {names.ctrl_step}(" in (folder / f"{names.controller}.h").read_text()
    for basename in (names.closed_loop, names.controller):
        for suffix in (".c", ".h"):
            text = (folder / f"{basename}{suffix}").read_text()
            assert not re.search(r"\bahv_(cl|clb|ctrl|rbf)_|\bAHV_(CL|XI|P|RUN|CS|CP|RBF)_",
                                 text), basename + suffix
