"""The shooting interval's values and exact derivatives as compiled C, and the NLP's sparse
Jacobian and Hessian of the Lagrangian assembled from them.

CasADi's own derivatives of the mapped interval are correct but evaluated by its virtual machine
and, for the Hessian, by colouring over the whole NLP (about twice the interval's variables in
directions, each a pass over every step): a 20 s window at dt = 1 ms took minutes. Here the
interval's Jacobian and the Hessian of its part of the Lagrangian (with respect to its own 11
variables) are derived once in SX, emitted by CasADi's code generator, compiled into the build
cache (keyed by the source's hash, like every other library) and placed into the NLP's sparsity
by constant sparse matrices. The derivatives are CasADi's, exact; only where they are evaluated
changes.
"""

from __future__ import annotations

import functools
import hashlib
from dataclasses import dataclass

import casadi as ca

from ..compiled.build import LibrarySpec, ensure_library
from ..derive.model_def import ModelDefinition

#: The interval's functions are large straight-line code (5 MB of C, the Hessian 130,000 lines):
#: at -O1 gcc's register allocator spends minutes on the Hessian of Parker's vehicle (its values
#: live across hundreds of sin/cos calls that clobber every vector register), 4 times the
#: AHV's; -Og skips the passes that make that costly and compiles either in about half a
#: minute of CPU, its code as fast as -O1's. Neither level reorders or fuses floating-point
#: operations (-ffp-contract=off explicit: clang contracts by default), so the values are
#: -O1's bit for bit (docs/oracle.md, "The parker build").
FLAGS = ("-Og", "-ffp-contract=off", "-fno-math-errno", "-fPIC", "-shared", "-std=c99")
NAMES = ("local", "local_grad", "local_jac", "local_hess")


@dataclass(frozen=True)
class LocalFunctions:
    """casadi.external handles on one interval's values, the gradient of its cost, its
    Jacobian and its Lagrangian Hessian (the library also holds CasADi's adj1_local, so that
    nlpsol can differentiate the values where it wants to, e.g. for its final multipliers)."""

    local: ca.Function  # (v, P, D, R, W) -> (r, c)
    grad: ca.Function  # (v, P, D, R, W) -> (c, dc/dv)
    jac: ca.Function  # (v, P, D, R, W) -> (dr/dv, dc/dv)
    hess: ca.Function  # (v, P, D, R, W, lam, sigma) -> d2 (sigma c + lam' r) / dv2


def local_sx(shooting: ca.Function) -> tuple[ca.Function, ...]:
    """The three SX functions of the shooting function (x, ua, ub, P, D, R, W) -> (x_end,
    limited, cost), its variables v = [x; ua; ub] stacked and its constraint outputs r =
    [x_end; vec(limited)]."""
    n_x, n_u = shooting.size1_in(0), shooting.size1_in(1)
    v = ca.SX.sym("v", n_x + 2 * n_u)
    rest = [ca.SX.sym(shooting.name_in(i), *shooting.sparsity_in(i).shape) for i in range(3, 7)]
    x_end, limited, cost = shooting(v[:n_x], v[n_x:n_x + n_u], v[n_x + n_u:], *rest)
    r = ca.vertcat(x_end, ca.vec(limited))
    lam, sigma = ca.SX.sym("lam", r.shape[0]), ca.SX.sym("sigma")
    lagrangian = sigma * cost + ca.dot(lam, r)
    hess = ca.densify(ca.hessian(lagrangian, v)[0])
    return (ca.Function("local", [v, *rest], [r, cost]),
            ca.Function("local_grad", [v, *rest], [cost, ca.densify(ca.gradient(cost, v))]),
            ca.Function("local_jac", [v, *rest], [ca.densify(ca.jacobian(r, v)),
                                                  ca.densify(ca.gradient(cost, v))]),
            ca.Function("local_hess", [v, *rest, lam, sigma], [hess]))


@functools.lru_cache(maxsize=8)
def local_functions(model: ModelDefinition, plant: ModelDefinition, dt: float, m: int
                    ) -> LocalFunctions:
    """The compiled interval functions of plant (with model's unmodeled terms) at dt over m
    steps (built on first use)."""
    from ..compiled.sources import generated_source
    from .problem import shooting_function

    functions = local_sx(shooting_function(model, plant, dt, m))
    gen = ca.CodeGenerator("oracle_interval.c", {"with_header": False})
    for f in (*functions, functions[0].reverse(1)):
        gen.add(f)
    text = gen.dump()
    key = hashlib.sha256(text.encode() + ca.__version__.encode()).hexdigest()[:20]

    def emit(folder) -> None:
        (folder / "oracle_interval.c").write_text(text)

    source = generated_source(key, "oracle_interval.c", emit)
    library = ensure_library(LibrarySpec(stem="oracle_interval", sources=(source,), flags=FLAGS))
    return LocalFunctions(*(ca.external(name, str(library)) for name in NAMES))
