"""An emitted model, compiled and loaded through casadi.external, with a numpy API.

Every function takes one point (1-D arrays) or a batch (one row per point) and returns numpy
arrays of the same leading shape. A batch is evaluated by CasADi's map over the compiled
function: one call into C for all rows. Sizes and names come from the model definition.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

from .build import LibrarySpec, ensure_library
from ..derive.model_def import ModelDefinition
from ..derive.models import DEFAULT, load
from .sources import model_source

#: The emitted functions, without the model's prefix (prefix_dynamics, ...).
MODEL_FUNCTIONS = ("dynamics", "lie", "mismatch", "trim_residual", "trim_jacobian",
                   "dynamics_jac_p")


@dataclass(frozen=True)
class LieTerms:
    """Channel states and exact feedback-linearisation terms at one point or a batch."""

    chains: tuple[np.ndarray, ...]  # per output (..., r_i): its chain (the AHV: V, V', V''; h...)
    f: np.ndarray  # (..., n_y) drift terms (f_v, f_h)
    B: np.ndarray  # (..., n_y, n_u) [[b11, b12], [b21, b22]]

    @property
    def yv(self) -> np.ndarray:
        """The first output's chain (the AHV: velocity)."""
        return self.chains[0]

    @property
    def yh(self) -> np.ndarray:
        """The second output's chain (the AHV: altitude)."""
        return self.chains[1]


def _rows(value: np.ndarray | None, width: int, name: str, batch: int | None) -> np.ndarray:
    """value as a float array of shape (batch, width); None means zeros."""
    if value is None:
        return np.zeros((batch or 1, width))
    arr = np.asarray(value, dtype=float)
    if arr.shape[-1:] != (width,) or arr.ndim > 2:
        raise ValueError(f"{name} must have shape ({width},) or (N, {width}), got {arr.shape}")
    return arr.reshape(-1, width)


class CompiledModel:
    """casadi.external handles on one compiled copy of a model's prefix_model.c."""

    def __init__(self, library: Path, definition: ModelDefinition) -> None:
        self.library = library
        self.definition = definition
        self.n_state, self.n_input = definition.n_states, definition.n_inputs
        self.n_param = definition.n_params
        self._functions = {name: ca.external(f"{definition.prefix}_{name}", str(library))
                           for name in MODEL_FUNCTIONS}

    def function(self, name: str) -> ca.Function:
        """The emitted function name, given without the prefix ("lie" for ahv_lie)."""
        return self._functions[name]

    def _call(self, name: str, **named: np.ndarray) -> list[np.ndarray]:
        """Evaluate name on row-stacked arguments (one row, or one per point: a batch of another
        length is a ValueError naming the argument); returns outputs with one row per point."""
        n = max(a.shape[0] for a in named.values())
        for arg, a in named.items():
            if a.shape[0] not in (1, n):
                raise ValueError(f"{arg} has {a.shape[0]} rows where the batch has {n}: give one "
                                 f"row or {n}")
        args = tuple(np.broadcast_to(a, (n, a.shape[1])) for a in named.values())
        fn = self._functions[name]
        if n > 1:
            fn = fn.map(n)
        out = fn.call([ca.DM(a.T) for a in args])
        return [np.asarray(o.full()).T.reshape(n, -1) for o in out]

    def dynamics(self, x, u, p=None) -> np.ndarray:
        """x' for states x, inputs u, uncertainties p (default nominal)."""
        xs, us = _rows(x, self.n_state, "x", None), _rows(u, self.n_input, "u", None)
        (xdot,) = self._call("dynamics", x=xs, u=us, p=_rows(p, self.n_param, "p", 1))
        return xdot[0] if np.ndim(x) == 1 and np.ndim(u) == 1 else xdot

    def lie(self, x, p=None) -> LieTerms:
        """Each output's channel states, the drift terms f (the AHV: f_v, f_h) and B at x."""
        xs = _rows(x, self.n_state, "x", None)
        *chains, f, B = self._call("lie", x=xs, p=_rows(p, self.n_param, "p", 1))
        n_y = f.shape[1]
        B = B.reshape(-1, self.n_input, n_y).transpose(0, 2, 1)  # CasADi stores B column-major
        if np.ndim(x) == 1:
            return LieTerms(tuple(c[0] for c in chains), f[0], B[0])
        return LieTerms(tuple(chains), f, B)

    def jac_p(self, x, u, p=None) -> np.ndarray:
        """d x' / d p (n_x x n_p, or N x n_x x n_p for N states) at states x, inputs u,
        uncertainties p (default nominal)."""
        xs, us = _rows(x, self.n_state, "x", None), _rows(u, self.n_input, "u", None)
        (J,) = self._call("dynamics_jac_p", x=xs, u=us, p=_rows(p, self.n_param, "p", 1))
        J = J.reshape(-1, self.n_param, self.n_state).transpose(0, 2, 1)  # column-major
        return J[0] if np.ndim(x) == 1 and np.ndim(u) == 1 else J

    def mismatch(self, x, u, p) -> tuple[np.ndarray, np.ndarray]:
        """Exact uncertainty terms (the AHV: f_v1..3, f_h1..4): true minus nominal channel
        derivatives."""
        dv, dh = self._call("mismatch", x=_rows(x, self.n_state, "x", None),
                            u=_rows(u, self.n_input, "u", None), p=_rows(p, self.n_param, "p", 1))
        if np.ndim(x) == 1 and np.ndim(u) == 1:
            return dv[0], dh[0]
        return dv, dh


def model_library_spec(name: str = DEFAULT) -> LibrarySpec:
    source = model_source(name)
    return LibrarySpec(stem=source.stem, sources=(source,))


@functools.lru_cache(maxsize=8)
def load_model(name: str = DEFAULT) -> CompiledModel:
    """The compiled model (a builtin name or a model file's path), built into the cache on
    first use."""
    return CompiledModel(ensure_library(model_library_spec(name)), load(name))
