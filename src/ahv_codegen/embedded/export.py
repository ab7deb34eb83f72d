"""`ahv export`: the controller of a scenario as a folder for a flight computer.

The folder holds the controller's C (the committed one for the default structure, emitted for
the scenario's structure else, rbf-dsc-robust's estimator and observer included), the
scenario's parameter vector as a const array with one named offset per entry, the trim, the
closed loop's own exp/sin/cos, a Makefile and a CMake project with cross toolchains, the PIL
drivers and a README. Everything is rendered in memory, then the folder is renamed into place.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np

from ..compiled.params import run_inputs, step_counts, structure_of
from ..compiled.sources import committed_folder, loop_files
from ..core import controllers
from ..core.atomic import WriteError, describe
from ..core.errors import InputError
from ..core.scenario import model_of
from ..derive.loop_layout import (Layout, Structure, channel_state_names, controller_param_layout,
                                  loop_names, net_names)
from ..derive.model_def import ModelDefinition
from ..derive.models import BUILTIN
from ..sim.simulate import start_trim
from .targets import TARGETS

#: every function of the controller must fit this stack (-Wstack-usage), in bytes
STACK_BUDGET = 4096
#: the fields of P that follow the reference step (a new set-point means new values)
STEP_DEPENDENT = ("z_op",)
ROBUST_STEP_DEPENDENT = ("z_op", "z_scale")


@dataclass(frozen=True)
class Export:
    """One scenario's export: its resolved scenario, trim and controller parameter vector."""

    scenario: dict[str, Any]
    model: ModelDefinition
    structure: Structure  # the controller's (centres, estimator): delays and noise are the plant's
    x0: np.ndarray
    u0: np.ndarray
    P: np.ndarray
    layout: Layout


def refusal(s: dict[str, Any]) -> str | None:
    """Why the scenario's controller cannot be exported (None: it can). The controller C reads
    the measured state and the reference; rbf-dsc-robust's estimator pairs the measurement with
    the command it computed, which is what the plant receives only with ideal actuators, no
    command delay and no measurement delay (its predictor needs the loop's input history)."""
    model = model_of(s)
    if model.loop is None:
        return f"model {model.name!r} has no closed loop: it has no controller to export"
    if s["model"] not in BUILTIN:
        return f"the export flies builtin models only ({', '.join(BUILTIN)})"
    if controllers.spec(s["controller"]).estimator:
        act, delay = s["actuators"], s["delay"]
        held = [f"actuators.{k} = {v:g}" for k, v in act.items() if v > 0]
        held += [f"delay.{k} = {v:g}" for k, v in delay.items() if v > 0]
        if held:
            return (f"controller {s['controller']}: its estimator pairs the measurement with its "
                    f"own command, which the plant does not receive with {', '.join(held)}")
    return None


def prepare(s: dict[str, Any]) -> Export:
    """The export of the resolved scenario s, or an InputError saying why there is none."""
    why = refusal(s)
    if why:
        raise InputError(f"--scenario {s['name']}: cannot export: {why}")
    model, full = model_of(s), structure_of(s)
    structure = Structure(centres=full.centres, estimator=full.estimator)
    point = start_trim(s)
    inputs = run_inputs(s, point.state, point.input)
    layout = controller_param_layout(structure, model=model)
    return Export(s, model, structure, inputs.x0, inputs.u0, inputs.P[:layout.size], layout)


def check_seconds(s: dict[str, Any], seconds: float) -> None:
    """The PIL run's length: a positive whole number of steps within the scenario."""
    if not 0 < seconds <= s["t_final"]:
        raise InputError(f"--seconds: must be in (0, {s['t_final']:g}] (the scenario's t_final), "
                         f"got {seconds:g}")


def controller_sources(e: Export) -> dict[str, str]:
    """<prefix>_controller.c/.h: the committed files for the model's default structure, else
    emitted for the export's structure into the build cache (as the FMUs' are)."""
    files = loop_files(e.structure, e.model.name, loop_names(e.model).controller)
    return {name: data.decode() for name, data in files.items()}


