"""`python -m ahv_codegen.cruise [MODEL]`: trim a builtin model (default ahv) at its operating
point and print the exact Lie terms there."""

from __future__ import annotations

import sys

from ..derive.loop_layout import output_unit
from ..derive.models import BUILTIN, DEFAULT
from ..core.errors import AhvError, report
from ..compiled.model import load_model
from ..sim.trim import condition_text, trim, unit_suffix


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    name = args[0] if args else DEFAULT
    if name not in BUILTIN or len(args) > 1:
        print(f"error: model: got {' '.join(args)!r}; expected one of {', '.join(BUILTIN)}",
              file=sys.stderr)
        return 2
    try:
        model = load_model(name)
        d = model.definition
        point = trim(*d.operating_point, model=model)
        terms = model.lie(point.state)
    except (AhvError, OSError) as exc:  # no compiler, a foreign cache, a disk (1), no trim (2)
        return report(exc)
    print(f"{d.trim.what} of {d.summary} at {condition_text(d, d.operating_point)} "
          "(nominal model):")
    for n in d.trim.unknowns + tuple(i for i, _ in d.trim.tied):
        print(f"  {n:7} = {getattr(point, n):.10g}{unit_suffix(d, n)}")
    print("exact feedback-linearisation terms there:")
    for i, (o, f) in enumerate(zip(d.outputs, terms.f)):
        print(f"  f_{o.short} = L_f^{o.degree} {o.state} = {f:.10g} {output_unit(d, i, o.degree)}")
    rows = [", ".join(f"{b:.8g}" for b in row) for row in terms.B]
    print("  B = [" + ",\n       ".join(f"[{r}]" for r in rows) + "]")
    return 0


if __name__ == "__main__":
    sys.exit(main())
