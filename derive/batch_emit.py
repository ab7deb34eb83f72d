"""Emission of the lane-batched rollout: L independent runs of one Structure advanced in lockstep.

The closed loop's CasADi stages (ahv_cl_terms, ahv_cl_advance, ahv_cl_log) are printed again,
instruction by instruction from each Function's own instruction list, as loops over lanes on
arrays [n][L] (one loop per instruction, the compiler turns each into vector operations): the
same operations in the same order as CasADi's scalar C, so every lane computes what the scalar
rollout computes. The RBF kernel and the driver are templates/batch_rollout.c.j2, the scalar
kernel and driver written lane-wise. Nothing of the controller is written by hand here.

The text is a pure function of the structure, the lane count and the sources, generated on
demand into the build cache (ahv_codegen.batch) under a hash of all of them.
"""

from __future__ import annotations

import casadi as ca

from .controller import ClosedLoop
from .loop_emit import _n_head, driver_values, kernel_values
from .loop_layout import Structure, net_names
from .render import render
from .terms import derive
from .model_def import ModelDefinition
from .models import DEFAULT_MODEL


#: CasADi operations and their C, as CasADi's printer writes them for casadi_real (sin and cos
#: go to the closed loop's own, as in the scalar loop: loop_emit.libm_calls_to_fast_math; "{p}"
#: is the model's prefix).
_BINARY = {ca.OP_ADD: "({0}+{1})", ca.OP_SUB: "({0}-{1})", ca.OP_MUL: "({0}*{1})",
           ca.OP_DIV: "({0}/{1})", ca.OP_LT: "({0}<{1})", ca.OP_LE: "({0}<={1})",
           ca.OP_EQ: "({0}=={1})", ca.OP_NE: "({0}!={1})", ca.OP_AND: "({0}&&{1})",
           ca.OP_OR: "({0}||{1})", ca.OP_IF_ELSE_ZERO: "({0}?{1}:0)",
           # fmin and fmax as compare and select (vectorised): for ordered operands what the C
           # library's fmin / fmax return (x86-64 glibc's minsd / maxsd: the second operand on
           # a tie, so the sign of a zero too), the other operand when one is a NaN
           ca.OP_FMIN: "(({0}<{1}||{1}!={1})?{0}:{1})", ca.OP_FMAX: "(({0}>{1}||{1}!={1})?{0}:{1})",
           ca.OP_POW: "pow({0},{1})", ca.OP_CONSTPOW: "pow({0},{1})",
           ca.OP_ATAN2: "atan2({0},{1})", ca.OP_COPYSIGN: "copysign({0},{1})",
           ca.OP_FMOD: "fmod({0},{1})", ca.OP_HYPOT: "hypot({0},{1})"}
_UNARY = {ca.OP_ASSIGN: "{0}", ca.OP_NEG: "(-{0})", ca.OP_NOT: "(!{0})", ca.OP_SQ: "({0}*{0})",
          ca.OP_TWICE: "(2.*{0})", ca.OP_INV: "(1./{0})", ca.OP_EXP: "exp({0})",
          ca.OP_LOG: "log({0})", ca.OP_SQRT: "sqrt({0})", ca.OP_FABS: "fabs({0})",
          ca.OP_SIN: "{p}_cl_sin({0})", ca.OP_COS: "{p}_cl_cos({0})", ca.OP_TAN: "tan({0})",
          ca.OP_ATAN: "atan({0})", ca.OP_ASIN: "asin({0})", ca.OP_ACOS: "acos({0})",
          ca.OP_TANH: "tanh({0})", ca.OP_SINH: "sinh({0})", ca.OP_COSH: "cosh({0})",
          ca.OP_FLOOR: "floor({0})", ca.OP_CEIL: "ceil({0})", ca.OP_ERF: "erf({0})",
          ca.OP_LOG1P: "log1p({0})", ca.OP_EXPM1: "expm1({0})"}


class UnsupportedOperation(ValueError):
    """A Function holds an operation this printer has no lane-wise C for."""


def _literal(value: float) -> str:
    """An exact C99 literal of a double (hex float; infinities and NaN through <math.h>)."""
    if value != value:
        return "NAN"
    if value in (float("inf"), float("-inf")):
        return "INFINITY" if value > 0 else "(-INFINITY)"
    text = float(value).hex()
    return f"({text})" if value < 0 else text


#: Sines and cosines: <prefix>_cl_sin / _cos of templates/fast_math.c.j2, as their branch-free
#: polynomial over all lanes, then those functions (libm) for the lanes outside its range.
_TRIG = {ca.OP_SIN: "sin", ca.OP_COS: "cos"}


