"""The files of generated/: computed in memory, then written atomically or compared.

`generated_files(model)` is the whole emission of one model: a mapping from file name to text,
a pure function of the model definition, the templates and the CasADi version, so two runs
give the same bytes. The default model's files go to generated/, every other builtin model's
to generated/<name>/.
"""

from __future__ import annotations

import difflib
from pathlib import Path
from types import SimpleNamespace

from ..core.atomic import write_atomic
from .c_emit import casadi_source
from .decoupling import check_decoupling
from .loop_emit import closed_loop_files
from .loop_layout import Structure, default_structure
from .model_def import ModelDefinition, unit_suffix
from .models import DEFAULT_MODEL, regenerate_command
from .python_emit import MATH_NAMES, python_function
from .render import render
from .terms import derive, drift_entries, input_matrix_entries, model_functions


def common_values(model: ModelDefinition, source: str | None = None) -> dict:
    """What every template of one model is rendered with (preamble, names, prefix)."""
    return dict(source=source or model.source, table_digest=model.table_digest(),
                regenerate=regenerate_command(model), prefix=model.prefix, state_names=model.state_names,
                input_names=model.input_names, param_names=model.param_names)


def example_names(model: ModelDefinition) -> dict[str, list[tuple[str, str]]]:
    """Per line the example prints, the (name, unit) of each of its numbers, in order."""
    return {"trim": [(n, model.unit_of(n)) for n in model.trim.unknowns],
            "x": [(q.name, q.unit) for q in model.states],
            **{f"f_{o.short}": [entry] for o, entry in zip(model.outputs, drift_entries(model))},
            "B": [entry for row in input_matrix_entries(model) for entry in row]}


def example_values(model: ModelDefinition) -> SimpleNamespace:
    """What templates/example.c.j2 needs: the trim problem and the Lie outputs, as C text; the
    comment line naming each printed line's numbers ("# x: V [m/s], h [m], ..."), a C string."""
    t = model.trim
    heads = {key: (f"# {key}: " + ", ".join(f"{n} [{u}]" for n, u in entries))
             .replace("\\", "\\\\").replace('"', '\\"')
             for key, entries in example_names(model).items()}
    macros = [f"CRUISE_{n.upper()}" for n in t.conditions]
    values = {n: m for n, m in zip(t.conditions, macros)}
    values.update({n: f"z[{i}]" for i, n in enumerate(t.unknowns)})
    n_y, n_u = len(model.outputs), model.n_inputs
    suffix = {n: unit_suffix(model, n) for n in t.conditions + t.unknowns}
    bounds = [dict(index=i, name=n, bound=repr(float(b)), positive=n in t.positive,
                   unit=suffix[n], limit=f"0..{b}" if n in t.positive else f"{b}")
              for i, (n, b) in enumerate(zip(t.unknowns, t.bounds))]
    return SimpleNamespace(
        what=t.what, noun=model.noun, heads=heads, point_label="cruise point", n=len(t.unknowns), n_x=model.n_states,
        n_p=model.n_params, n_y=n_y, n_u=n_u, outputs=model.outputs,
        p_zeros=", ".join("0" for _ in model.params),
        unknowns=", ".join(t.unknowns), condition_names=", ".join(t.conditions),
        condition_args=", ".join(f"double {n}" for n in t.conditions),
        condition_macros=", ".join(macros),
        condition_formats=", ".join(f"{n} = %g {model.unit_of(n)}" for n in t.conditions),
        conditions_port=t.conditions_port, where_format=", ".join(f"{n} = %g{suffix[n]}" for n in t.conditions), bounds=bounds,
        conditions=[dict(macro=m, value=repr(v), unit=model.unit_of(n))
                    for n, m, v in zip(t.conditions, macros, model.operating_point)],
        x_values=[values.get(n, "0.0") for n in model.state_names],
        channel_decls=", ".join(f"y{o.short}[{o.degree}]" for o in model.outputs),
        lie_outputs=[f"y{o.short}" for o in model.outputs] + ["f", "B"],
        b_layout=", ".join(f"B[{j * n_y + i}] = b{i + 1}{j + 1}"
                           for j in range(n_u) for i in range(n_y)),
        b_row_major=[j * n_y + i for i in range(n_y) for j in range(n_u)],
        g17=lambda n: " %.17g" * n,
        items=lambda name, idx: ", ".join(f"{name}[{i}]" for i in idx))


def model_files(model: ModelDefinition = DEFAULT_MODEL) -> dict[str, str]:
    """The model's own files (C source and header, example, Makefile, Python print), by name."""
    base = f"{model.prefix}_model"
    derivation = derive(model)
    check_decoupling(derivation)
    functions = model_functions(derivation)
    source = casadi_source(base, functions)
    common = common_values(model)
    summary_title = model.summary[:1].upper() + model.summary[1:]
    files = {
        f"{base}.c": render("c_source.c.j2", language="c", body=source.body, **common),
        f"{base}.h": render(
            "c_header.h.j2", language="c", header_name=f"{base}.h",
            summary=f"{model.summary} and its exact feedback-linearisation terms",
            functions=functions, notes=(), layouts=(), guard=f"{base.upper()}_H",
            declarations=source.declarations, extra_declarations="", **common),
        f"{model.prefix}_example.c": render(
            "example.c.j2", language="c", ex=example_values(model),
            trim_guess=[repr(v) for v in model.trim.guess], trim_max_iter=model.trim.max_iter,
            trim_step_tol=repr(model.trim.step_tol), **common),
        "Makefile": render("Makefile.j2", language="make", point_label="cruise point", **common),
        f"{base}_py.py": render(
            "model_py.py.j2", language="python", math_names=MATH_NAMES, summary_title=summary_title,
            functions=[python_function(f.function) for f in functions], **common),
    }
    return files


def generated_files(model: ModelDefinition = DEFAULT_MODEL) -> dict[str, str]:
    """Every file of one model's generated folder, by name: the model's own files and, for a
    model the closed loop can fly (model.loop), the default structure's loop and controller."""
    files = model_files(model)
    if model.loop is not None:
        files.update(closed_loop_files(derive(model), default_structure(model),
                                        common_values(model)))
    return files


def structure_files(structure: Structure, model: ModelDefinition = DEFAULT_MODEL) -> dict[str, str]:
    """The closed-loop and controller files of one (non-default) structure."""
    common = common_values(model, "derive/ (on demand, for this structure) and templates/")
    return closed_loop_files(derive(model), structure, common)


def write(out_dir: Path, files: dict[str, str]) -> list[Path]:
    """Write files into out_dir, each through a temporary file renamed into place."""
    written = []
    for name, text in sorted(files.items()):
        path = out_dir / name
        path.parent.mkdir(parents=True, exist_ok=True)
        write_atomic(path, text.encode())
        written.append(path)
    return written


def differences(out_dir: Path, files: dict[str, str]) -> list[str]:
    """Unified diffs between what generation gives and what out_dir holds (empty: identical)."""
    diffs = []
    for name, text in sorted(files.items()):
        path = out_dir / name
        current = path.read_text() if path.exists() else ""
        if current != text:
            diff = difflib.unified_diff(current.splitlines(True), text.splitlines(True),
                                        f"{path} (committed)", f"{name} (regenerated)", n=2)
            diffs.append("".join(list(diff)[:60]))
    return diffs
