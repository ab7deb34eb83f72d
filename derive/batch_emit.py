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


#: CasADi operations on vectors of lanes ({p}_vd, GCC/Clang vector extensions: each work slot a
#: local vector the compiler keeps in registers), each as CasADi's printer writes it for one
#: casadi_real applied to every lane: the same IEEE operation, so each lane's bits are the
#: scalar code's. Comparisons and logic give 1.0 or 0.0 as the scalar int-to-double does; fmin and
#: fmax are compare and select, for ordered operands what the C library's fmin / fmax return
#: (x86-64 glibc's minsd / maxsd: the second operand on a tie, so the sign of a zero too), the
#: other operand when one is a NaN. "{p}" is the model's prefix.
_BINARY = {ca.OP_ADD: "({0}+{1})", ca.OP_SUB: "({0}-{1})", ca.OP_MUL: "({0}*{1})",
           ca.OP_DIV: "({0}/{1})", ca.OP_LT: "{P}_TRUTH({0}<{1})", ca.OP_LE: "{P}_TRUTH({0}<={1})",
           ca.OP_EQ: "{P}_TRUTH({0}=={1})", ca.OP_NE: "{P}_TRUTH({0}!={1})",
           ca.OP_AND: "{P}_TRUTH(({0}!=0)&({1}!=0))", ca.OP_OR: "{P}_TRUTH(({0}!=0)|({1}!=0))",
           ca.OP_IF_ELSE_ZERO: "{p}_vsel({0}!=0,{1},{P}_SPLAT(0.))",
           ca.OP_FMIN: "{p}_vsel(({0}<{1})|({1}!={1}),{0},{1})",
           ca.OP_FMAX: "{p}_vsel(({0}>{1})|({1}!={1}),{0},{1})"}
_UNARY = {ca.OP_ASSIGN: "{0}", ca.OP_NEG: "(-{0})", ca.OP_NOT: "{P}_TRUTH({0}==0)",
          ca.OP_SQ: "({0}*{0})", ca.OP_TWICE: "(2.*{0})", ca.OP_INV: "(1./{0})",
          ca.OP_FABS: "{p}_vabs({0})"}
#: Operations without a vector form: (the C library's function, its arity), called on each lane.
_PER_LANE = {ca.OP_POW: ("pow", 2), ca.OP_CONSTPOW: ("pow", 2), ca.OP_ATAN2: ("atan2", 2),
             ca.OP_COPYSIGN: ("copysign", 2), ca.OP_FMOD: ("fmod", 2), ca.OP_HYPOT: ("hypot", 2),
             **{op: (fn, 1) for op, fn in (
                 (ca.OP_EXP, "exp"), (ca.OP_LOG, "log"), (ca.OP_SQRT, "sqrt"), (ca.OP_TAN, "tan"),
                 (ca.OP_ATAN, "atan"), (ca.OP_ASIN, "asin"), (ca.OP_ACOS, "acos"),
                 (ca.OP_TANH, "tanh"), (ca.OP_SINH, "sinh"), (ca.OP_COSH, "cosh"),
                 (ca.OP_FLOOR, "floor"), (ca.OP_CEIL, "ceil"), (ca.OP_ERF, "erf"),
                 (ca.OP_LOG1P, "log1p"), (ca.OP_EXPM1, "expm1"))}}
#: Per-lane operations the compiler inlines as one instruction a lane (-fno-math-errno): their
#: helpers are inlined too; the others are calls, kept out of line so that the stage around them
#: saves its vector registers once per operation, not once per lane.
_INLINE = {"sqrt", "floor", "ceil", "copysign"}