def lanewise_function(f: ca.Function, name: str, prefix: str = DEFAULT_MODEL.prefix) -> str:
    """f's instructions as a C function over L lanes: inputs and outputs are arrays [nnz][L]
    (element i of lane l at i * AHV_LANES + l), one lane loop per operation, in CasADi's order.

    Inputs are read where they are used and constants written into the operation that uses
    them (both exact), so a work variable w<j>[L] holds only computed values."""
    p, P = prefix, prefix.upper()
    lanes = f"{P}_LANES"
    n_w = f.sz_w()
    used: set[int] = set()
    lines: list[str] = []
    known: dict[int, str] = {}  # work index -> expression (an input element or a constant)

    def operand(j: int) -> str:
        if j in known:
            return known[j]
        used.add(j)
        return f"w{j}[l]"

    for k in range(f.n_instructions()):
        op = f.instruction_id(k)
        if op == ca.OP_INPUT:
            (out,) = f.instruction_output(k)
            i, nz = f.instruction_input(k)
            known[out] = f"arg{i}[{nz} * {lanes} + l]"
            continue
        if op == ca.OP_CONST:
            (out,) = f.instruction_output(k)
            known[out] = _literal(f.instruction_constant(k))
            continue
        if op == ca.OP_OUTPUT:
            (src,) = f.instruction_input(k)
            i, nz = f.instruction_output(k)
            lines.append(f"  for (l = 0; l < {lanes}; ++l) res{i}[{nz} * {lanes} + l] = "
                         f"{operand(src)};")
            continue
        (out,) = f.instruction_output(k)
        if op in _TRIG:  # polynomial on every lane (vectorised), libm where it does not apply
            lines.append(f"  for (l = 0; l < {lanes}; ++l) t[l] = "
                         f"{operand(f.instruction_input(k)[0])};")
            known.pop(out, None)
            used.add(out)
            name_ = _TRIG[op]
            lines.append(f"  for (l = 0; l < {lanes}; ++l) w{out}[l] = {p}_clb_{name_}_poly(t[l]);")
            lines.append(f"  for (l = 0; l < {lanes}; ++l) if ({P}_CLB_OUTSIDE(t[l])) "
                         f"w{out}[l] = {p}_cl_{name_}(t[l]);")
            continue
        text = _expression(f, k, operand, p)
        known.pop(out, None)
        used.add(out)
        lines.append(f"  for (l = 0; l < {lanes}; ++l) w{out}[l] = {text};")
    args = [f"const casadi_real* {P}_RESTRICT arg{i}" for i in range(f.n_in())]
    args += [f"casadi_real* {P}_RESTRICT res{i}" for i in range(f.n_out())]
    decl = [f"w{j}[{lanes}]" for j in sorted(used) if j < n_w]
    head = [f"/* {f.name()}, lane-wise: the {f.n_instructions()} instructions of CasADi's "
            f"{f.name()} */",
            f"static void {name}({', '.join(args)}) {{", "  int l;",
            f"  casadi_real t[{lanes}]; /* the argument of a sine or cosine */"]
    for start in range(0, len(decl), 10):
        head.append("  casadi_real " + ", ".join(decl[start:start + 10]) + ";")
    return "\n".join(head + lines + ["}"])


def _expression(f: ca.Function, k: int, operand, prefix: str) -> str:
    op, ins = f.instruction_id(k), f.instruction_input(k)
    if op in _BINARY and len(ins) == 2:
        return _BINARY[op].format(operand(ins[0]), operand(ins[1]))
    if op in _UNARY and len(ins) >= 1:
        return _UNARY[op].format(operand(ins[0]), p=prefix)
    raise UnsupportedOperation(f"{f.name()}: operation {op} (instruction {k}) has no "
                               "lane-wise C in derive/batch_emit.py")


def batch_values(loop: ClosedLoop, lanes: int) -> dict:
    """What templates/batch_rollout.c.j2 needs beside the printed stages."""
    nets = len(net_names(loop.model))
    return dict(lanes=lanes, n_head=_n_head(loop), n_dots=3 * nets, n_factors=2 * nets,
                prefix=loop.model.prefix, **driver_values(loop), **kernel_values(loop))


def batch_source(structure: Structure, lanes: int, model: ModelDefinition = DEFAULT_MODEL) -> str:
    """The C text of the lane-batched rollout of structure with `lanes` lanes."""
    if not 1 <= lanes <= 64:
        raise ValueError(f"lanes must be in 1..64, got {lanes}")
    loop = ClosedLoop(derive(model), structure)
    p = model.prefix
    stages = [lanewise_function(loop.terms_function(), f"{p}_clb_terms", p),
              lanewise_function(loop.advance_function(), f"{p}_clb_advance", p),
              lanewise_function(loop.log_function(), f"{p}_clb_log", p)]
    summary = (f"the lane-batched RBF-DSC closed loop, {lanes} lanes, structure "
               f"{structure.centres} centres, {structure.log_rows} log rows "
               f"(sha256 {structure.digest()[:16]})")
    return render("batch_rollout.c.j2", language="c",
                  source="derive/ (on demand, lane-batched) and templates/",
                  table_digest=model.table_digest(), summary=summary, stages="\n\n".join(stages),
                  **batch_values(loop, lanes))
