"""The closed loop's CasADi stages printed as C from their instruction lists, for one run (the
scalar rollout) or over lanes (the lane-batched rollout), with the same IEEE operations in the
same order in both, so that every lane of a batch computes its scalar run bit for bit.

CasADi's own printer writes each operation as it stands. This one rewrites a few, identically for
both widths, because each is cheaper and none is left to the compiler (which would rewrite vector
and scalar code differently):

- a denominator used by more than one division is inverted once and multiplied in
  (x / d -> x * (1/d)); a constant denominator becomes its reciprocal's literal;
- a product used only by one sum or difference is fused into it: fma(a, b, c), one rounding;
- exp, sin and cos are the closed loop's own (templates/fast_math.c.j2), on vectors in lanes.

Each of these changes a result by at most a rounding of its own; the loop's results are the same
to every digit the project prints (Table 5). Values are single-assignment locals (v<k> for
instruction k), so the compiler sees every dependency, and lines whose value nothing reads are
dropped.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import casadi as ca

#: Operations each width prints as one expression: "{0}", "{1}" the operands; in lanes "{p}"/"{P}"
#: the model's prefix. Comparisons in lanes are masks (all bits set or none per lane).
_ARITHMETIC = {ca.OP_ADD: "({0}+{1})", ca.OP_SUB: "({0}-{1})", ca.OP_MUL: "({0}*{1})",
               ca.OP_DIV: "({0}/{1})", ca.OP_NEG: "(-{0})", ca.OP_SQ: "({0}*{0})",
               ca.OP_TWICE: "(2.*{0})", ca.OP_INV: "(1./{0})", ca.OP_ASSIGN: "{0}"}
_COMPARE = {ca.OP_LT: "<", ca.OP_LE: "<=", ca.OP_EQ: "==", ca.OP_NE: "!="}
_LOGIC = (ca.OP_NOT, ca.OP_AND, ca.OP_OR, ca.OP_IF_ELSE_ZERO)
#: fmin / fmax as compare and select: for ordered operands what x86-64 glibc returns (minsd /
#: maxsd: the second operand on a tie, so the sign of a zero too), the other operand when one is
#: a NaN; written out, not called, in both widths.
_SELECT = {ca.OP_FMIN: "<", ca.OP_FMAX: ">"}
#: The closed loop's own functions: (scalar, lanes).
_OWN = {ca.OP_EXP: ("{p}_cl_exp_estrin", "{p}_clb_exp_estrin"), ca.OP_SIN: ("{p}_cl_sin", "{p}_clb_sin"),
        ca.OP_COS: ("{p}_cl_cos", "{p}_clb_cos")}
#: The C library's functions (name, arity); in lanes called lane by lane (see per_lane_helpers).
LIBM = {ca.OP_POW: ("pow", 2), ca.OP_CONSTPOW: ("pow", 2), ca.OP_ATAN2: ("atan2", 2),
        ca.OP_COPYSIGN: ("copysign", 2), ca.OP_FMOD: ("fmod", 2), ca.OP_HYPOT: ("hypot", 2),
        ca.OP_FABS: ("fabs", 1),
        **{op: (fn, 1) for op, fn in (
            (ca.OP_LOG, "log"), (ca.OP_SQRT, "sqrt"), (ca.OP_TAN, "tan"),
            (ca.OP_ATAN, "atan"), (ca.OP_ASIN, "asin"), (ca.OP_ACOS, "acos"),
            (ca.OP_TANH, "tanh"), (ca.OP_SINH, "sinh"), (ca.OP_COSH, "cosh"),
            (ca.OP_FLOOR, "floor"), (ca.OP_CEIL, "ceil"), (ca.OP_ERF, "erf"),
            (ca.OP_LOG1P, "log1p"), (ca.OP_EXPM1, "expm1"))}}
_PRODUCTS = (ca.OP_MUL, ca.OP_SQ)
_FMA = "fma"  # a fused multiply-add of the rewritten list


class UnsupportedOperation(ValueError):
    """A Function holds an operation this printer has no C for."""


def literal(value: float) -> str:
    """An exact C99 literal of a double (hex float; infinities and NaN through <math.h>)."""
    if value != value:
        return "NAN"
    if value in (float("inf"), float("-inf")):
        return "INFINITY" if value > 0 else "(-INFINITY)"
    text = float(value).hex()
    return f"({text})" if value < 0 else text


# the rewritten operation list --------------------------------------------------------------
Ref = tuple  # ("in", i, nz) an input element, ("c", value) a constant, ("v", k) a computed value


@dataclass
class Node:
    """One operation of the rewritten list: v<key> = op(args)."""

    key: str
    op: int | str
    args: list[Ref]
    negate: tuple[bool, ...] = ()  # fma only: which of (a, c) is negated: -a*b + c, a*b - c


@dataclass
class Stage:
    """A Function's instructions rewritten (reciprocals, constants, fused products)."""

    name: str
    n_in: int
    n_out: int
    nodes: list[Node] = field(default_factory=list)
    outputs: list[tuple[int, int, Ref]] = field(default_factory=list)  # (output, nz, value)


