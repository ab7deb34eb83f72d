"""Emission of the closed loop (step, log, init, rollout driver) and the embeddable controller.

Both are generated per Structure: the default one is committed in generated/, any other is
generated on demand into the build cache under its hash (see ahv_codegen.loop_library).
"""

from __future__ import annotations

import re

import casadi as ca

from .c_emit import casadi_source
from .controller import N_TERMS, ClosedLoop
from .math_constants import math_constants
from .loop_layout import (CHANNEL_STATE_NAMES, NET_INPUTS, NET_NAMES, NOISE_CHANNELS, RUN_LAYOUT,
                          STEP_METRICS, SUMMARY_FIELDS, Layout,
                          Structure, axis_points, controller_param_layout,
                          controller_state_layout, log_columns)
from .render import render, render_plain
from .terms import Derivation, EmittedFunction, Port, dense_function

CLOSED_LOOP_BASENAME = "ahv_closed_loop"
CONTROLLER_BASENAME = "ahv_controller"

_LOOP_NOTES = (
    "The closed loop of docs/closed-loop.md: sampled RBF-DSC controller (forward Euler, commands "
    "held over the step), RK4 plant with the true parameters from step k_switch on, RK4 reference "
    "filters. Loop state xi, parameters P and run vector layouts: the AHV_XI_, AHV_P_ and AHV_RUN_ "
    "offsets below. The log output is column-major: logged row r is column r, AHV_CL_N_COLS long.",
)
_CONTROLLER_NOTES = (
    "The RBF-DSC controller alone, for a flight computer or a hardware-in-the-loop rig: call "
    "ahv_ctrl_init once with the first measurement, then ahv_ctrl_step every sample period "
    "(P[AHV_CP_DT]) with the measured state and the reference, and apply u. Controller state and "
    "parameter layouts: the AHV_CS_ and AHV_CP_ offsets below.",
)


def layout_doc(title: str, prefix: str, layout: Layout) -> dict:
    return {"title": title, "prefix": prefix, "size": layout.size,
            "fields": [{"name": f.name, "offset": layout.offsets[f.name], "size": f.size,
                        "doc": f.doc} for f in layout.fields]}


def _loop_ports(loop: ClosedLoop) -> tuple[Port, ...]:
    return (Port("xi", loop.state_layout.size, 1, "loop state (AHV_XI_ layout)"),
            Port("P", loop.param_layout.size, 1, "parameters (AHV_P_ layout)"),
            Port("t", 1, 1, "time t_k = k dt [s]"),
            Port("active", 1, 1, "1 from step k_switch on (true parameters apply), else 0"),
            Port("noise", len(NOISE_CHANNELS), 1, "standard normal samples of step k, scaled by "
                 "P's noise_sigma: the sensor noise on " + ", ".join(NOISE_CHANNELS)))


def closed_loop_functions(loop: ClosedLoop) -> tuple[EmittedFunction, ...]:
    n_xi, n_p = loop.state_layout.size, loop.param_layout.size
    return (
        EmittedFunction(loop.step_function(), "One closed-loop step of length P[AHV_P_DT].",
                        _loop_ports(loop),
                        (Port("xi_next", n_xi, 1, "loop state at t_k + dt"),
                         Port("metrics", len(STEP_METRICS), 1,
                              "at t_k: " + ", ".join(STEP_METRICS)))),
        EmittedFunction(loop.log_function(), "The logged row at t_k (before the step).",
                        _loop_ports(loop),
                        (Port("row", len(log_columns()), 1, ", ".join(log_columns())),)),
        EmittedFunction(loop.init_function(), "The initial loop state from a trim state.",
                        (Port("x0", 7, 1, "plant state at t = 0 (a trim)"),
                         Port("u0", 2, 1, "trim inputs eta_c, delta_e (actuators and command "
                                          "history before t = 0)"),
                         Port("P", n_p, 1, "parameters (AHV_P_ layout)")),
                        (Port("xi0", n_xi, 1, "reference at x0, weights zero, DSC filters at "
                                                 "their inputs"),)),
        EmittedFunction(loop.terms_function(), "Stage 1 of the rollout's step: nominal terms "
                        "and RBF inputs at the measured state.", _loop_ports(loop),
                        (Port("terms", N_TERMS, 1, "z (7), f_v, f_h, B column-major"),
                         Port("zt", 7, 1, "normalised channel states (the RBF inputs)"))),
        EmittedFunction(loop.advance_function(), "Stage 2 of the rollout's step, given the "
                        "nets' dot products: all of xi_next but the weights.",
                        (*_loop_ports(loop),
                         Port("terms", N_TERMS, 1, "from ahv_cl_terms"),
                         Port("dots", 3 * len(NET_NAMES), 1,
                              "theta_i . phi_i per net, then |theta_i|^2, then |phi_i|^2")),
                        (Port("head_next", _n_head(loop), 1, "xi_next up to the first weight"),
                         Port("metrics", len(STEP_METRICS), 1, "as ahv_cl_step's"),
                         Port("factors", 2 * len(NET_NAMES), 1,
                              "per net: theta_next = keep theta + learn phi (keep, learn)"))),
    )


