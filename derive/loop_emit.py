"""Emission of the closed loop (step, log, init, rollout driver) and the embeddable controller.

Both are generated per Structure: the default one is committed in generated/, any other is
generated on demand into the build cache under its hash (see ahv_codegen.compiled.sources). Every
emitted identifier carries the model's prefix (loop_names): ahv_cl_step, AHV_XI_X, files
ahv_closed_loop.{c,h} for the default model, ahv_curved_cl_step ... for the curved one.
"""

from __future__ import annotations

import re
import textwrap

import casadi as ca

from .c_emit import casadi_source
from .closed_loop import ClosedLoop
from .math_constants import math_constants
from .loop_layout import (Layout, LoopNames, Structure, axis_points, controller_param_layout,
                          controller_state_layout, envelope_checks, lagged_index, log_columns,
                          net_inputs, net_names, output_unit, pseudo_controls, run_layout,
                          loop_names, step_metrics, summary_fields)
from .model_def import ModelDefinition
from .models import DEFAULT_MODEL
from .render import render, render_plain
from .stage_print import scalar_function
from .terms import Derivation, EmittedFunction, Port, dense_function


def _loop_notes(n: LoopNames) -> tuple[str, ...]:
    return (
        "The closed loop of docs/closed-loop.md: sampled RBF-DSC controller (forward Euler, "
        "commands held over the step), RK4 plant with the true parameters from step k_switch on, "
        "RK4 reference filters. Loop state xi, parameters P and run vector layouts: the "
        f"{n.PREFIX}_XI_, {n.PREFIX}_P_ and {n.PREFIX}_RUN_ offsets below. The log output is "
        f"column-major: logged row r is column r, {n.PREFIX}_CL_N_COLS long.",
    )


def _controller_notes(n: LoopNames) -> tuple[str, ...]:
    return (
        "The RBF-DSC controller alone, for a flight computer or a hardware-in-the-loop rig: call "
        f"{n.ctrl_init} once with the first measurement, then {n.ctrl_step} every sample period "
        f"(P[{n.PREFIX}_CP_DT]) with the measured state and the reference, and apply u. "
        f"Controller state and parameter layouts: the {n.PREFIX}_CS_ and {n.PREFIX}_CP_ "
        "offsets below.",
    )


def layout_doc(title: str, prefix: str, layout: Layout) -> dict:
    return {"title": title, "prefix": prefix, "size": layout.size,
            "fields": [{"name": f.name, "offset": layout.offsets[f.name], "size": f.size,
                        "doc": f.doc} for f in layout.fields]}


def _loop_ports(loop: ClosedLoop) -> tuple[Port, ...]:
    P, noise = loop_names(loop.model).PREFIX, loop.model.loop.noise_states
    return (Port("xi", loop.state_layout.size, 1, f"loop state ({P}_XI_ layout)"),
            Port("P", loop.param_layout.size, 1, f"parameters ({P}_P_ layout)"),
            Port("t", 1, 1, "time t_k = k dt [s]"),
            Port("active", 1, 1, "1 from step k_switch on (true parameters apply), else 0"),
            Port("noise", len(noise), 1, "standard normal samples of step k, scaled by "
                 "P's noise_sigma: the sensor noise on " + ", ".join(noise)))


def closed_loop_functions(loop: ClosedLoop) -> tuple[EmittedFunction, ...]:
    model, n = loop.model, loop_names(loop.model)
    n_xi, n_p = loop.state_layout.size, loop.param_layout.size
    metrics, columns = step_metrics(model), log_columns(model)
    terms = loop.controller.terms_layout
    nets = len(net_names(model))
    drift = ", ".join(f"f_{o.short}" for o in model.outputs)
    return (
        EmittedFunction(loop.step_function(), f"One closed-loop step of length P[{n.PREFIX}_P_DT].",
                        _loop_ports(loop),
                        (Port("xi_next", n_xi, 1, "loop state at t_k + dt"),
                         Port("metrics", len(metrics), 1, "at t_k: " + ", ".join(metrics)))),
        EmittedFunction(loop.log_function(), "The logged row at t_k (before the step).",
                        _loop_ports(loop),
                        (Port("row", len(columns), 1, ", ".join(columns)),)),
        EmittedFunction(loop.init_function(), "The initial loop state from a trim state.",
                        (Port("x0", model.n_states, 1, "plant state at t = 0 (a trim)"),
                         Port("u0", model.n_inputs, 1, f"trim inputs {', '.join(model.input_names)}"
                                                       " (actuators and command history before "
                                                       "t = 0)"),
                         Port("P", n_p, 1, f"parameters ({n.PREFIX}_P_ layout)")),
                        (Port("xi0", n_xi, 1, "reference at x0, weights zero, DSC filters at "
                                              "their inputs"),)),
        EmittedFunction(loop.terms_function(), "Stage 1 of the rollout's step: nominal terms "
                        "and RBF inputs at the measured state.", _loop_ports(loop),
                        (Port("terms", terms.size, 1, f"z ({terms.sizes['z']}), {drift}, "
                                                      "B column-major"),
                         Port("zt", terms.sizes["z"], 1, "normalised channel states (the RBF "
                                                         "inputs)"))),
        EmittedFunction(loop.advance_function(), "Stage 2 of the rollout's step, given the "
                        "nets' dot products: all of xi_next but the weights.",
                        (*_loop_ports(loop),
                         Port("terms", terms.size, 1, f"from {n.terms}"),
                         Port("dots", 3 * nets, 1,
                              "theta_i . phi_i per net, then |theta_i|^2, then |phi_i|^2")),
                        (Port("head_next", _n_head(loop), 1, "xi_next up to the first weight"),
                         Port("metrics", len(metrics), 1, f"as {n.step}'s"),
                         Port("factors", 2 * nets, 1,
                              "per net: theta_next = keep theta + learn phi (keep, learn)"))),
    )


