"""The package's layout, read from its parsed imports: subpackages by stage, imports pointing one
way (core <- compiled <- sim <- studies / report / fmu <- cli), no circles, no private names
across modules, the symbolic side off the runtime's import path, no module over 500 lines; and
every command reachable as `ahv <command>` and by its old entry point."""

from __future__ import annotations

import ast
import os
import subprocess
import sys
from pathlib import Path

import pytest

from ahv_codegen.cli import COMMANDS
from ahv_codegen.core.paths import PROJECT_ROOT

SRC = PROJECT_ROOT / "src" / "ahv_codegen"
DERIVE = PROJECT_ROOT / "derive"
#: Each subpackage's rank: a module may import its own subpackage and those of lower rank only.
RANKS = {"core": 0, "compiled": 1, "sim": 2, "oracle": 2.5, "studies": 3, "report": 3, "fmu": 3,
         "embedded": 3, "tune": 3.5, "cli": 4}
#: derive's plain tables (no CasADi, no SX): what the runtime may import at the top of a module.
TABLES = ("ahv_codegen.derive.models", "ahv_codegen.derive.model_def",
          "ahv_codegen.derive.loop_layout", "ahv_codegen.derive.trim_solve",
          "ahv_codegen.derive.allocation", "ahv_codegen.derive.plant_map")
#: The old entry points, each an alias of `ahv <command>`: `python -m ahv_codegen.<name>`.
ALIASES = ("sim", "report", "campaign", "margin", "conditions", "bench", "cruise", "prebuild",
           "fmu", "derive", "export", "pil", "oracle", "tune")
MAX_LINES = 500


