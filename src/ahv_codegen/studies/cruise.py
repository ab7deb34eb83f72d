"""A builtin model trimmed at its operating point and its exact Lie terms there, as text (the
command: `ahv cruise`)."""

from __future__ import annotations

from ..compiled.model import load_model
from ..derive.loop_layout import output_unit
from ..sim.trim import condition_text, trim, unit_suffix


def cruise_text(name: str) -> str:
    """The trim of model name at its operating point (nominal model) and the exact
    feedback-linearisation terms there (f per output, B)."""
    model = load_model(name)
    d = model.definition
    point = trim(*d.operating_point, model=model)
    terms = model.lie(point.state)
    lines = [f"{d.trim.what} of {d.summary} at {condition_text(d, d.operating_point)} "
             "(nominal model):"]
    for n in d.trim.unknowns + tuple(i for i, _ in d.trim.tied):
        lines.append(f"  {n:7} = {getattr(point, n):.10g}{unit_suffix(d, n)}")
    lines.append("exact feedback-linearisation terms there:")
    for i, (o, f) in enumerate(zip(d.outputs, terms.f)):
        lines.append(f"  f_{o.short} = L_f^{o.degree} {o.state} = {f:.10g} "
                     f"{output_unit(d, i, o.degree)}")
    rows = [", ".join(f"{b:.8g}" for b in row) for row in terms.B]
    lines.append("  B = [" + ",\n       ".join(f"[{r}]" for r in rows) + "]")
    return "\n".join(lines)