def libm_calls_to_fast_math(body: str, prefix: str = DEFAULT_MODEL.prefix) -> str:
    """CasADi's sin and cos calls in the closed loop go to templates/fast_math.c.j2's versions
    (libm beyond their polynomial range): CasADi's printer has no hook for its math calls, and
    its output names no other identifier sin or cos."""
    return re.sub(r"\b(sin|cos)\(", rf"{prefix}_cl_\1(", body)


def _n_head(loop: ClosedLoop) -> int:
    return loop.state_layout.offsets[f"theta_{net_names(loop.model)[0]}"]


def kernel_values(loop: ClosedLoop) -> dict:
    """What templates/rbf_kernel.c.j2 needs: every net's offsets, all of them compile-time."""
    xi, par = loop.state_layout.offsets, loop.param_layout.offsets
    nets, factors, phi = [], 0, 0
    for i, (name, size, inputs) in enumerate(zip(net_names(loop.model), loop.structure.centres,
                                                 net_inputs(loop.model))):
        n = axis_points(size, len(inputs))
        axes = [dict(input=j, points=par[f"axes_{name}"] + a * n, factors=factors + a * n)
                for a, j in enumerate(inputs)]
        nets.append(dict(name=name, n=n, size=size, theta=xi[f"theta_{name}"], phi=phi,
                         width=par["width"] + i, axes=axes))
        factors += n * len(inputs)
        phi += size
    return dict(nets=nets, n_axis=factors, n_phi=phi, math=math_constants(),
                two_input=any(len(net["axes"]) == 2 for net in nets))  # b, row: their loops only


def _status_doc(model: ModelDefinition) -> str:
    """The summary's status codes, short: 0 ok, 1 non-finite, 2 V <= 0, 3 |alpha|, ..."""
    short = {"positive": "{} <= 0", "abs": "|{}|", "range": "{} envelope"}
    return ", ".join(["0 ok", "1 non-finite"] + [f"{c.code} {short[c.kind].format(c.state)}"
                                                 for c in envelope_checks(model)])


def rollout_doc(loop: ClosedLoop) -> EmittedFunction:
    """Documentation of the template-rendered driver (its Function is a placeholder)."""
    s, model, n = loop.structure, loop.model, loop_names(loop.model)
    summary = summary_fields(model)
    return EmittedFunction(
        ca.Function(n.rollout, [], []),
        f"The whole run in one call: log every run[{n.PREFIX}_RUN_LOG_EVERY] steps, accumulate "
        "metrics over every step, stop on divergence.",
        (Port("xi0", loop.state_layout.size, 1, f"initial loop state (from {n.init})"),
         Port("P", loop.param_layout.size, 1, f"parameters ({n.PREFIX}_P_ layout)"),
         Port("run", run_layout(model).size, 1, f"run vector ({n.PREFIX}_RUN_ layout)"),
         Port("acc", len(summary), 1, "accumulators so far, zeros for a fresh run; "
                                      "a run split into calls passes summary on")),
        (Port("log", len(log_columns(model)), s.log_rows, "logged rows, one per column"),
         Port("xi_final", loop.state_layout.size, 1, "loop state at the last step reached"),
         Port("summary", len(summary), 1, ", ".join(summary) +
              f" (status: {_status_doc(model)})")))