def rewrite(f: ca.Function) -> Stage:
    """f's instruction list as a Stage: the rewrites of the module docstring, nothing else."""
    slot: dict[int, Ref] = {}  # work index -> the value it holds now
    instructions: list[tuple[int, int, list[Ref]]] = []  # (k, op, args)
    stage = Stage(f.name(), f.n_in(), f.n_out())
    for k in range(f.n_instructions()):
        op = f.instruction_id(k)
        if op == ca.OP_INPUT:
            (out,) = f.instruction_output(k)
            slot[out] = ("in", *f.instruction_input(k))
        elif op == ca.OP_CONST:
            (out,) = f.instruction_output(k)
            slot[out] = ("c", f.instruction_constant(k))
        elif op == ca.OP_OUTPUT:
            (src,) = f.instruction_input(k)
            stage.outputs.append((*f.instruction_output(k), slot[src]))
        else:
            (out,) = f.instruction_output(k)
            args = [slot[j] for j in f.instruction_input(k)]
            instructions.append((k, op, args))
            slot[out] = ("v", str(k))
    denominators: dict[Ref, int] = {}
    for _, op, args in instructions:
        if op == ca.OP_DIV:
            denominators[args[1]] = denominators.get(args[1], 0) + 1
    inverted: set[Ref] = set()
    for k, op, args in instructions:
        if op == ca.OP_DIV and args[1][0] == "c" and _invertible(args[1][1]):
            stage.nodes.append(Node(str(k), ca.OP_MUL, [args[0], ("c", 1.0 / args[1][1])]))
        elif op == ca.OP_DIV and args[1][0] != "c" and denominators[args[1]] > 1:
            key = _reciprocal_key(args[1])
            if args[1] not in inverted:
                inverted.add(args[1])
                stage.nodes.append(Node(key, ca.OP_INV, [args[1]]))
            stage.nodes.append(Node(str(k), ca.OP_MUL, [args[0], ("v", key)]))
        else:
            stage.nodes.append(Node(str(k), op, list(args)))
    _fuse(stage)
    return stage


def _invertible(c: float) -> bool:
    """A constant whose reciprocal is a normal double (multiplying by it loses no range)."""
    return math.isfinite(c) and c != 0 and math.isfinite(1.0 / c) and abs(1.0 / c) >= 2.0 ** -1022


def _reciprocal_key(denominator: Ref) -> str:
    """The name of 1/denominator: one per value (an input element, or instruction k's value)."""
    if denominator[0] == "in":
        return f"i{denominator[1]}_{denominator[2]}"
    return f"r{denominator[1]}"


