"""The README and the documentation site: the README stays a front door (size, one row and one
page per command, CI's test command), its Table 5 and C example are what the files and the
compiler say, the guarantees cite tests that exist, and the generated pages cover every key.
(`make docs`, which `make test` runs, builds the site strictly: broken links fail there.)"""

from __future__ import annotations

import importlib.util
import json
import re
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

from ahv_codegen.cli import COMMANDS
from ahv_codegen.core import controllers
from ahv_codegen.core import scenario
from ahv_codegen.core.paths import PROJECT_ROOT

README = PROJECT_ROOT / "README.md"
DOCS = PROJECT_ROOT / "docs"
MAX_README_BYTES = 12 * 1024


def _pages():
    spec = importlib.util.spec_from_file_location("docs_pages", DOCS / "gen" / "pages.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


pages = _pages()


def test_the_readme_is_a_front_door_of_at_most_12_kb() -> None:
    assert len(README.read_bytes()) <= MAX_README_BYTES


def readme_table5() -> list[tuple[str, str, list[str], str]]:
    """(controller, Delta, the six numbers, the paper column) per row of the README's Table 5."""
    rows = []
    for line in README.read_text().splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if cells and cells[0] in controllers.NAMES:
            rows.append((cells[0], cells[1], cells[2:8], cells[8] if len(cells) > 8 else ""))
    return rows


def test_the_readmes_table5_is_the_committed_compare_json() -> None:
    """Every row of the README's Table 5 is a run of docs/results/compare.json as printed, in
    its order, and the paper column is the paper's Table 5 beside its controllers at 20 %."""
    committed = pages.table5_rows(json.loads((DOCS / "results" / "compare.json").read_text()))
    readme = readme_table5()
    assert [(c, d, n) for c, d, n, _ in readme] == committed
    for controller, delta, _, paper in readme:
        if controller in controllers.PAPER_TABLE5 and delta == "20 %":
            rms_V, rms_h = controllers.PAPER_TABLE5[controller]
            assert paper.startswith(f"{rms_V:.3f} / {rms_h:.3f}"), controller


def test_every_command_has_a_readme_row_and_a_page_in_the_site() -> None:
    """A new command gets its README row (its summary, linking its page) and its page in the
    site's navigation."""
    readme = README.read_text()
    nav = (PROJECT_ROOT / "mkdocs.yml").read_text()
    for name, command in COMMANDS.items():
        page = f"docs/commands/{name}.md"
        assert (PROJECT_ROOT / page).is_file(), page
        assert f"| `ahv {name}` | {command.summary} | [{page}]({page}) |" in readme, name
        assert re.search(rf"^\s+- {name}: commands/{name}\.md$", nav, re.M), name


def test_ci_runs_the_readmes_test_command() -> None:
    """.ci/run's one command after its installs is `make test`, the README's, which builds the
    documentation too."""
    run = [line.strip() for line in (PROJECT_ROOT / ".ci" / "run").read_text().splitlines()
           if line.strip() and not line.startswith("#")]
    assert run[-1] == "make test"
    assert re.search(r"^make test\s+#", README.read_text(), re.M)
    makefile = (PROJECT_ROOT / "Makefile").read_text()
    assert re.search(r"^test: .*\bdocs\b", makefile, re.M)
    assert re.search(r"^docs: .*\n\t.*mkdocs build --strict", makefile, re.M)


def cited_tests(table: str) -> list[tuple[str, str, str]]:
    """(guarantee, test file, test function or '') for every test a guarantees row cites; a
    `::name` without a file belongs to the file cited before it in the same cell."""
    found = []
    for line in table.splitlines():
        if not line.startswith("| ") or line.startswith("| guarantee"):
            continue
        claim, cell = line.rstrip().rstrip("|").rsplit("|", 1)
        current = ""
        for ref in re.findall(r"`((?:tests/[\w/]+\.py)?(?:::[\w*]+)?)`", cell):
            path, _, function = ref.partition("::")
            current = path or current
            found.append((claim.strip("| "), current, function))
    return found


def missing_tests(table: str) -> list[str]:
    out = []
    for claim, path, function in cited_tests(table):
        file = PROJECT_ROOT / path
        if not path or not file.is_file():
            out.append(f"{path or '(no file)'}: missing ({claim[:60]})")
            continue
        name = re.escape(function.rstrip("*")) + (r"\w*" if function.endswith("*") else r"\b")
        if function and not re.search(rf"^\s*def {name}", file.read_text(), re.M):
            out.append(f"{path}::{function}: no such test ({claim[:60]})")
    return out


def test_every_test_the_guarantees_cite_exists_and_holds_the_claims_function() -> None:
    table = (DOCS / "guarantees.md").read_text()
    assert len(cited_tests(table)) > 50
    assert missing_tests(table) == []


def test_a_guarantee_citing_a_test_that_is_gone_is_found() -> None:
    """The check above on rows it must refuse: a file that is gone, a function that is not in
    its file, a continuation `::name` of the file before it."""
    table = ("| gone | `tests/test_fd_trajectory.py` |\n"
             "| renamed | `tests/test_trim.py::test_no_such_thing*` |\n"
             "| continued | `tests/test_docs.py::test_ci_runs*`, `::test_absent` |\n")
    assert [m.split(":")[0] for m in missing_tests(table)] == [
        "tests/test_fd_trajectory.py", "tests/test_trim.py", "tests/test_docs.py"]


def test_the_scenario_page_lists_every_key_the_validator_accepts() -> None:
    """Each key of the schema appears with what it accepts; paper.toml's comments come along."""
    text = pages.scenario_keys()
    for key, rule in scenario.SCHEMA.items():
        rules = rule.items() if isinstance(rule, dict) else [("", rule)]
        for sub, r in rules:
            name = f"{key}.{sub}" if sub else key
            assert f"| `{name}` | {r.describe()} |" in text, name
    assert "s: controller sample time and RK4 step" in text  # dt's comment
    assert "leaving it stops the run as diverged" in text  # [envelope]'s


def test_the_readmes_c_example_compiles_as_strict_c99(tmp_path: Path) -> None:
    cc = shutil.which("gcc") or shutil.which("cc")
    if cc is None:
        pytest.skip("no C compiler")
    block = re.search(r"```c\n(.*?)```", README.read_text(), re.S).group(1)
    source = tmp_path / "example.c"
    source.write_text(block)
    subprocess.run([cc, "-std=c99", "-pedantic", "-Wall", "-Wextra", "-Werror",
                    "-Wno-unused-parameter", "-I", str(PROJECT_ROOT / "generated"), "-c",
                    str(source), "-o", str(tmp_path / "example.o")], check=True)


def test_the_cli_reference_has_every_commands_help() -> None:
    text = pages.cli()
    for name in COMMANDS:
        assert f"## ahv {name}\n" in text and f"usage: ahv {name}" in text, name


@pytest.mark.slow
def test_the_committed_table5_is_what_sim_compare_gives(tmp_path: Path) -> None:
    """docs/results/compare.json is what `ahv sim --compare` writes now, to the printed digits:
    the paper's controller and the others cannot move without the committed file (and the
    README's table, checked above) moving with them."""
    subprocess.run([sys.executable, "-m", "ahv_codegen.sim", "--compare", "--quiet", "--out",
                    str(tmp_path)], check=True)
    fresh = json.loads((tmp_path / "compare.json").read_text())
    committed = json.loads((DOCS / "results" / "compare.json").read_text())
    assert pages.table5_rows(fresh) == pages.table5_rows(committed)
    assert [m["status"] for m in fresh] == [m["status"] for m in committed]


@pytest.mark.slow
def test_the_committed_conditions_table_is_what_conditions_gives(tmp_path: Path) -> None:
    """docs/results/conditions.md is what `ahv conditions` writes now for the four controllers
    (each cell to its printed digits, every status and divergence time)."""
    subprocess.run([sys.executable, "-m", "ahv_codegen.conditions", "--controller",
                    *controllers.NAMES, "--out", str(tmp_path)], check=True,
                   stdout=subprocess.DEVNULL)
    committed = (DOCS / "results" / "conditions.md").read_text()
    assert (tmp_path / "conditions.md").read_text() == committed


@pytest.mark.slow
@pytest.mark.parametrize("name", [f"margin-{controllers.DEFAULT}.json",
                                  f"margin-{controllers.DEFAULT}-tuned.json"])
def test_the_committed_margin_of_the_papers_controller_is_what_margin_gives(
        name: str, tmp_path: Path) -> None:
    """docs/results/margin-rbf-dsc.json's margin, first failure and trim ceiling (and those of
    the paper's law tuned, margin-rbf-dsc-tuned.json, scenario paper-tuned) are what `ahv margin
    --controller rbf-dsc [--scenario paper-tuned]` finds now: its bisection run over the
    committed bracket (the committed margin's two ends, a width within the tolerance, so the
    statement's Delta that holds and the one that fails, with its first failure, are flown
    again: two campaigns instead of the whole bisection's eight)."""
    committed = json.loads((DOCS / "results" / name).read_text())
    lo, hi = committed["delta_margin"], committed["upper_bound"]
    subprocess.run([sys.executable, "-m", "ahv_codegen.margin", "--controller",
                    committed["controller"], "--scenario", committed["scenario"], "--quiet",
                    "--bracket", repr(lo), repr(hi), "--out", str(tmp_path)], check=True)
    fresh = json.loads((tmp_path / "margin.json").read_text())
    assert [t["delta"] for t in fresh["tried"]] == [lo, hi]
    for key in ("statement", "first_failure", "trim_ceiling"):
        assert fresh[key] == committed[key], key


@pytest.mark.slow
def test_the_fmpy_snippet_runs_the_papers_experiment(tmp_path: Path, monkeypatch) -> None:
    """docs/commands/fmu.md's fmpy block, run as printed against freshly built FMUs: its closed
    loop switches the uncertainty on at 80 s, so its altitude error after the switch is Table
    5's for rbf-dsc at 20 % (sampled every 10 ms; without the switch it would be ~1e-6 m)."""
    subprocess.run([sys.executable, "-m", "ahv_codegen.fmu", "--out", str(tmp_path / "dist")],
                   check=True, stdout=subprocess.DEVNULL)
    block = re.search(r"```python\n(.*?)```", (DOCS / "commands" / "fmu.md").read_text(),
                      re.S).group(1)
    monkeypatch.chdir(tmp_path)
    names: dict = {}
    exec(compile(block, "fmu.md", "exec"), names)
    loop = names["loop"]
    after = loop["time"] >= 80.0
    rms_h_after = float(np.sqrt(np.mean(loop["e_h"][after] ** 2)))
    paper = next(m for m in json.loads((DOCS / "results" / "compare.json").read_text())
                 if m["controller"] == controllers.DEFAULT and m["delta"] == 0.2)
    assert rms_h_after == pytest.approx(paper["rms_h_after"], rel=0.01)


# --- numbers quoted in the pages --------------------------------------------------------------
#
# A result number (a decimal such as 0.53, 6.2 or 2.3e-5) in a page's prose comes from a
# `<!-- gen: ... -->` line, or stands inside a block that names where it comes from:
#
#     <!-- numbers: docs/results/margin-rbf-dsc.json -->   each number is a value of that file,
#     ...                                                  to the digits printed
#     <!-- /numbers -->
#
# The source is committed files (json, csv, toml, txt, md, separated by spaces: every number in
# the block must be one of their values rounded as printed), `ahv cruise MODEL...` (the same
# against what that command prints for each model, in a second), a test
# (`tests/test_x.py::test_name`, which recomputes them), `measured ...` (a past measurement: the
# block says so in words, the marker where it came from), or `spec` (constants and inputs of the
# model and scenarios, not results).
# Code, inline code, math, links and HTML comments are not prose. docs/results/ and
# docs/oracle/ hold what the commands wrote; they are the files, not pages quoting them.

OPEN_NUMBERS, CLOSE_NUMBERS = pages.NUMBERS_OPEN, pages.NUMBERS_CLOSE
#: a decimal or a power of ten, not a part of a dotted name or address (127.0.0.1), with its %
RESULT_NUMBER = re.compile(r"(?<![\w.])(?:\d*\.\d+(?:[eE][-−+]?\d+)?|\d+[eE][-−+]?\d+)(?!\.?\w)"
                           r"(?: ?%)?")
ANY_NUMBER = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")


def prose(text: str) -> str:
    """text without what is not prose (code, inline code, math, link targets, comments)."""
    for pattern, flags in ((r"```.*?```", re.S), (r"<!--.*?-->", re.S), (r"`[^`]*`", 0),
                           (r"\$\$.*?\$\$", re.S), (r"\$[^$\n]*\$", 0), (r"\]\([^)]*\)", 0),
                           (r"<[^>\n]*>", 0)):
        text = re.sub(pattern, "]" if pattern.startswith(r"\]") else " ", text, flags=flags)
    return text


def numbers_in(text: str) -> list[str]:
    return RESULT_NUMBER.findall(prose(text))


def printed_as(value: float, shown: str) -> bool:
    """value, rounded to the digits of `shown` (0.53, 2.3e-5, 0.016 % of a fraction), is shown
    (sign aside)."""
    if shown.endswith("%"):
        return printed_as(value * 100, shown.rstrip(" %"))
    mantissa, _, exponent = shown.lower().partition("e")
    decimals = len(mantissa.partition(".")[2])
    scale = 10.0 ** int(exponent.replace("−", "-")) if exponent else 1.0
    half_digit = 0.5 * 10.0 ** -decimals * scale * (1 + 1e-9)
    return abs(abs(value) - float(mantissa) * scale) <= half_digit


def values_of(text: str) -> list[float]:
    return [float(x) for x in ANY_NUMBER.findall(text)]


def number_blocks(text: str) -> tuple[list[tuple[str, str]], str, list[str]]:
    """([(source, block text)], the text outside blocks, problems with the markers)."""
    blocks, outside, problems = [], [], []
    source, body = None, []
    for line in text.splitlines():
        opened = OPEN_NUMBERS.match(line.strip())
        if opened:
            if source is not None:
                problems.append(f"a numbers block opens inside another ({opened.group(1)})")
            source, body = opened.group(1), []
        elif line.strip() == CLOSE_NUMBERS:
            if source is None:
                problems.append("a numbers block closes that never opened")
            else:
                blocks.append((source, "\n".join(body)))
            source = None
        elif source is None:
            outside.append(line)
        else:
            body.append(line)
    if source is not None:
        problems.append(f"the numbers block from {source} never closes")
    return blocks, "\n".join(outside), problems


def unbacked_numbers(text: str, root: Path = PROJECT_ROOT) -> list[str]:
    """Every result number of a page that no generated part, file or test backs (sources
    relative to root)."""
    blocks, outside, out = number_blocks(text)
    out += [f"{n}: not in a generated part or a numbers block" for n in numbers_in(outside)]
    for source, body in blocks:
        if source == "spec":
            continue
        if source.startswith("measured"):
            if "measured" not in prose(body).lower():
                out.append(f"a block of measurements ({source}) that does not say so")
            continue
        path, _, function = source.partition("::")
        if function:
            file = root / path
            if not file.is_file() or not re.search(rf"^def {re.escape(function)}\b",
                                                   file.read_text(), re.M):
                out.append(f"{source}: no such test")
            continue
        if source.startswith("ahv cruise "):
            from ahv_codegen.studies.cruise import cruise_text

            values = [v for name in source.split()[2:] for v in values_of(cruise_text(name))]
        else:
            files = [root / name for name in source.split()]
            out += [f"{f.relative_to(root)}: no such file" for f in files if not f.is_file()]
            values = [v for f in files if f.is_file() for v in values_of(f.read_text())]
        out += [f"{n}: not in {source}" for n in numbers_in(body)
                if not any(printed_as(v, n) for v in values)]
    return out


def page_text(name: str) -> str:
    """A page's text with its line breaks as spaces and without the numbers markers."""
    lines = [line for line in (DOCS / name).read_text().splitlines()
             if not OPEN_NUMBERS.match(line.strip()) and line.strip() != CLOSE_NUMBERS]
    return " ".join(" ".join(lines).split())


def input_gains(corner: int, delta: float) -> list[float]:
    """eig(B_true B_nominal^-1) at the corner's trim, largest first (a trim and two Lie
    evaluations of the compiled model)."""
    from ahv_codegen.compiled.model import load_model
    from ahv_codegen.sim.trim import trim
    from ahv_codegen.studies.points import corner_signs

    model = load_model()
    p = delta * np.array(corner_signs(corner, model.n_param))
    x = trim(*model.definition.operating_point, p=p, model=model).state
    gains = np.linalg.eigvals(model.lie(x, p).B @ np.linalg.inv(model.lie(x).B)).real
    return sorted(gains, reverse=True)


def test_the_weak_elevators_input_gains_the_margin_page_quotes_are_the_models() -> None:
    """docs/commands/margin.md: the input gains at corner 27's trim at Delta = 20 %."""
    v, h = input_gains(27, 0.2)
    assert f"is {v:.2f} in velocity and {h:.2f} in altitude" in page_text("commands/margin.md")


def test_the_span_of_input_gains_the_closed_loop_page_quotes_is_the_models() -> None:
    """docs/closed-loop.md: the smallest and largest input gain over the 64 corners at 20 %."""
    gains = [g for corner in range(64) for g in input_gains(corner, 0.2)]
    assert (f"eig(B_true B_nom^-1) spans {min(gains):.2f} .. {max(gains):.1f} at Delta = 20 %"
            in page_text("closed-loop.md"))


def test_the_deceleration_the_conditions_page_quotes_is_the_models_and_the_filters() -> None:
    """docs/commands/conditions.md: V' at cruise with the engine at the throttle's floor (the
    trim's angles, a trim and one evaluation of the compiled model), and the reference filter's
    peak rate a0 dV / (r2 - r1) (e^(r1 t*) - e^(r2 t*)) for the -50 and -100 m/s steps."""
    from ahv_codegen.compiled.model import load_model
    from ahv_codegen.sim.trim import trim

    paper = tomllib.loads((PROJECT_ROOT / "src/ahv_codegen/scenarios/paper.toml").read_text())
    floor, a0, a1 = paper["limits"]["eta_c"][0], paper["reference"]["a0"], paper["reference"]["a1"]
    model = load_model()
    point = trim(*model.definition.operating_point, model=model)
    x, u = point.state.copy(), point.input.copy()
    x[model.definition.state_index("eta")], u[0] = floor, floor
    decel = -model.dynamics(x, u)[model.definition.state_index("V")]
    r1, r2 = sorted(np.roots([1.0, a1, a0]).real)  # two real poles
    t = np.linspace(0.0, 100.0, 100_001)
    peak = np.max(a0 / (r2 - r1) * (np.exp(r2 * t) - np.exp(r1 * t)))  # per m/s of step
    assert (f"(η_c = {floor:g}) allows about {decel:.1f} m/s² of deceleration while the paper's "
            f"reference filter asks up to {50 * peak:.2g} m/s² for −50 m/s and {100 * peak:.2g} "
            "m/s² for −100 m/s") in page_text("commands/conditions.md")


def test_the_elevator_forces_parkers_page_quotes_are_the_plants_at_its_trim() -> None:
    """docs/parker.md: both models' trims (the elevator in degrees too), the elevator's lift
    and drag per unit mass at the plant's trim (two trims; the forces in the sources' units, as
    tests/test_parker_loop.py computes them from a run)."""
    from ahv_codegen.compiled.model import load_model
    from ahv_codegen.derive.models.parker import FT, SLUG, TABLE
    from ahv_codegen.sim.trim import trim

    plant, design = (load_model(name) for name in ("parker", "parker-design"))
    at, at_design = (trim(*m.definition.operating_point, model=m) for m in (plant, design))
    de, de_design = at.delta_e, at_design.delta_e
    a = TABLE.aero
    qbar_S_over_m = (0.5 * (TABLE.rho0 * FT**3 / SLUG) * (TABLE.V0 / FT) ** 2
                     * (TABLE.S0 / FT) / (TABLE.m0 * FT / SLUG))
    lift = qbar_S_over_m * a.CL_de * de * FT
    drag = qbar_S_over_m * (a.CD_de2 * de**2 + a.CD_de * de) * FT
    text = page_text("parker.md")
    deg, deg_design = np.degrees(de), np.degrees(de_design)
    for quoted in (f"θ = α = {at.theta:.5f} rad, Φ = {at.Phi:.4f}, δ_e = {de:.4f} rad "
                   f"({deg:.1f}°)", f"θ = {at_design.theta:.5f} rad, Φ = "
                   f"{at_design.Phi:.4f}, δ_e = {de_design:.4f} rad ({deg_design:.1f}°)",
                   f"= {lift:.2f} m/s² ({lift / FT:.1f} ft/s²)", f"its drag {drag:.2f} m/s²",
                   f"its h'' = −{lift:.2f} m/s²"):
        assert quoted in text, quoted


def doc_pages() -> list[Path]:
    return sorted(p for p in DOCS.rglob("*.md") if p.relative_to(DOCS).parts[0]
                  not in ("results", "oracle", "parker"))  # the folders of result files


def test_no_page_quotes_a_result_number_that_no_file_or_test_backs() -> None:
    """Every page of the site and the README."""
    found = [f"{page.relative_to(PROJECT_ROOT)}: {problem}" for page in [README, *doc_pages()]
             for problem in unbacked_numbers(page.read_text())]
    assert found == []


def test_a_number_that_nothing_backs_is_found(tmp_path: Path) -> None:
    """The check above on pages it must refuse: a bare number, a number its file does not hold
    to the digits printed, a source that is gone, a measurement that does not say so, a block
    left open; and on what it must let through."""
    (tmp_path / "r.json").write_text('{"margin": 0.5312, "t": 2.25e3}')
    assert unbacked_numbers("The margin is 0.53 here.\n") == [
        "0.53: not in a generated part or a numbers block"]
    assert unbacked_numbers("`0.53`, $0.53$, ```\n0.53\n``` and [x](a/0.53.md)\n") == []
    assert unbacked_numbers("<!-- numbers: tests/test_docs.py::test_gone -->\n1.5\n"
                            "<!-- /numbers -->\n") == [
        "tests/test_docs.py::test_gone: no such test"]
    (tmp_path / "s.csv").write_text("t,x\n0.54,1\n")
    assert unbacked_numbers("<!-- numbers: r.json s.csv -->\n0.531 and 0.54\n"
                            "<!-- /numbers -->\n", tmp_path) == []
    assert unbacked_numbers("<!-- numbers: measured on one machine -->\ntook 1.5 s\n"
                            "<!-- /numbers -->\n") == [
        "a block of measurements (measured on one machine) that does not say so"]
    assert unbacked_numbers("<!-- numbers: spec -->\n0.53\n") == [
        "the numbers block from spec never closes"]
    assert printed_as(0.5312, "0.53") and not printed_as(0.5312, "0.54")
    assert printed_as(2250.0, "2.25e+03") and printed_as(2.3e-5, "2.3e-5")
    assert not printed_as(2260.0, "2.2e+03")
    assert printed_as(0.00016, "0.016 %") and not printed_as(0.016, "0.016 %")
    assert unbacked_numbers("<!-- numbers: r.json -->\n0.531, 2.25e+03 and 0.54\n"
                            "<!-- /numbers -->\n", tmp_path) == ["0.54: not in r.json"]
    assert unbacked_numbers("<!-- numbers: gone.json -->\n<!-- /numbers -->\n", tmp_path) == [
        "gone.json: no such file"]


def test_the_tuned_laws_errors_the_tune_page_quotes_are_what_it_flies() -> None:
    """docs/commands/tune.md, "The paper's law, tuned": Table 5's errors of the paper scenario
    flown with the paper's gains and with paper-tuned, at Delta 10 and 20 %."""
    from ahv_codegen.core import scenario as scenarios
    from ahv_codegen.sim.simulate import simulate

    text = page_text("commands/tune.md")
    for delta in (0.1, 0.2):
        for name in ("paper", "paper-tuned"):
            m = simulate(scenarios.load(name, {"uncertainty": {"delta": delta}})).metrics
            cells = [f"{m[k]:.4f}" for k in ("rms_V", "rms_h", "max_abs_V", "max_abs_h")]
            row = f"| `{name}` | {delta * 100:g} % | {' | '.join(cells)} | {m['status']} |"
            assert row in text, row


def test_every_controller_run_of_the_oracle_cases_stops_at_the_oracles_window_end() -> None:
    """docs/oracle/NAME.CONTROLLER.json holds a controller's after-switch metrics over the oracle's
    window, so its run stops at the window's end: a run to the scenario's t_final instead
    averages the settled tail in and shrinks the RMS (2.45 x for [80, 100] s of a 200 s run)."""
    folder = DOCS / "oracle"
    checked = 0
    for case in sorted((folder / "scenarios").glob("*.toml")):
        window = json.loads((folder / f"{case.stem}.json").read_text())["window"]
        for c in controllers.NAMES:
            path = folder / f"{case.stem}.{c}.json"
            if path.exists():
                assert json.loads(path.read_text())["t_final"] == window[1], path.name
                checked += 1
    assert checked >= 12