def logged_metrics(model: ModelDefinition = DEFAULT_MODEL) -> list[tuple[int, int]]:
    """(log column, metrics entry) of every quantity both hold (the commands, what the plant
    receives, u_v, u_h, the errors, the guard): the driver writes the step's values into the row
    logged at its t_k, so the log holds what the plant received, not the log function's
    recomputation of the same law (which the compiler may round otherwise)."""
    columns = log_columns(model)
    return [(columns.index(name), i) for i, name in enumerate(step_metrics(model))
            if name in columns]


def _check_note(model: ModelDefinition) -> list[str]:
    """The driver's comment on what stops a run, from the envelope."""
    checks = envelope_checks(model)
    items = ["a non-finite loop state"]
    items += [f"{c.state} <= 0" for c in checks if c.kind == "positive"]
    items += [f"|{c.state}| above the limit" for c in checks if c.kind == "abs"]
    ranged = [c.state for c in checks if c.kind == "range"]
    if ranged:
        items.append(f"leaving the {' or '.join(ranged)} envelope")
    stops = ", ".join(items[:-1]) + " or " + items[-1] if len(items) > 1 else items[0]
    text = (f"Every step is checked: {stops} stops the run with a status code (summary[2]) and "
            "the failing step. The finiteness check reads the plant and reference states and the "
            f"pseudo-controls {', '.join(pseudo_controls(model))} (finite exactly when the "
            "controller state the step started from is): a controller state that turns "
            "non-finite is caught one step later, and the last state is checked in full.")
    return textwrap.wrap(text, 91)


def driver_values(loop: ClosedLoop) -> dict:
    """What the rollout drivers (scalar and lane-batched) need beside the kernel: sizes,
    offsets, the accumulators per output and input, the envelope checks, the names."""
    model, structure = loop.model, loop.structure
    metrics, summary, run = step_metrics(model), summary_fields(model), run_layout(model)
    m = {name: i for i, name in enumerate(metrics)}
    s = {name: i for i, name in enumerate(summary)}
    ys = [dict(e=m[f"e_{y}"], sum2=s[f"sum_e_{y}2"], sum2_after=s[f"sum_e_{y}2_after"],
               max=s[f"max_abs_{y}"], max_after=s[f"max_abs_{y}_after"],
               max_final=s[f"max_abs_{y}_final"]) for y in (o.state for o in model.outputs)]
    us = [dict(m=m[u], last=s[f"last_{u}"], tv=s[f"tv_{u}"], sat=m[f"sat_{u}"],
               sat_steps=s[f"sat_{u}_steps"]) for u in model.input_names]
    limits = [dict(kind=c.kind, code=c.code, index=model.state_index(c.state),
                   field=run.offsets.get(c.field)) for c in envelope_checks(model)]
    pseudo = pseudo_controls(model)
    m_u_raw = metrics.index(pseudo[0])
    n_noise = len(model.loop.noise_states)
    lagged = model.input_names[lagged_index(model)]
    names = loop_names(model)
    return dict(
        n_xi=loop.state_layout.size, n_p=loop.param_layout.size, n_run=run.size,
        n_cols=len(log_columns(model)), log_rows=structure.log_rows, n_metrics=len(metrics),
        n_sum=len(summary), p_dt=loop.param_layout.offsets["dt"],
        n_plant_ref=loop.state_layout.offsets["act"], n_noise=n_noise,
        noise_stride=n_noise + n_noise % 2,  # uniforms per step: pairs for Box-Muller
        m=m, m_u_raw=m_u_raw, n_terms=loop.controller.terms_layout.size,
        n_zt=loop.controller.terms_layout.sizes["z"], shared=logged_metrics(model), run=run.offsets,
        s=s, ys=ys, us=us, osc=m[lagged], osc_name=lagged, limits=limits,
        pseudo_controls=pseudo, check_note=_check_note(model),
        u_raw_checks=" ||\n          ".join(f"!(M({i}) - M({i}) == 0)"
                                             for i in range(m_u_raw, m_u_raw + len(pseudo))),
        PREFIX=names.PREFIX)


