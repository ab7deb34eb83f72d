"""`python -m ahv_codegen.cruise`: trim at the cruise point and print the exact Lie terms there."""

from __future__ import annotations

import sys

from .build import BuildError
from .derive.models import DEFAULT_MODEL
from .model import load_model
from .trim import trim


def main() -> int:
    table = DEFAULT_MODEL
    try:
        point = trim(table.V0, table.h0)
        terms = load_model().lie(point.state)
    except (BuildError, OSError) as exc:  # no compiler, a full or foreign cache: one line
        print(f"error: {exc}", file=sys.stderr)
        return 1
    print(f"trim at V = {table.V0} m/s, h = {table.h0} m, gamma = 0 (nominal model):")
    print(f"  alpha   = {point.alpha:.10g} rad")
    print(f"  eta     = {point.eta:.10g}")
    print(f"  delta_e = {point.delta_e:.10g} rad")
    print("exact feedback-linearisation terms there:")
    print(f"  f_v = L_f^3 V = {terms.f[0]:.10g} m/s^4")
    print(f"  f_h = L_f^4 h = {terms.f[1]:.10g} m/s^4")
    print(f"  B = [[{terms.B[0, 0]:.8g}, {terms.B[0, 1]:.8g}],")
    print(f"       [{terms.B[1, 0]:.8g}, {terms.B[1, 1]:.8g}]]")
    return 0


if __name__ == "__main__":
    sys.exit(main())
