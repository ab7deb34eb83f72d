"""A second printer for the same SX functions: straight-line Python over floats (module math).

It walks CasADi's instruction list, so the Python and the C evaluate the same expression graph
in the same order. The numpy reference loop uses it to evaluate the model without CasADi on
its step path.
"""

from __future__ import annotations

import casadi as ca

_BINARY = {
    ca.OP_ADD: "{0} + {1}", ca.OP_SUB: "{0} - {1}", ca.OP_MUL: "{0} * {1}",
    ca.OP_DIV: "{0} / {1}", ca.OP_POW: "{0} ** {1}", ca.OP_CONSTPOW: "{0} ** {1}",
    ca.OP_ATAN2: "atan2({0}, {1})", ca.OP_FMIN: "min({0}, {1})", ca.OP_FMAX: "max({0}, {1})",
    ca.OP_LT: "float({0} < {1})", ca.OP_LE: "float({0} <= {1})",
    ca.OP_EQ: "float({0} == {1})", ca.OP_NE: "float({0} != {1})",
    ca.OP_AND: "float(bool({0}) and bool({1}))", ca.OP_OR: "float(bool({0}) or bool({1}))",
    ca.OP_IF_ELSE_ZERO: "({1} if {0} else 0.0)", ca.OP_COPYSIGN: "copysign({0}, {1})",
}
_UNARY = {
    ca.OP_ASSIGN: "{0}", ca.OP_NEG: "-{0}", ca.OP_SQ: "{0} * {0}", ca.OP_TWICE: "2.0 * {0}",
    ca.OP_INV: "1.0 / {0}", ca.OP_SQRT: "sqrt({0})", ca.OP_EXP: "exp({0})",
    ca.OP_LOG: "log({0})", ca.OP_SIN: "sin({0})", ca.OP_COS: "cos({0})", ca.OP_TAN: "tan({0})",
    ca.OP_ASIN: "asin({0})", ca.OP_ACOS: "acos({0})", ca.OP_ATAN: "atan({0})",
    ca.OP_TANH: "tanh({0})", ca.OP_FABS: "abs({0})", ca.OP_NOT: "float(not {0})",
    ca.OP_FLOOR: "float(floor({0}))", ca.OP_CEIL: "float(ceil({0}))",
    ca.OP_SIGN: "(1.0 if {0} > 0 else (-1.0 if {0} < 0 else 0.0))",
}
MATH_NAMES = ("acos", "asin", "atan", "atan2", "ceil", "copysign", "cos", "exp", "floor", "log",
              "sin", "sqrt", "tan", "tanh")


def python_function(fn: ca.Function) -> str:
    """Source of `def NAME(in0, in1, ...)` returning a tuple of lists (dense, column-major)."""
    if not fn.is_a("SXFunction"):
        raise TypeError(f"{fn.name()} is not an SX function")
    inputs = [fn.name_in(i) for i in range(fn.n_in())]
    outputs = [f"out_{fn.name_out(i)}" for i in range(fn.n_out())]
    lines = [f"def {fn.name()}({', '.join(inputs)}):"]
    lines.append(f'    """{fn.name()}: ({", ".join(inputs)}) -> '
                 f'({", ".join(fn.name_out(i) for i in range(fn.n_out()))})."""')
    for i, name in enumerate(outputs):
        lines.append(f"    {name} = [0.0] * {fn.nnz_out(i)}")
    for k in range(fn.n_instructions()):
        op = fn.instruction_id(k)
        out = fn.instruction_output(k)
        args = [f"w{j}" for j in fn.instruction_input(k)]
        if op == ca.OP_INPUT:
            i, nz = fn.instruction_input(k)
            lines.append(f"    w{out[0]} = {inputs[i]}[{nz}]")
        elif op == ca.OP_OUTPUT:
            lines.append(f"    {outputs[out[0]]}[{out[1]}] = {args[0]}")
        elif op == ca.OP_CONST:
            lines.append(f"    w{out[0]} = {float(fn.instruction_constant(k))!r}")
        elif op in _BINARY:
            lines.append(f"    w{out[0]} = {_BINARY[op].format(*args)}")
        elif op in _UNARY:
            lines.append(f"    w{out[0]} = {_UNARY[op].format(args[0])}")
        else:
            raise NotImplementedError(f"{fn.name()}: CasADi operation {op} has no Python form")
    lines.append(f"    return ({', '.join(outputs)}{',' if len(outputs) == 1 else ''})")
    return "\n".join(lines) + "\n"