def controller_functions(loop: ClosedLoop) -> tuple[EmittedFunction, ...]:
    c, model, names = loop.controller, loop.model, loop_names(loop.model)
    x, ref = ca.SX.sym("x", model.n_states), ca.SX.sym("ref", 2 * len(model.outputs))
    cstate = ca.SX.sym("cstate", c.state_layout.size)
    P = ca.SX.sym("P", c.param_layout.size)
    law = c.law(x, ref, cstate, P)
    step = dense_function(names.ctrl_step, [x, ref, cstate, P],
                          [law.u, c.next_state(cstate, law, P, x, law.u), law.u_raw, law.guard],
                          ["x", "ref", "cstate", "P"], ["u", "cstate_next", "u_raw", "guard"])
    init = dense_function(names.ctrl_init, [x, ref, P], [c.initial_state(x, ref, P)],
                          ["x", "ref", "P"], ["cstate"])
    refs = ", ".join(f"{o.state}_d [{output_unit(model, i)}], {o.state}_d' "
                     f"[{output_unit(model, i, 1)}]" for i, o in enumerate(model.outputs))
    raw_units = {output_unit(model, i, o.degree) for i, o in enumerate(model.outputs)}
    raw = (", ".join(pseudo_controls(model)) + f" [{raw_units.pop()}]" if len(raw_units) == 1
           else ", ".join(f"{u} [{output_unit(model, i, o.degree)}]" for i, (u, o)
                          in enumerate(zip(pseudo_controls(model), model.outputs))))
    commands = ", ".join(f"{q.name} [{q.unit}]" for q in model.inputs)
    ins = (Port("x", model.n_states, 1, f"measured state {', '.join(model.state_names)} (SI)"),
           Port("ref", 2 * len(model.outputs), 1, f"reference {refs}"))
    cs = Port("cstate", c.state_layout.size, 1, f"controller state ({names.PREFIX}_CS_ layout)")
    cp = Port("P", c.param_layout.size, 1, f"controller parameters ({names.PREFIX}_CP_ layout)")
    return (
        EmittedFunction(step, "One controller sample: commands now, controller state next.",
                        (*ins, cs, cp),
                        (Port("u", model.n_inputs, 1, f"commands {commands}, saturated"),
                         Port("cstate_next", c.state_layout.size, 1, "state for the next sample"),
                         Port("u_raw", len(model.outputs), 1, f"pseudo-controls {raw}"),
                         Port("guard", 1, 1, "1 when the ill-conditioned-B guard acted"))),
        EmittedFunction(init, "The controller state at the first sample.", (*ins, cp),
                        (Port("cstate", c.state_layout.size, 1,
                              "weights zero, DSC filters at their inputs"),)),
    )


def _header(basename: str, summary: str, functions, notes, layouts, declarations: str,
            extra: str, common: dict) -> str:
    return render("c_header.h.j2", language="c", header_name=f"{basename}.h", summary=summary,
                  functions=functions, notes=notes, layouts=layouts, guard=f"{basename.upper()}_H",
                  declarations=declarations, extra_declarations=extra, **common)


def closed_loop_files(derivation: Derivation, structure: Structure, common: dict) -> dict[str, str]:
    """<prefix>_closed_loop.c/.h and <prefix>_controller.c/.h for one structure."""
    loop = ClosedLoop(derivation, structure)
    model, names = loop.model, loop_names(loop.model)
    functions = closed_loop_functions(loop)
    source = casadi_source(names.closed_loop, functions)
    body = libm_calls_to_fast_math(source.body, names.prefix)
    P = names.PREFIX
    loop_layouts = [layout_doc("Loop state xi", f"{P}_XI", loop.state_layout),
                    layout_doc("Loop parameters P", f"{P}_P", loop.param_layout),
                    layout_doc("Run vector", f"{P}_RUN", run_layout(model))]
    summary = f"the RBF-DSC closed loop, structure {structure.centres} centres, " \
              f"{structure.log_rows} log rows (sha256 {structure.digest()[:16]})"
    driver_h = render_plain("rollout_driver.h.j2", prefix=names.prefix)
    stages = "\n\n".join(scalar_function(f, f"{names.prefix}_clr_{part}", names.prefix)
                           for part, f in (("terms", loop.terms_function()),
                                           ("advance", loop.advance_function()),
                                           ("log", loop.log_function())))
    files = {
        f"{names.closed_loop}.c": render("closed_loop.c.j2", language="c", body=body,
                                         stages=stages, **driver_values(loop),
                                         **kernel_values(loop), **common),
        f"{names.closed_loop}.h": _header(
            names.closed_loop, summary, (*functions, rollout_doc(loop)), _loop_notes(names),
            loop_layouts, source.declarations, driver_h, common),
    }
    ctrl = controller_functions(loop)
    ctrl_source = casadi_source(names.controller, ctrl)
    ctrl_layouts = [layout_doc("Controller state", f"{P}_CS",
                               controller_state_layout(structure, model=model)),
                    layout_doc("Controller parameters", f"{P}_CP",
                               controller_param_layout(structure, model=model))]
    files[f"{names.controller}.c"] = render("c_source.c.j2", language="c",
                                            body=ctrl_source.body, **common)
    files[f"{names.controller}.h"] = _header(
        names.controller, summary.replace("closed loop", "controller"), ctrl,
        _controller_notes(names), ctrl_layouts, ctrl_source.declarations, "", common)
    return files