def _fuse(stage: Stage) -> None:
    """a*b + c, c + a*b, a*b - c, c - a*b into fma where the product has no other reader."""
    uses: dict[Ref, int] = {}
    for node in stage.nodes:
        for a in node.args:
            uses[a] = uses.get(a, 0) + 1
    for _, _, ref in stage.outputs:
        uses[ref] = uses.get(ref, 0) + 1
    product = {("v", n.key): n for n in stage.nodes if n.op in _PRODUCTS}
    fused: set[str] = set()
    for node in stage.nodes:
        if node.op not in (ca.OP_ADD, ca.OP_SUB):
            continue
        for side in (1, 0):  # the second operand first: a + b*c
            ref = node.args[side]
            m = product.get(ref)
            if m is None or uses.get(ref) != 1 or m.key in fused:
                continue
            a, b = (m.args[0], m.args[0]) if m.op == ca.OP_SQ else m.args
            other = node.args[1 - side]
            if node.op == ca.OP_ADD:
                negate = (False, False)
            elif side == 0:  # a*b - c
                negate = (False, True)
            else:  # c - a*b
                negate = (True, False)
            fused.add(m.key)
            node.op, node.args, node.negate = _FMA, [a, b, other], negate
            break
    stage.nodes = [n for n in stage.nodes if n.key not in fused]


# printing ------------------------------------------------------------------------------------
@dataclass
class _Line:
    defines: str | None
    text: str
    reads: set[str]


