"""Trim of the compiled model: derive's Newton (`derive/trim_solve.py`) over the emitted
residual and Jacobian, the loaded default model when none is given."""

from __future__ import annotations

import numpy as np

from ..derive.trim_solve import TrimError, TrimPoint, condition_text, solve_trim
from ..compiled.model import CompiledModel, load_model

__all__ = ["TrimError", "TrimPoint", "condition_text", "trim"]


def trim(*conditions: float, p: np.ndarray | None = None,
         model: CompiledModel | None = None) -> TrimPoint:
    """Solve the model's trim residual = 0 at the given conditions (the AHV: V, h) for the
    unknowns (alpha, eta, delta_e)."""
    from .simulate import held_signals  # (simulate imports this module)

    model = model or load_model()
    with held_signals():  # CasADi runs Python's handler inside a call and drops what it raises
        return solve_trim(*conditions, model=model, p=p)