def element_names(e: Export, field: str, size: int) -> list[str]:
    """A name per entry of a field of P: the net, channel state or input it belongs to where
    the field has one entry for each, its index else."""
    model = e.model
    if size == 1:
        return [""]
    if field in ("z_op", "z_scale"):
        return list(channel_state_names(model))
    if field.startswith("u_") and size == model.n_inputs:
        return list(model.input_names)
    if size == len(net_names(model)) and field not in ("est_weight", "obs_gain"):
        return list(net_names(model))
    if size == model.n_states:
        return list(model.state_names)
    if size == model.n_params:
        return list(model.param_names)
    return [str(i) for i in range(size)]


def entries(e: Export) -> list[dict[str, str]]:
    """One record per entry of P: its macro, offset, label, the field's doc and the value."""
    P = loop_names(e.model).PREFIX
    out = []
    for f in e.layout.fields:
        base = e.layout.offsets[f.name]
        for k, element in enumerate(element_names(e, f.name, f.size)):
            suffix = f"_{element.upper()}" if element else ""
            label = f"{f.name}[{k}] ({element})" if element else f.name
            out.append(dict(macro=f"{P}_PARAM_{f.name.upper()}{suffix}", offset=base + k,
                            label=label, doc=f.doc, value=repr(float(e.P[base + k]))))
    return out


def _quantities(quantities, values: np.ndarray) -> list[dict[str, str]]:
    return [dict(name=q.name, unit=q.unit, value=repr(float(v))) for q, v in zip(quantities, values)]


def template_values(e: Export, seconds: float) -> SimpleNamespace:
    """What every template of templates/embedded/ is rendered with."""
    model, names, s = e.model, loop_names(e.model), e.scenario
    robust = controllers.spec(s["controller"]).estimator
    ref0 = [dict(name=n, value=repr(float(v))) for o, i in zip(model.outputs, model.output_indices)
            for n, v in ((f"{o.state}_d", e.x0[i]), (f"{o.state}_d'", 0.0))]
    n_steps, log_every, k_switch = step_counts(s | {"t_final": seconds})
    z_op = e.layout.offsets["z_op"]
    ref, unc = s["reference"], s["uncertainty"]
    return SimpleNamespace(
        prefix=names.prefix, PREFIX=names.PREFIX, controller=names.controller,
        ctrl_step=names.ctrl_step, ctrl_init=names.ctrl_init, lib=f"{names.prefix}_ctrl",
        params=f"{names.prefix}_ctrl_params", PARAMS=f"{names.PREFIX}_CTRL_PARAMS",
        params_array=f"{names.prefix}_ctrl_params", math_header=f"{names.prefix}_own_math.h",
        model=f"{names.prefix}_model", dynamics=f"{names.prefix}_dynamics",
        scenario=s["name"], controller_name=s["controller"], entries=entries(e),
        step_dependent=ROBUST_STEP_DEPENDENT if robust else STEP_DEPENDENT,
        n_x=model.n_states, n_u=model.n_inputs, n_y=len(model.outputs), n_ref=len(ref0),
        n_p=model.n_params, state_names=model.state_names, input_names=model.input_names,
        param_names=model.param_names, output_states=[o.state for o in model.outputs],
        ref_doc=", ".join(r["name"] for r in ref0),
        x0=_quantities(model.states, e.x0), u0=_quantities(model.inputs, e.u0), ref0=ref0,
        trim_text=", ".join(f"{n} = {v:.6g}" for n, v in zip(model.trim.conditions,
                                                              (e.x0[model.state_index(c)]
                                                               for c in model.trim.conditions))),
        z_op_text=", ".join(f"{names.PREFIX}_PARAM_Z_OP_{n.upper()} = {e.P[z_op + i]:.10g}"
                            for i, n in enumerate(channel_state_names(model))
                            if n in [o.state for o in model.outputs]),
        stack_budget=STACK_BUDGET, demo_steps=1000, robust=robust,
        pil=SimpleNamespace(seconds=seconds, n_steps=n_steps, log_every=log_every,
                            k_switch=k_switch, a1=repr(float(ref["a1"])), a0=repr(float(ref["a0"])),
                            p_true=[repr(float(v)) for v in unc["delta"] * np.array(unc["signs"])],
                            ref_cmd=[repr(float(e.x0[i] + ref[f"d{o.state}"]))
                                     for o, i in zip(model.outputs, model.output_indices)],
                            output_indices=list(model.output_indices)))