class _Printer:
    """The C text of a Stage at one width: lanes=False for one run, True over <P>_LANES lanes."""

    def __init__(self, stage: Stage, prefix: str, lanes: bool, calls: set[tuple[str, int]]):
        self.stage, self.p, self.P, self.lanes, self.calls = stage, prefix, prefix.upper(), lanes, calls
        self.masks: dict[str, str] = {}  # value -> its mask (lanes: comparisons and logic)
        self.lines: list[_Line] = []

    def operand(self, ref: Ref, reads: set[str]) -> str:
        kind = ref[0]
        if kind == "c":
            return f"{self.P}_SPLAT({literal(ref[1])})" if self.lanes else literal(ref[1])
        if kind == "in":
            if self.lanes:
                return f"{self.p}_vload(arg{ref[1]} + {ref[2]} * {self.P}_LANES + c)"
            return f"arg{ref[1]}[{ref[2]}]"
        reads.add(f"v{ref[1]}")
        return f"v{ref[1]}"

    def condition(self, ref: Ref, reads: set[str]) -> str:
        """Lanes: where ref is nonzero, as a mask (its own, if ref is a truth value)."""
        if ref[0] == "v" and f"v{ref[1]}" in self.masks:
            mask = self.masks[f"v{ref[1]}"]
            reads.add(mask)
            return mask
        return f"({self.operand(ref, reads)}!=0)"

    def emit(self, name: str, expr: str, reads: set[str]) -> None:
        self.lines.append(_Line(name, f"    {name} = {expr};", reads))

    def node(self, n: Node) -> None:
        p, name, reads = self.p, f"v{n.key}", set()
        op = n.op
        if op == _FMA:
            a, b, c = (self.operand(r, reads) for r in n.args)
            a, c = (f"(-{a})" if n.negate[0] else a), (f"(-{c})" if n.negate[1] else c)
            self.emit(name, f"{p}_vfma({a}, {b}, {c})" if self.lanes else f"fma({a}, {b}, {c})",
                      reads)
        elif op in _ARITHMETIC:
            self.emit(name, _ARITHMETIC[op].format(*(self.operand(r, reads) for r in n.args)),
                      reads)
        elif op in _COMPARE or op in _LOGIC:
            self.logic(n, name, reads)
        elif op in _SELECT:
            x, y = (self.operand(r, reads) for r in n.args)
            rel = _SELECT[op]
            self.emit(name, f"{p}_vsel(({x}{rel}{y})|({y}!={y}),{x},{y})" if self.lanes
                      else f"((({x}{rel}{y})||({y}!={y}))?{x}:{y})", reads)
        elif op in _OWN:
            fn = _OWN[op][1 if self.lanes else 0].format(p=p)
            self.emit(name, f"{fn}({self.operand(n.args[0], reads)})", reads)
        elif op in LIBM and len(n.args) == LIBM[op][1]:
            fn = LIBM[op][0]
            args = ", ".join(self.operand(r, reads) for r in n.args)
            if self.lanes:
                self.calls.add(LIBM[op])
                fn = f"{p}_lanes_{fn}"
            self.emit(name, f"{fn}({args})", reads)
        else:
            raise UnsupportedOperation(f"{self.stage.name}: operation {op} (value {n.key}) has "
                                       "no C in derive/stage_print.py")

    def logic(self, n: Node, name: str, reads: set[str]) -> None:
        op = n.op
        if not self.lanes:
            args = [self.operand(r, reads) for r in n.args]
            text = {ca.OP_NOT: "(!{0})", ca.OP_AND: "({0}&&{1})", ca.OP_OR: "({0}||{1})",
                    ca.OP_IF_ELSE_ZERO: "({0}?{1}:0)"}.get(op, "({0}%s{1})" % _COMPARE.get(op))
            self.emit(name, text.format(*args), reads)
            return
        if op == ca.OP_IF_ELSE_ZERO:  # x & m: x where m is set, else +0 (the scalar c ? x : 0)
            cond = self.condition(n.args[0], reads)
            x = self.operand(n.args[1], reads)
            self.emit(name, f"({self.p}_vd)(({self.p}_vi){x} & {cond})", reads)
            return
        if op in _COMPARE:
            x, y = (self.operand(r, reads) for r in n.args)
            mask = f"({x}{_COMPARE[op]}{y})"
        elif op == ca.OP_NOT:
            mask = f"~{self.condition(n.args[0], reads)}"
        else:
            a, b = (self.condition(r, reads) for r in n.args)
            mask = f"({a}{'&' if op == ca.OP_AND else '|'}{b})"
        m = f"m{n.key}"
        self.lines.append(_Line(m, f"    {m} = {mask};", reads))
        self.masks[name] = m
        self.emit(name, f"{self.P}_TRUTH({m})", {m})

    def text(self, function_name: str, comment: str) -> str:
        for n in self.stage.nodes:
            self.node(n)
        for i, nz, ref in self.stage.outputs:
            reads: set[str] = set()
            value = self.operand(ref, reads)
            text = (f"    {self.p}_vstore(res{i} + {nz} * {self.P}_LANES + c, {value});"
                    if self.lanes else f"    res{i}[{nz}] = {value};")
            self.lines.append(_Line(None, text, reads))
        lines = _live(self.lines)
        vectors = [ln.defines for ln in lines if ln.defines and ln.defines[0] == "v"]
        masks = [ln.defines for ln in lines if ln.defines and ln.defines[0] == "m"]
        real = f"{self.p}_vd" if self.lanes else "casadi_real"
        R = f"{self.P}_RESTRICT"
        args = [f"const casadi_real* {R} arg{i}" for i in range(self.stage.n_in)]
        args += [f"casadi_real* {R} res{i}" for i in range(self.stage.n_out)]
        head = [f"/* {comment} */", f"static void {function_name}({', '.join(args)}) {{"]
        for names, kind in ((vectors, real), (masks, f"{self.p}_vi")):
            for start in range(0, len(names), 10):
                head.append(f"  {kind} " + ", ".join(names[start:start + 10]) + ";")
        body = [ln.text for ln in lines]
        if self.lanes:
            head.append("  int c;")
            head.append(f"  for (c = 0; c < {self.P}_LANES; c += {self.P}_VW) {{")
            return "\n".join(head + body + ["  }", "}"])
        return "\n".join(head + [t[2:] for t in body] + ["}"])