def per_lane_helpers(calls: set[tuple[str, int]], prefix: str) -> str:
    """<prefix>_lanes_<fn>: the C library's fn on every lane of a vector, for the calls used."""
    p, P = prefix, prefix.upper()
    out = []
    for fn, arity in sorted(calls):
        params = ", ".join(f"{p}_vd {a}" for a in "xy"[:arity])
        args = ", ".join(f"{a}[l]" for a in "xy"[:arity])
        call = f"{fn}({args})"
        if fn in _INLINE:
            attribute = "static inline"
        else:  # a lane with the arguments of the lane before takes its result (a pure function)
            attribute = "__attribute__((noinline)) static"
            same = " && ".join(f"{P}_SAME({a}, l)" for a in "xy"[:arity])
            call = f"{same} ? r[l - 1] : {call}"
        out += [f"{attribute} {p}_vd {p}_lanes_{fn}({params}) {{", f"  {p}_vd r;", "  int l;",
                f"  for (l = 0; l < {P}_VW; ++l) r[l] = {call};", "  return r;", "}", ""]
    return "\n".join(out)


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


def lanewise_function(f: ca.Function, name: str, prefix: str = DEFAULT_MODEL.prefix,
                      calls: set[tuple[str, int]] | None = None) -> str:
    """f's instructions as a C function over L lanes: inputs and outputs are arrays [nnz][L]
    (element i of lane l at i * L + l); the lanes go in chunks of <P>_VW, every instruction one
    vector operation on local vectors, in CasADi's order.

    Inputs are loaded where they are used and constants written into the operation that uses
    them (both exact), so a work vector w<j> holds only computed values. An operation without a
    vector form calls <prefix>_lanes_<libm function> (per_lane_helpers); `calls` collects them."""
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
        return f"w{j}"

    calls = set() if calls is None else calls

    for k in range(f.n_instructions()):
        op = f.instruction_id(k)
        if op == ca.OP_INPUT:
            (out,) = f.instruction_output(k)
            i, nz = f.instruction_input(k)
            known[out] = f"{p}_vload(arg{i} + {nz} * {lanes} + c)"
            continue
        if op == ca.OP_CONST:
            (out,) = f.instruction_output(k)
            known[out] = f"{P}_SPLAT({_literal(f.instruction_constant(k))})"
            continue
        if op == ca.OP_OUTPUT:
            (src,) = f.instruction_input(k)
            i, nz = f.instruction_output(k)
            lines.append(f"    {p}_vstore(res{i} + {nz} * {lanes} + c, {operand(src)});")
            continue
        (out,) = f.instruction_output(k)
        ins = [operand(j) for j in f.instruction_input(k)]
        known.pop(out, None)
        used.add(out)
        if op in _TRIG:  # polynomial on every lane (vectorised), libm where it does not apply
            lines.append(f"    w{out} = {p}_clb_{_TRIG[op]}({ins[0]});")
        elif op in _PER_LANE and len(ins) == _PER_LANE[op][1]:
            calls.add(_PER_LANE[op])
            lines.append(f"    w{out} = {p}_lanes_{_PER_LANE[op][0]}({', '.join(ins)});")
        elif op in _BINARY and len(ins) == 2:
            lines.append(f"    w{out} = {_BINARY[op].format(*ins, p=p, P=P)};")
        elif op in _UNARY and len(ins) >= 1:
            lines.append(f"    w{out} = {_UNARY[op].format(ins[0], p=p, P=P)};")
        else:
            raise UnsupportedOperation(f"{f.name()}: operation {op} (instruction {k}) has no "
                                       "lane-wise C in derive/batch_emit.py")
    args = [f"const casadi_real* {P}_RESTRICT arg{i}" for i in range(f.n_in())]
    args += [f"casadi_real* {P}_RESTRICT res{i}" for i in range(f.n_out())]
    decl = [f"w{j}" for j in sorted(used) if j < n_w]
    head = [f"/* {f.name()}, lane-wise: the {f.n_instructions()} instructions of CasADi's "
            f"{f.name()} */",
            f"static void {name}({', '.join(args)}) {{", "  int c;"]
    for start in range(0, len(decl), 10):
        head.append(f"  {p}_vd " + ", ".join(decl[start:start + 10]) + ";")
    head.append(f"  for (c = 0; c < {lanes}; c += {P}_VW) {{")
    return "\n".join(head + lines + ["  }", "}"])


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
    nets = len(net_names(loop.model))
    return dict(lanes=lanes, width=vector_width(lanes), exp_width=EXP_LANES, n_head=_n_head(loop), n_dots=3 * nets, n_factors=2 * nets,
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