def export_files(e: Export, seconds: float = 20.0, resources: str = "") -> dict[str, str]:
    """Every file of the export folder, by its path inside it."""
    from ..derive.math_constants import math_constants  # the emission side, on demand
    from ..derive.render import render, render_plain

    check_seconds(e.scenario, seconds)
    v = template_values(e, seconds)
    common = dict(source="templates/embedded/ and the scenario " + repr(e.scenario["name"]),
                  table_digest=e.model.table_digest())

    def c(template: str, **extra: Any) -> str:
        return render(f"embedded/{template}", language="c", e=v, **common, **extra)

    model_dir = committed_folder(e.model)
    files = dict(controller_sources(e))
    files.update({
        f"{v.params}.h": c("ctrl_params.h.j2"),
        f"{v.params}.c": c("ctrl_params.c.j2"),
        v.math_header: c("own_math.h.j2", prefix=v.prefix, math=math_constants()),
        f"{v.controller}_own_math.c": c("own_math.c.j2", wrapped=v.controller,
                                         why="the Makefile's OWN_MATH=1 (the default)"),
        f"{v.prefix}_ctrl_demo.c": c("demo.c.j2"),
        "Makefile": render("embedded/Makefile.j2", language="make", e=v, **common),
        "CMakeLists.txt": render("embedded/CMakeLists.txt.j2", language="make", e=v, **common),
        "cortex-m7/start.c": c("m7_start.c.j2"),
        "cortex-m7/mps2_an500.ld": c("m7_linker.ld.j2"),
        "pil/pil_scenario.h": c("pil_scenario.h.j2"),
        "pil/pil_plant.h": c("pil_plant.h.j2"),
        "pil/pil_plant.c": c("pil_plant.c.j2"),
        "pil/pil_ctrl.h": c("pil_ctrl.h.j2"),
        "pil/pil_ctrl.c": c("pil_ctrl.c.j2"),
        "pil/pil_target.c": c("pil_target.c.j2"),
        "pil/pil_host.c": c("pil_host.c.j2"),
        "pil/pil_loop.c": c("pil_loop.c.j2"),
        f"pil/{v.model}_own_math.c": c("own_math.c.j2", wrapped=v.model,
                                        why="so the PIL's plant gives the same bits on every target"),
        f"pil/{v.model}.c": (model_dir / f"{v.model}.c").read_text(),
        f"pil/{v.model}.h": (model_dir / f"{v.model}.h").read_text(),
        "README.md": render_plain("embedded/README.md.j2", e=v, resources=resources, **common)
                     + "\n",
    })
    for t in TARGETS.values():
        if t.name != "native":
            link = f"{_m7_link(t)}" if t.bare else ""
            files[f"cmake/{t.name}.cmake"] = render(
                "embedded/toolchain.cmake.j2", language="make", **common,
                t=SimpleNamespace(name=t.name, summary=t.summary, apt=t.apt, bare=t.bare,
                                  processor=t.processor, cc=t.cc, arch=t.arch, link=link,
                                  link_cmake=link))
    return files


def _m7_link(t) -> str:
    from .targets import M7_LINK

    return f"{M7_LINK} -T ${{CMAKE_CURRENT_LIST_DIR}}/../cortex-m7/mps2_an500.ld"


def write_folder(out: Path, files: dict[str, str]) -> None:
    """Write files into a fresh folder beside out, then rename it to out (an existing export
    there is replaced whole; anything else at out is refused before writing)."""
    if out.exists() and not (out.is_dir() and (not any(out.iterdir()) or (out / "Makefile").exists())):
        raise InputError(f"--out {out}: exists and is not an export folder (nor empty)")
    parent = out.resolve().parent
    tmp = None
    try:
        parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(dir=parent, prefix=f".{out.name}.", suffix=".tmp"))
        for name, text in files.items():
            path = tmp / name
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(text)
        os.chmod(tmp, 0o755)
        if out.exists():
            old = Path(tempfile.mkdtemp(dir=parent, prefix=f".{out.name}.", suffix=".old"))
            os.replace(out, old / "export")
            os.replace(tmp, out)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, out)
        tmp = None
    except OSError as exc:
        raise WriteError(describe(out, exc, "choose another --out")) from None
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
