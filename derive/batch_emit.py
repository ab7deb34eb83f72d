"""Emission of the lane-batched rollout: L independent runs of one Structure advanced in lockstep.

The closed loop's CasADi stages (ahv_cl_terms, ahv_cl_advance, ahv_cl_log) are printed from
each Function's own instruction list by derive/stage_print.py, over lanes on arrays [n][L]: the
operations of the scalar rollout's stages (the same printer, one run wide) in the same order, so
every lane computes what the scalar rollout computes. The RBF kernel and the driver are
templates/batch_rollout.c.j2, the scalar kernel and driver written lane-wise. Nothing of the
controller is written by hand here.

The text is a pure function of the structure, the lane count and the sources, generated on
demand into the build cache (ahv_codegen.compiled.batch_library) under a hash of all of them.
"""

from __future__ import annotations

from .closed_loop import ClosedLoop
from .loop_emit import driver_values, kernel_values
from .loop_layout import Structure
from .render import render
from .stage_print import lanewise_function, per_lane_helpers
from .terms import derive
from .model_def import ModelDefinition
from .models import DEFAULT_MODEL


#: The most lanes one vector holds: a batch's lanes go through the stages in chunks of this many
#: (fewer when it does not divide the lane count).
VECTOR_LANES = 8


#: Values per call of the batched exp of the Gaussian factors.
EXP_LANES = 8


def vector_width(lanes: int) -> int:
    """Lanes per vector: the largest power of two dividing `lanes`, at most VECTOR_LANES."""
    width = 1
    while width < VECTOR_LANES and lanes % (2 * width) == 0:
        width *= 2
    return width


def batch_values(loop: ClosedLoop, lanes: int) -> dict:
    """What templates/batch_rollout.c.j2 needs beside the printed stages."""
    return dict(lanes=lanes, width=vector_width(lanes), exp_width=EXP_LANES,
                prefix=loop.model.prefix, **driver_values(loop), **kernel_values(loop))


def batch_source(structure: Structure, lanes: int, model: ModelDefinition = DEFAULT_MODEL) -> str:
    """The C text of the lane-batched rollout of structure with `lanes` lanes."""
    if not 1 <= lanes <= 64:
        raise ValueError(f"lanes must be in 1..64, got {lanes}")
    loop = ClosedLoop(derive(model), structure)
    p = model.prefix
    calls: set[tuple[str, int]] = set()
    stages = [lanewise_function(loop.terms_function(), f"{p}_clb_terms", p, calls),
              lanewise_function(loop.advance_function(), f"{p}_clb_advance", p, calls),
              lanewise_function(loop.log_function(), f"{p}_clb_log", p, calls)]
    stages.insert(0, per_lane_helpers(calls, p))
    summary = (f"the lane-batched RBF-DSC closed loop, {lanes} lanes, structure "
               f"{structure.centres} centres, {structure.log_rows} log rows "
               f"(sha256 {structure.digest()[:16]})")
    return render("batch_rollout.c.j2", language="c",
                  source="derive/ (on demand, lane-batched) and templates/",
                  table_digest=model.table_digest(), summary=summary, stages="\n\n".join(stages),
                  **batch_values(loop, lanes))