def module_name(path: Path) -> str:
    root, prefix = (DERIVE, ("ahv_codegen", "derive")) if path.is_relative_to(DERIVE) \
        else (SRC, ("ahv_codegen",))
    parts = (*prefix, *path.relative_to(root).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


#: Every module written by hand: the runtime and the symbolic side, derive/models included (the
#: emitted Python prints in generated/ are output, like the C).
FILES = {module_name(p): p for p in sorted([*SRC.rglob("*.py"), *DERIVE.rglob("*.py")])}


def imports(name: str) -> list[tuple[str, str | None, bool]]:
    """(imported module, imported name or None, at the module's top level) of module name; a
    `from package import module` counts as importing that module."""
    path = FILES[name]
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    tree = ast.parse(path.read_text())
    top = set(map(id, tree.body))
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(a.name, None, id(node) in top) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module != "__future__":
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                source = ".".join(base + ([node.module] if node.module else []))
            else:
                source = node.module
            for a in node.names:
                target = f"{source}.{a.name}" if f"{source}.{a.name}" in FILES else source
                found.append((target, a.name, id(node) in top))
    return [(m, n, t) for m, n, t in found if m == "ahv_codegen" or m.startswith("ahv_codegen.")]


def stage(module: str) -> str | None:
    """The subpackage (core, compiled, ...) of a module; None for the package's top level, its
    aliases and derive."""
    parts = module.split(".")
    return parts[1] if len(parts) > 2 and parts[1] in RANKS else \
        (parts[1] if len(parts) == 2 and parts[1] in RANKS else None)


def is_alias(module: str) -> bool:
    """A `python -m` entry point: a __main__ module, or an alias package's __init__."""
    parts = module.split(".")
    return parts[-1] == "__main__" or (len(parts) == 2 and parts[1] in ALIASES
                                       and parts[1] not in RANKS and parts[1] != "derive")


def test_every_subpackage_says_its_job_and_what_it_may_import() -> None:
    for name in [*RANKS, "derive"]:
        doc = ast.get_docstring(ast.parse(FILES[f"ahv_codegen.{name}"].read_text())) or ""
        assert name == "derive" or "May import" in doc, name
        assert len(doc) > 80, name


def test_imports_point_one_way() -> None:
    wrong = []
    for name in FILES:
        if is_alias(name):
            assert all(m.startswith("ahv_codegen.cli") for m, _, _ in imports(name)), name
            continue
        mine = stage(name)
        for target, _, at_top in imports(name):
            theirs = stage(target)
            if name.startswith("ahv_codegen.derive"):  # the symbolic side: itself and core
                if not (target.startswith("ahv_codegen.derive") or theirs == "core"):
                    wrong.append(f"{name} -> {target}")
            elif target.startswith("ahv_codegen.derive"):
                symbolic = not target.startswith(TABLES)
                if symbolic and at_top and mine != "fmu":  # SX only where code is made
                    wrong.append(f"{name} -> {target} (the symbolic side, at import)")
            elif mine is not None and theirs is not None:
                if RANKS[theirs] > RANKS[mine] or (RANKS[theirs] == RANKS[mine] and theirs != mine):
                    wrong.append(f"{name} -> {target}")
            elif mine is not None and theirs is None and target != "ahv_codegen":
                wrong.append(f"{name} -> {target} (an alias)")
    assert wrong == []


def test_no_private_name_is_imported_from_another_module() -> None:
    private = [f"{name} takes {target}.{n}" for name in FILES for target, n, _ in imports(name)
               if n and n.startswith("_") and target != name]
    assert private == []


def test_the_top_level_imports_have_no_circle() -> None:
    graph = {name: {m for m, _, top in imports(name) if top and m in FILES and m != name}
             for name in FILES}
    state: dict[str, int] = {}
    circles = []

    def visit(node: str, path: list[str]) -> None:
        state[node] = 1
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 1:
                circles.append(path[path.index(nxt):] + [nxt] if nxt in path else [node, nxt])
            elif nxt not in state:
                visit(nxt, [*path, nxt])
        state[node] = 2

    for name in sorted(graph):
        if name not in state:
            visit(name, [name])
    assert circles == []


def test_only_the_command_line_parses_arguments() -> None:
    parsing = [name for name, path in FILES.items()
               if any(isinstance(n, (ast.Import, ast.ImportFrom)) and "argparse" in
                      [a.name for a in n.names] + [getattr(n, "module", None)]
                      for n in ast.walk(ast.parse(path.read_text())))]
    assert parsing and all(stage(n) == "cli" for n in parsing), parsing


def test_no_module_is_over_500_lines() -> None:
    assert any(path.is_relative_to(DERIVE / "models") for path in FILES.values())
    long = {name: n for name in FILES
            if (n := len(FILES[name].read_text().splitlines())) > MAX_LINES}
    assert long == {}


def run(*argv: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "COLUMNS": "100"}
    return subprocess.run(argv, capture_output=True, text=True, timeout=120, env=env,
                          cwd=PROJECT_ROOT)


def test_ahv_help_lists_every_command_with_its_summary() -> None:
    done = run(sys.executable, "-c", "import sys; from ahv_codegen.cli import main; "
                                     "sys.exit(main(['--help']))")
    assert done.returncode == 0, done.stderr
    listed = [line.split()[0] for line in done.stdout.splitlines() if line.startswith("  ")]
    assert listed == list(COMMANDS) and set(ALIASES) <= set(listed)
    for name, command in COMMANDS.items():
        assert f"  {name}" in done.stdout and command.summary in " ".join(done.stdout.split())


def test_an_unknown_command_is_one_line_and_exit_2() -> None:
    done = run(sys.executable, "-c", "import sys; from ahv_codegen.cli import main; "
                                     "sys.exit(main(['simulate']))")
    assert done.returncode == 2 and done.stdout == ""
    assert done.stderr.count("\n") == 1 and "'simulate'" in done.stderr


@pytest.mark.parametrize("name", ALIASES)
def test_every_command_answers_help_by_each_of_its_names(name: str) -> None:
    """`ahv <name> --help` and `python -m ahv_codegen.<name> --help`: its usage with every
    option explained, nothing done (prebuild compiles nothing, cruise trims nothing)."""
    for argv in ([sys.executable, "-c", "import sys; from ahv_codegen.cli import main; "
                                        f"sys.exit(main(['{name}', '--help']))"],
                 [sys.executable, "-m", f"ahv_codegen.{name}", "--help"]):
        done = run(*argv)
        assert done.returncode == 0 and done.stderr == "", (argv, done.stderr)
        text = done.stdout
        assert text.startswith(f"usage: ahv {name}"), text
        description = text.split("\n\n")[1]
        assert description.rstrip().endswith("."), description  # a sentence, not cut off
        options = [line for line in text.splitlines() if line.startswith("  -")]
        assert options and all(len(line.split("  ")) > 1 for line in options)
        for block in text.split("options:\n")[1].split("\n  -")[1:]:
            assert len(block.split(None, 1)) == 2 and "  " in block.strip(), block  # has help


def test_the_old_scripts_and_python_m_ahv_codegen_are_aliases() -> None:
    import tomllib

    scripts = tomllib.loads((PROJECT_ROOT / "pyproject.toml").read_text())["project"]["scripts"]
    assert scripts["ahv"] == "ahv_codegen.cli:main"
    for script, target in scripts.items():
        if script == "ahv":
            continue
        command = script.removeprefix("ahv-")
        module, _, attr = target.partition(":")
        assert command in COMMANDS and module == "ahv_codegen.cli.scripts" and attr == command
        done = run(sys.executable, "-c", f"import sys; from {module} import {attr}; "
                                         f"sys.exit({attr}(['--help']))")
        assert done.returncode == 0 and done.stdout.startswith(f"usage: ahv {command}")
    done = run(sys.executable, "-m", "ahv_codegen", "--help")
    assert done.returncode == 0 and done.stdout.startswith("usage: ahv sim")
    installed = Path(sys.executable).parent  # the console scripts of this environment
    done = run(str(installed / "ahv"), "--help")
    assert done.returncode == 0 and [line.split()[0] for line in done.stdout.splitlines()
                                     if line.startswith("  ")] == list(COMMANDS)
    for script in scripts:
        done = run(str(installed / script), *(["sim"] if script == "ahv" else []), "--help")
        assert done.returncode == 0 and done.stdout.startswith("usage: ahv "), script
