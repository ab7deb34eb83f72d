"""A builtin model trimmed at its operating point and its exact Lie terms there, as text (the
command: `ahv cruise`)."""

from __future__ import annotations

from ..compiled.model import CompiledModel, load_model
from ..derive.loop_layout import output_unit
from ..derive.model_def import PublishedTrim, rate_unit
from ..derive.model_def import unit_suffix
from ..sim.trim import TrimPoint, condition_text, trim


def published_point(model: CompiledModel, published: PublishedTrim) -> TrimPoint:
    """A published trim as a trim point of the model (its tied inputs follow their states)."""
    t, values = model.definition.trim, dict(published.values)
    return TrimPoint(model.definition, tuple(values[n] for n in t.conditions),
                     tuple(values[n] for n in t.unknowns))


def published_residuals(model: CompiledModel, published: PublishedTrim) -> dict[str, float]:
    """The trim residual states' derivatives the model's equations give at a published trim
    (nominal model): zero where the published trim balances them."""
    d, point = model.definition, published_point(model, published)
    xdot = model.dynamics(point.state, point.input)
    return {n: float(xdot[d.state_index(n)]) for n in d.trim.residual}


def _unknowns(point: TrimPoint) -> list[str]:
    d = point.definition
    return [f"  {n:7} = {getattr(point, n):.10g}{unit_suffix(d, n)}"
            for n in d.trim.unknowns + tuple(i for i, _ in d.trim.tied)]


def cruise_text(name: str) -> str:
    """The trim of model name at its operating point (nominal model), any published trim beside
    it with the residuals the model leaves there, and the feedback-linearisation terms at the
    trim (f per output, B; at u = 0 for a model that is not control-affine)."""
    from ..derive.terms import derive  # CasADi's symbolic side: is the model control-affine

    model = load_model(name)
    d = model.definition
    point = trim(*d.operating_point, model=model)
    terms = model.lie(point.state)
    lines = [f"{d.trim.what} of {d.summary} at {condition_text(d, d.operating_point)} "
             "(nominal model):", *_unknowns(point)]
    for published in d.published_trims:
        lines += [f"{published.label}:", *_unknowns(published_point(model, published)),
                  "  where the model's equations give " + ", ".join(
                      f"{n}' = {r:.4g} {rate_unit(d.unit_of(n))}"
                      for n, r in published_residuals(model, published).items())]
    lines.append("exact feedback-linearisation terms there:" if derive(d).model.affine else
                 "feedback-linearisation terms there, at u = 0 (the model is not "
                 "control-affine):")
    for i, (o, f) in enumerate(zip(d.outputs, terms.f)):
        lines.append(f"  f_{o.short} = L_f^{o.degree} {o.state} = {f:.10g} "
                     f"{output_unit(d, i, o.degree)}")
    rows = [", ".join(f"{b:.8g}" for b in row) for row in terms.B]
    lines.append("  B = [" + ",\n       ".join(f"[{r}]" for r in rows) + "]")
    return "\n".join(lines)
