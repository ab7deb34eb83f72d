"""The emitted AHV model, compiled and loaded through casadi.external, with a numpy API.

Every function takes one point (1-D arrays) or a batch (one row per point) and returns numpy
arrays of the same leading shape. A batch is evaluated by CasADi's map over the compiled
function: one call into C for all rows.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

from .build import LibrarySpec, ensure_library
from .paths import GENERATED_DIR

MODEL_FUNCTIONS = ("ahv_dynamics", "ahv_lie", "ahv_mismatch", "ahv_trim_residual",
                   "ahv_trim_jacobian", "ahv_dynamics_jac_p")
N_STATE, N_INPUT, N_PARAM = 7, 2, 6


@dataclass(frozen=True)
class LieTerms:
    """Channel states and exact feedback-linearisation terms at one point or a batch."""

    yv: np.ndarray  # (..., 3) V, V', V''
    yh: np.ndarray  # (..., 4) h, h', h'', h'''
    f: np.ndarray  # (..., 2) f_v, f_h
    B: np.ndarray  # (..., 2, 2) [[b11, b12], [b21, b22]]


def _rows(value: np.ndarray | None, width: int, name: str, batch: int | None) -> np.ndarray:
    """value as a float array of shape (batch, width); None means zeros."""
    if value is None:
        return np.zeros((batch or 1, width))
    arr = np.asarray(value, dtype=float)
    if arr.shape[-1:] != (width,) or arr.ndim > 2:
        raise ValueError(f"{name} must have shape ({width},) or (N, {width}), got {arr.shape}")
    return arr.reshape(-1, width)


class CompiledModel:
    """casadi.external handles on one compiled copy of generated/ahv_model.c."""

    def __init__(self, library: Path) -> None:
        self.library = library
        self._functions = {name: ca.external(name, str(library)) for name in MODEL_FUNCTIONS}

    def function(self, name: str) -> ca.Function:
        return self._functions[name]

    def _call(self, name: str, *args: np.ndarray) -> list[np.ndarray]:
        """Evaluate name on row-stacked arguments; returns outputs with one row per point."""
        n = max(a.shape[0] for a in args)
        args = tuple(np.broadcast_to(a, (n, a.shape[1])) for a in args)
        fn = self._functions[name]
        if n > 1:
            fn = fn.map(n)
        out = fn.call([ca.DM(a.T) for a in args])
        return [np.asarray(o.full()).T.reshape(n, -1) for o in out]

    def dynamics(self, x, u, p=None) -> np.ndarray:
        """x' for states x (7), inputs u (2), uncertainties p (6, default nominal)."""
        xs, us = _rows(x, N_STATE, "x", None), _rows(u, N_INPUT, "u", None)
        (xdot,) = self._call("ahv_dynamics", xs, us, _rows(p, N_PARAM, "p", 1))
        return xdot[0] if np.ndim(x) == 1 and np.ndim(u) == 1 else xdot

    def lie(self, x, p=None) -> LieTerms:
        """Channel states, f = (f_v, f_h) and B at states x."""
        xs = _rows(x, N_STATE, "x", None)
        yv, yh, f, B = self._call("ahv_lie", xs, _rows(p, N_PARAM, "p", 1))
        B = B.reshape(-1, 2, 2).transpose(0, 2, 1)  # CasADi stores B column-major
        if np.ndim(x) == 1:
            return LieTerms(yv[0], yh[0], f[0], B[0])
        return LieTerms(yv, yh, f, B)

    def jac_p(self, x, u, p=None) -> np.ndarray:
        """d x' / d p (7 x 6, or N x 7 x 6 for N states) at states x, inputs u, uncertainties p
        (default nominal)."""
        xs, us = _rows(x, N_STATE, "x", None), _rows(u, N_INPUT, "u", None)
        (J,) = self._call("ahv_dynamics_jac_p", xs, us, _rows(p, N_PARAM, "p", 1))
        J = J.reshape(-1, N_PARAM, N_STATE).transpose(0, 2, 1)  # CasADi stores J column-major
        return J[0] if np.ndim(x) == 1 and np.ndim(u) == 1 else J

    def mismatch(self, x, u, p) -> tuple[np.ndarray, np.ndarray]:
        """Exact uncertainty terms (f_v1..3, f_h1..4): true minus nominal channel derivatives."""
        dv, dh = self._call("ahv_mismatch", _rows(x, N_STATE, "x", None),
                            _rows(u, N_INPUT, "u", None), _rows(p, N_PARAM, "p", 1))
        if np.ndim(x) == 1 and np.ndim(u) == 1:
            return dv[0], dh[0]
        return dv, dh


def model_library_spec() -> LibrarySpec:
    return LibrarySpec(stem="ahv_model", sources=(GENERATED_DIR / "ahv_model.c",))


@functools.lru_cache(maxsize=1)
def load_model() -> CompiledModel:
    """The compiled model, built into the cache on first use."""
    return CompiledModel(ensure_library(model_library_spec()))
