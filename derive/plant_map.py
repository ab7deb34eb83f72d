"""A plant the controller was not derived from: which plants a design model can fly (its
inputs and parameters, its states or a declared state_map from the plant's) and what the loop
needs of the map (the design's state as a CasADi Function, the plant's start)."""

from __future__ import annotations

from .model_def import ModelDefinition, ModelDefinitionError, mapped_states


def check_plant(design: ModelDefinition, plant: ModelDefinition) -> None:
    """A plant the controller derived from design can fly: the design's inputs and parameters,
    by name and in order (the controller drives its inputs), and the design's states, or as many
    states from which the design's LoopSpec.state_map computes the design's (the controller
    reads them through it)."""
    if plant.state_names != design.state_names:
        if design.loop is None or design.loop.state_map is None:
            raise ModelDefinitionError(
                f"plant {plant.name!r} has the states ({', '.join(plant.state_names)}), the "
                f"controller's model {design.name!r} ({', '.join(design.state_names)}): a plant "
                "takes the design model's states, or the design model's LoopSpec declares a "
                "state_map computing them from the plant's")
        if plant.n_states != design.n_states:
            raise ModelDefinitionError(
                f"plant {plant.name!r} has {plant.n_states} states, the controller's model "
                f"{design.name!r} {design.n_states}: a state_map maps as many states")
        state_map_function(design, plant)  # the map reads only the plant's states
    for what in ("input_names", "param_names"):
        if getattr(plant, what) != getattr(design, what):
            raise ModelDefinitionError(
                f"plant {plant.name!r} has the {what.split('_')[0]}s "
                f"({', '.join(getattr(plant, what))}), the controller's model {design.name!r} "
                f"({', '.join(getattr(design, what))}): a plant takes the design model's "
                "inputs and parameters")


def state_map_function(design: ModelDefinition, plant: ModelDefinition) -> "casadi.Function":
    """x_design(x_plant): the design's LoopSpec.state_map as a CasADi Function, the identity for
    a plant with the design's states (what the loop's controller and metrics read)."""
    import casadi as ca  # CasADi: only on this path

    from .math_namespace import casadi_namespace

    x = ca.SX.sym("x", plant.n_states)
    mapped = (mapped_states(design, plant, casadi_namespace(), x)
              if plant.state_names != design.state_names else [x])
    return ca.Function(f"{design.prefix}_state_map", [x], [ca.vertcat(*mapped)])


def plant_start(design: ModelDefinition, plant_name: str, x0) -> list[float]:
    """The plant's state the loop starts from, for the design's trim state x0: x0 itself for a
    plant with the design's states, else the root of state_map(x) = x0 by Newton from x0 (a
    state_map maps as many states)."""
    from .models import load

    plant = load(plant_name) if plant_name else design
    if plant.state_names == design.state_names:
        return [float(v) for v in x0]
    import casadi as ca  # CasADi: only on this path

    read = state_map_function(design, plant)
    x, target = ca.SX.sym("x", plant.n_states), ca.SX.sym("target", design.n_states)
    solve = ca.rootfinder("plant_start", "newton",
                          ca.Function("residual", [x, target], [read(x) - target]),
                          {"error_on_fail": False})
    target = [float(v) for v in x0]
    start = solve(target, target)
    miss = float(ca.mmax(ca.fabs(read(start) - ca.DM(target))))
    if not miss <= 1e-12 * max(1.0, *map(abs, target)):
        raise ModelDefinitionError(f"model {design.name!r}: no state of plant {plant.name!r} "
                                   "maps to its trim by its state_map (Newton from the trim "
                                   "did not converge)")
    return start.elements()