def libm_calls_to_fast_math(body: str) -> str:
    """CasADi's sin and cos calls in the closed loop go to templates/fast_math.c.j2's versions
    (libm beyond their polynomial range): CasADi's printer has no hook for its math calls, and
    its output names no other identifier sin or cos."""
    return re.sub(r"\b(sin|cos)\(", r"ahv_cl_\1(", body)


def _n_head(loop: ClosedLoop) -> int:
    return loop.state_layout.offsets[f"theta_{NET_NAMES[0]}"]


def kernel_values(loop: ClosedLoop) -> dict:
    """What templates/rbf_kernel.c.j2 needs: every net's offsets, all of them compile-time."""
    xi, par = loop.state_layout.offsets, loop.param_layout.offsets
    nets, factors, phi = [], 0, 0
    for i, (name, size, inputs) in enumerate(zip(NET_NAMES, loop.structure.centres, NET_INPUTS)):
        n = axis_points(size, len(inputs))
        axes = [dict(input=j, points=par[f"axes_{name}"] + a * n, factors=factors + a * n)
                for a, j in enumerate(inputs)]
        nets.append(dict(name=name, n=n, size=size, theta=xi[f"theta_{name}"], phi=phi,
                         width=par["width"] + i, axes=axes))
        factors += n * len(inputs)
        phi += size
    return dict(nets=nets, n_axis=factors, n_phi=phi, math=math_constants())


def rollout_doc(loop: ClosedLoop) -> EmittedFunction:
    """Documentation of the template-rendered driver (its Function is a placeholder)."""
    s = loop.structure
    return EmittedFunction(
        ca.Function("ahv_cl_rollout", [], []),
        "The whole run in one call: log every run[AHV_RUN_LOG_EVERY] steps, accumulate metrics "
        "over every step, stop on divergence.",
        (Port("xi0", loop.state_layout.size, 1, "initial loop state (from ahv_cl_init)"),
         Port("P", loop.param_layout.size, 1, "parameters (AHV_P_ layout)"),
         Port("run", RUN_LAYOUT.size, 1, "run vector (AHV_RUN_ layout)"),
         Port("acc", len(SUMMARY_FIELDS), 1, "accumulators so far, zeros for a fresh run; "
                                             "a run split into calls passes summary on")),
        (Port("log", len(log_columns()), s.log_rows, "logged rows, one per column"),
         Port("xi_final", loop.state_layout.size, 1, "loop state at the last step reached"),
         Port("summary", len(SUMMARY_FIELDS), 1, ", ".join(SUMMARY_FIELDS) +
              " (status: 0 ok, 1 non-finite, 2 V <= 0, 3 |alpha|, 4 V envelope, 5 h envelope)")))


def logged_metrics() -> list[tuple[int, int]]:
    """(log column, metrics entry) of every quantity both hold (the commands, what the plant
    receives, u_v, u_h, the errors, the guard): the driver writes the step's values into the row
    logged at its t_k, so the log holds what the plant received, not the log function's
    recomputation of the same law (which the compiler may round otherwise)."""
    columns = log_columns()
    return [(columns.index(name), i) for i, name in enumerate(STEP_METRICS) if name in columns]