def _live(lines: list[_Line]) -> list[_Line]:
    """The lines whose value something reads (an output at last), in order."""
    needed: set[str] = set()
    keep = []
    for line in reversed(lines):
        if line.defines is None or line.defines in needed:
            keep.append(line)
            needed |= line.reads
    return keep[::-1]


def scalar_function(f: ca.Function, name: str, prefix: str) -> str:
    """f as a static C function of one run: inputs arg<i>, outputs res<i> (dense vectors)."""
    stage = rewrite(f)
    return _Printer(stage, prefix, False, set()).text(
        name, f"{f.name()} for one run: its {f.n_instructions()} instructions, rewritten "
              "(derive/stage_print.py)")


def lanewise_function(f: ca.Function, name: str, prefix: str,
                      calls: set[tuple[str, int]] | None = None) -> str:
    """f over <P>_LANES lanes: inputs and outputs are arrays [nnz][L] (element i of lane l at
    i * L + l), the lanes in chunks of <P>_VW, every operation one vector operation, those of
    scalar_function in the same order. An operation without a vector form calls
    <prefix>_lanes_<libm function> (per_lane_helpers); `calls` collects them."""
    stage = rewrite(f)
    return _Printer(stage, prefix, True, set() if calls is None else calls).text(
        name, f"{f.name()} over lanes: its {f.n_instructions()} instructions, rewritten "
              "(derive/stage_print.py)")


#: Per-lane operations the compiler inlines as one instruction a lane (-fno-math-errno): their
#: helpers are inlined too; the others are calls, kept out of line so that the stage around them
#: saves its vector registers once per operation, not once per lane.
_INLINE = {"floor", "ceil", "copysign"}
#: Lane-wise forms of correctly rounded operations where the target has them (the same bits).
_VECTOR_FORMS = {"sqrt": {8: ("__AVX512F__", "_mm512_sqrt_pd", "__m512d"),
                          4: ("__AVX__", "_mm256_sqrt_pd", "__m256d")}}


def per_lane_helpers(calls: set[tuple[str, int]], prefix: str) -> str:
    """<prefix>_lanes_<fn>: the C library's fn on every lane of a vector, for the calls used."""
    p, P = prefix, prefix.upper()
    out = []
    for fn, arity in sorted(calls):
        params = ", ".join(f"{p}_vd {a}" for a in "xy"[:arity])
        args = ", ".join(f"{a}[l]" for a in "xy"[:arity])
        call = f"{fn}({args})"
        loop = [f"  {p}_vd r;", "  int l;", f"  for (l = 0; l < {P}_VW; ++l) r[l] = {call};",
                "  return r;"]
        if fn == "fabs":  # the sign bit cleared
            out += [f"static inline {p}_vd {p}_lanes_fabs({p}_vd x) {{",
                    f"  return ({p}_vd)(({p}_vi)x & INT64_C(0x7FFFFFFFFFFFFFFF));", "}", ""]
            continue
        if fn in _VECTOR_FORMS:
            out += [f"static inline {p}_vd {p}_lanes_{fn}({params}) {{"]
            for i, (width, (macro, intrinsic, kind)) in enumerate(_VECTOR_FORMS[fn].items()):
                out += [f"#{'el' if i else ''}if defined({macro}) && {P}_VW == {width}",
                        f"  return ({p}_vd){intrinsic}(({kind})x);"]
            out += ["#else", "  {", *("  " + t for t in loop), "  }", "#endif", "}", ""]
            continue
        if fn in _INLINE:
            attribute = "static inline"
        else:  # a lane with the arguments of the lane before takes its result (a pure function)
            attribute = "__attribute__((noinline)) static"
            same = " && ".join(f"{P}_SAME({a}, l)" for a in "xy"[:arity])
            loop[2] = f"  for (l = 0; l < {P}_VW; ++l) r[l] = {same} ? r[l - 1] : {call};"
        out += [f"{attribute} {p}_vd {p}_lanes_{fn}({params}) {{", *loop, "}", ""]
    return "\n".join(out)