def controller_functions(loop: ClosedLoop) -> tuple[EmittedFunction, ...]:
    c = loop.controller
    x, ref = ca.SX.sym("x", 7), ca.SX.sym("ref", 4)
    cstate = ca.SX.sym("cstate", c.state_layout.size)
    P = ca.SX.sym("P", c.param_layout.size)
    law = c.law(x, ref, cstate, P)
    step = dense_function("ahv_ctrl_step", [x, ref, cstate, P],
                          [law.u, c.next_state(cstate, law, P, x, law.u), law.u_raw, law.guard],
                          ["x", "ref", "cstate", "P"], ["u", "cstate_next", "u_raw", "guard"])
    init = dense_function("ahv_ctrl_init", [x, ref, P], [c.initial_state(x, ref, P)],
                          ["x", "ref", "P"], ["cstate"])
    ins = (Port("x", 7, 1, "measured state V, h, gamma, alpha, q, eta, eta_dot (SI)"),
           Port("ref", 4, 1, "reference V_d [m/s], V_d' [m/s^2], h_d [m], h_d' [m/s]"))
    cs = Port("cstate", c.state_layout.size, 1, "controller state (AHV_CS_ layout)")
    cp = Port("P", c.param_layout.size, 1, "controller parameters (AHV_CP_ layout)")
    return (
        EmittedFunction(step, "One controller sample: commands now, controller state next.",
                        (*ins, cs, cp),
                        (Port("u", 2, 1, "commands eta_c [-], delta_e [rad], saturated"),
                         Port("cstate_next", c.state_layout.size, 1, "state for the next sample"),
                         Port("u_raw", 2, 1, "pseudo-controls u_v, u_h [m/s^4]"),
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
    """ahv_closed_loop.c/.h and ahv_controller.c/.h for one structure."""
    loop = ClosedLoop(derivation, structure)
    functions = closed_loop_functions(loop)
    source = casadi_source(CLOSED_LOOP_BASENAME, functions)
    body = libm_calls_to_fast_math(source.body)
    p_dt = loop.param_layout.offsets["dt"]
    driver = dict(n_xi=loop.state_layout.size, n_p=loop.param_layout.size, n_run=RUN_LAYOUT.size,
                  n_cols=len(log_columns()), log_rows=structure.log_rows,
                  n_metrics=len(STEP_METRICS), n_sum=len(SUMMARY_FIELDS), p_dt=p_dt,
                  n_plant_ref=loop.state_layout.offsets["act"], n_noise=len(NOISE_CHANNELS),
                  m={name: i for i, name in enumerate(STEP_METRICS)},
                  m_u_raw=STEP_METRICS.index("u_v"), n_terms=N_TERMS, n_zt=len(CHANNEL_STATE_NAMES),
                  shared=logged_metrics(),
                  run=RUN_LAYOUT.offsets, s={name: i for i, name in enumerate(SUMMARY_FIELDS)})
    loop_layouts = [layout_doc("Loop state xi", "AHV_XI", loop.state_layout),
                    layout_doc("Loop parameters P", "AHV_P", loop.param_layout),
                    layout_doc("Run vector", "AHV_RUN", RUN_LAYOUT)]
    summary = f"the RBF-DSC closed loop, structure {structure.centres} centres, " \
              f"{structure.log_rows} log rows (sha256 {structure.digest()[:16]})"
    files = {
        f"{CLOSED_LOOP_BASENAME}.c": render("closed_loop.c.j2", language="c", body=body,
                                            **driver, **kernel_values(loop), **common),
        f"{CLOSED_LOOP_BASENAME}.h": _header(
            CLOSED_LOOP_BASENAME, summary, (*functions, rollout_doc(loop)), _LOOP_NOTES,
            loop_layouts, source.declarations, render_plain("rollout_driver.h.j2"), common),
    }
    ctrl = controller_functions(loop)
    ctrl_source = casadi_source(CONTROLLER_BASENAME, ctrl)
    ctrl_layouts = [layout_doc("Controller state", "AHV_CS", controller_state_layout(structure)),
                    layout_doc("Controller parameters", "AHV_CP", controller_param_layout(structure))]
    files[f"{CONTROLLER_BASENAME}.c"] = render("c_source.c.j2", language="c",
                                               body=ctrl_source.body, **common)
    files[f"{CONTROLLER_BASENAME}.h"] = _header(
        CONTROLLER_BASENAME, summary.replace("closed loop", "controller"), ctrl, _CONTROLLER_NOTES,
        ctrl_layouts, ctrl_source.declarations, "", common)
    return files
