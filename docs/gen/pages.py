"""The documentation's generated parts: an mkdocs hook that replaces each `<!-- gen: NAME ARG -->`
line of a page by what the code or a committed result file says, so no page copies a number or
a list of keys by hand. An unknown NAME, or a result file that is missing, fails the build.

The renderers are plain functions (tests/test_docs.py compares the README's copies with them).
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import re
import tomllib
from pathlib import Path
from typing import Any, Callable

ROOT = Path(__file__).resolve().parents[2]
DOCS = ROOT / "docs"
RESULTS = DOCS / "results"
MARKER = re.compile(r"^<!-- gen: ([\w-]+)(?: (.+?))? -->$", re.M)
#: A block of prose quoting numbers opens with `<!-- numbers: SOURCE -->` and closes with
#: NUMBERS_CLOSE, each on a line of its own inside the paragraph (tests/test_docs.py checks the
#: numbers against SOURCE); the hook drops both lines so the paragraph stays one.
NUMBERS_OPEN = re.compile(r"^<!-- numbers: (.+?) -->$")
NUMBERS_CLOSE = "<!-- /numbers -->"


# --- scenario keys ---------------------------------------------------------------------------

def paper_comments(text: str) -> dict[str, str]:
    """Each key's comment in paper.toml ("section.key" or "key"; a section's under "[section]"),
    continuation lines (a comment alone, indented to the comment column) joined on."""
    comments: dict[str, str] = {}
    section, last = "", None
    for line in text.splitlines():
        head = re.match(r"^\[(\w+)\]\s*(?:#\s?(.*))?$", line)
        item = re.match(r"^(\w+)\s*=.*?(?:#\s?(.*))?$", line)
        more = re.match(r"^\s{8,}#\s?(.*)$", line)
        if head:
            section, last = head.group(1), f"[{head.group(1)}]"
            comments[last] = head.group(2) or ""
        elif item:
            last = f"{section}.{item.group(1)}" if section else item.group(1)
            comments[last] = item.group(2) or ""
        elif more and last is not None:
            comments[last] = (comments[last] + " " + more.group(1)).strip()
        else:
            last = None
    return comments


def _cell(text: str) -> str:
    """text inside a markdown table cell."""
    return text.replace("|", "\\|")


def _value(value: Any) -> str:
    if value is None:
        return "the model's operating point"
    return f"`{json.dumps(value)}`"


def scenario_keys() -> str:
    """Every key the scenario validator accepts (ahv_codegen.core.scenario.schema), what it
    allows, the `paper` scenario's value and paper.toml's comment on it."""
    from ahv_codegen.core import scenario

    text = (ROOT / "src" / "ahv_codegen" / "scenarios" / "paper.toml").read_text()
    paper, comments = tomllib.loads(text), paper_comments(text)
    top = [(k, r) for k, r in scenario.SCHEMA.items() if not isinstance(r, dict)]
    out = ["| key | accepts | `paper` | note |", "|---|---|---|---|"]
    out += [f"| `{k}` | {r.describe()} | {_value(paper.get(k))} | {_cell(comments.get(k, ''))} |"
            for k, r in top]
    for section, rules in scenario.SCHEMA.items():
        if not isinstance(rules, dict):
            continue
        out += ["", f"### `[{section}]`", ""]
        if comments.get(f"[{section}]"):
            out += [comments[f"[{section}]"], ""]
        out += ["| key | accepts | `paper` | note |", "|---|---|---|---|"]
        for key, rule in rules.items():
            value = paper.get(section, {}).get(key)
            out.append(f"| `{section}.{key}` | {rule.describe()} | {_value(value)} | "
                       f"{_cell(comments.get(f'{section}.{key}', ''))} |")
    return "\n".join(out)


# --- the command line ------------------------------------------------------------------------

def command_help(name: str) -> str:
    """`ahv NAME --help`, at a fixed width so the page does not depend on the terminal."""
    from ahv_codegen.cli import COMMANDS

    os.environ["COLUMNS"] = "100"
    module = importlib.import_module(f"ahv_codegen.cli.{COMMANDS[name].module}")
    parser: argparse.ArgumentParser = module.parser()
    return parser.format_help().rstrip()


def cli() -> str:
    """Every command's --help, from its parser (ahv_codegen.cli.COMMANDS, in that order)."""
    from ahv_codegen.cli import COMMANDS, usage

    out = ["```text", "$ ahv --help", usage(), "```"]
    for name, command in COMMANDS.items():
        out += ["", f"## ahv {name}", "", f"{command.summary[0].upper()}{command.summary[1:]}. "
                f"Guide: [{name}](../commands/{name}.md).", "", "```text",
                f"$ ahv {name} --help", command_help(name), "```"]
    return "\n".join(out)


def exit_codes() -> str:
    """The exit codes, as ahv_codegen.cli's docstring states them once."""
    import ahv_codegen.cli as cli_package

    doc = cli_package.__doc__ or ""
    block = doc[doc.index("Exit codes"):].strip()
    return "```text\n" + block + "\n```"


def exit_code_extras() -> str:
    """What each command adds to the common exit codes, as its module's docstring says it
    ("exit codes: ahv_codegen.cli; ...")."""
    from ahv_codegen.cli import COMMANDS

    out = ["| command | beyond the codes above |", "|---|---|"]
    for name, command in COMMANDS.items():
        doc = " ".join((importlib.import_module(f"ahv_codegen.cli.{command.module}").__doc__
                        or "").split())
        found = re.search(r"exit codes: ahv_codegen\.cli[;,]?\s*(.*?)\)(?:[.\s]|$)", doc)
        extra = found.group(1).removeprefix("and ") if found and found.group(1) else "nothing"
        out.append(f"| `ahv {name}` | {_cell(extra)} |")
    return "\n".join(out)


def docstring(module: str) -> str:
    """A module's docstring, verbatim."""
    return "```text\n" + (importlib.import_module(module).__doc__ or "").strip() + "\n```"


# --- result files ----------------------------------------------------------------------------

def result_text(path: Path) -> str:
    """A committed result file's text; a missing one fails the build, naming it."""
    if not path.is_file():
        raise FileNotFoundError(f"the result file {path.relative_to(ROOT)} is missing")
    return path.read_text()


def read_json(path: Path) -> Any:
    return json.loads(result_text(path))


def f4(x: float | None) -> str:
    return "n/a" if x is None else f"{x:.4f}"


TABLE5_COLUMNS = ("rms_V", "rms_h", "rms_V_after", "rms_h_after", "max_abs_V", "max_abs_h")


def table5_rows(records: list[dict[str, Any]]) -> list[tuple[str, str, list[str]]]:
    """(controller, Delta in %, the six numbers as printed) per run of a compare.json."""
    return [(m["controller"], f"{m['delta'] * 100:g} %", [f4(m[k]) for k in TABLE5_COLUMNS])
            for m in records]


def table5(name: str = "results/compare.json") -> str:
    """Table 5 (`ahv sim --compare --out docs/FOLDER`): every run of a committed compare.json
    (docs/NAME), the paper's RMS errors beside its controllers at Delta = 20 % (the AHV's file
    only: the paper flew no other model)."""
    from ahv_codegen.core import controllers

    out = ["| controller | Δ | rms_V | rms_h | rms_V after | rms_h after | max \\|e_V\\| "
           "| max \\|e_h\\| | status | paper (Table 5, Δ = 20 %: rms_V / rms_h) |",
           "|---|---|---|---|---|---|---|---|---|---|"]
    records = read_json(DOCS / name)
    for (controller, delta, numbers), m in zip(table5_rows(records), records):
        paper = controllers.spec(controller).paper
        note = (f"{paper.rms_V:.3f} / {paper.rms_h:.3f}" if paper and m["delta"] == 0.2
                and name == "results/compare.json" else "" if paper
                else "this project's, not the paper's")
        out.append(f"| {controller} | {delta} | {' | '.join(numbers)} | {m['status']} | {note} |")
    return "\n".join(out)


#: The paper's peak-error claims for its RBF-DSC (seed section 4): Delta -> (|e_V|, |e_h|) [m/s, m].
PEAK_CLAIMS = {0.1: (0.05, 0.02), 0.2: (0.08, 0.05)}


def peaks() -> str:
    """The peak errors of docs/results/compare.json per controller and Delta, beside the
    paper's claims."""
    records = read_json(RESULTS / "compare.json")
    deltas = sorted({m["delta"] for m in records})
    head = " | ".join(f"Δ = {d * 100:g} %: max \\|e_V\\|, max \\|e_h\\|" for d in deltas)
    out = [f"| controller | {head} |", "|---|" + "---|" * len(deltas)]
    by = {(m["controller"], m["delta"]): m for m in records}
    for c in dict.fromkeys(m["controller"] for m in records):
        cells = [f"{by[c, d]['max_abs_V']:.3g}, {by[c, d]['max_abs_h']:.3g}" for d in deltas]
        out.append(f"| {c} | " + " | ".join(cells) + " |")
    claims = [f"< {PEAK_CLAIMS[d][0]:g}, < {PEAK_CLAIMS[d][1]:g}" if d in PEAK_CLAIMS else ""
              for d in deltas]
    out.append("| the paper's claim for its RBF-DSC | " + " | ".join(claims) + " |")
    return "\n".join(out)


def margins(folder: str = "results") -> str:
    """Each controller's margin and the trim ceiling, from the committed margin files
    (`ahv margin --controller NAME`, its margin.json copied to docs/FOLDER/margin-NAME.json;
    with `--scenario S`, another tuning of NAME, margin-NAME-TAG.json, in the row after it)."""
    from ahv_codegen.core import controllers

    out = ["| controller | margin | first failure just above it |", "|---|---|---|"]
    paths = sorted((DOCS / folder).glob("margin-*.json"))
    if not paths:
        raise FileNotFoundError(f"no docs/{folder}/margin-*.json")
    found = [(read_json(path), path.stem) for path in paths]
    found.sort(key=lambda f: (controllers.NAMES.index(f[0]["controller"]),
                              f[1] != f"margin-{f[0]['controller']}"))
    for margin, stem in found:
        ff = margin["first_failure"]
        failure = (f"Δ = {ff['delta']:g}: corner {ff['corner']} ({ff['label']}) {ff['status']}: "
                   f"{ff['reason']}" if ff else "none")
        name = margin["controller"] + ("" if stem == f"margin-{margin['controller']}"
                                       else f" (scenario {margin['scenario']})")
        out.append(f"| {name} | {margin['statement']} | {_cell(failure)} |")
    trim = found[-1][0]["trim_ceiling"]  # the same in every file: the model's, not a controller's
    out.append(f"| trim ceiling | {trim['statement']} | {len(trim['failures_at_upper_bound'])} "
               f"corners without a trim at Δ = {trim['upper_bound']:g} |")
    return "\n".join(out)


def campaign(name: str) -> str:
    """A committed campaign summary (`ahv campaign ... --out DIR`, its summary.json copied to
    docs/results/NAME): the runs by status and every run that did not end `ok`."""
    summary = read_json(RESULTS / name)
    counts = ", ".join(f"{n} {status}" for status, n in summary["status_counts"].items())
    out = [f"{summary['runs']} runs: {counts}.", ""]
    flagged = [(kind, run) for kind in ("diverged", "lost", "oscillating")
               for run in summary[f"{kind}_runs"]]
    if flagged:
        out += ["| run | status | |", "|---|---|---|"]
        for kind, run in flagged:
            what = (f"osc_delta_e {run['osc_delta_e']:.3g} rad/s" if kind == "oscillating"
                    else f"{run.get('reason')} at {run.get('time')} s" if kind == "diverged"
                    else "")
            out.append(f"| {run['case']} | {kind} | {what} |")
    return "\n".join(out)


def include(name: str) -> str:
    """A committed result file that a command wrote as markdown (docs/NAME: a conditions.md),
    verbatim."""
    return result_text(DOCS / name).rstrip()


BENCH_ROWS = (
    ("(a) compiled rollout, one call for the whole run", "compiled_us_per_step", None),
    ("(b) Python loop calling the compiled step once per step", "percall_us_per_step",
     "percall_over_compiled"),
    ("(c) numpy reference loop", "numpy_us_per_step", "numpy_over_compiled"),
    ("(d) CasADi SX virtual machine per step, no code generation", "vm_us_per_step",
     "vm_over_compiled"),
    ("(e) as (a), with noise, a 20 ms elevator lag, rate limits and a 10 ms delay",
     "conditions_us_per_step", "conditions_over_compiled"),
)


def bench() -> str:
    """The committed docs/bench.json (`ahv bench --json docs/bench.json`) as tables."""
    b = read_json(DOCS / "bench.json")
    out = [f"Workload: {b['workload']} ({b['steps']:,} steps), on {b['cpu_count']} cores.", "",
           "| way | µs per step | × (a) |", "|---|---|---|"]
    out += [f"| {label} | {b[key]:.3g} | {1 if ratio is None else format(b[ratio], '.3g')} |"
            for label, key, ratio in BENCH_ROWS]
    out += ["", "| measure | value |", "|---|---|",
            f"| workload W in (a) | {b['compiled_run_seconds']:.3g} s |",
            f"| `ahv sim` (the paper scenario, whole command) | {b['sim_cli_seconds']:.3g} s |",
            f"| generate + compile from clean | {b['generate_from_clean_seconds']:.3g} s |",
            f"| independent runs of W, 1 worker / 2 workers | {b['runs_per_second_1_worker']:.3g}"
            f" / {b['runs_per_second_2_workers']:.3g} per s |",
            f"| campaign, 64 corners, `--lanes 1` / lane-batched | "
            f"{b['campaign_scalar_runs_per_second']:.3g} / {b['campaign_runs_per_second']:.3g} "
            "runs per s |",
            f"| lane-batched rollout, {b['lanes']} lanes, per run and step | "
            f"{b['batched_run_step_ns']:.3g} ns ({b['batched_over_scalar']:.3g} × (a); single "
            f"rounds {b['batched_over_scalar_least']:.3g}-{b['batched_over_scalar_most']:.3g}) |",
            f"| a {b['long_run_t_final']:g} s run in {b['long_run_slices']} slices / one call | "
            f"{b['sliced_default_library_over_one_call']:.2f} × (same library "
            f"{b['sliced_over_one_call']:.2f} ×); a slice's call {b['slice_call_us']:.2g} µs |",
            f"| the step's size | {b['n_instructions']} CasADi operations, {b['n_exp']} exp; "
            f"{b['compiled_ns_per_op']:.2g} ns per operation in (a) |"]
    return "\n".join(out)


def _oracle_cell(run: dict[str, Any], oracle: dict[str, Any]) -> str:
    if run["status"] == "diverged":
        return f"diverges at {run['divergence']['time']:.1f} s"
    cost = run["rms_V_after"] ** 2 * oracle["weights"]["V"] \
        + run["rms_h_after"] ** 2 * oracle["weights"]["h"]
    status = "" if run["status"] == "ok" else f"{run['status']} at the window's end: "
    return (f"{status}rms_h {run['rms_h_after']:.2g} m (× {run['rms_h_after'] / oracle['rms_h']:.3g}), "
            f"peak h {run['max_abs_h_after']:.2g} m "
            f"(× {run['max_abs_h_after'] / oracle['max_abs_h']:.3g}), "
            f"cost × {cost / oracle['cost']:.3g}")


def oracle_cases(cases: str) -> str:
    """docs/oracle/NAME.json (the oracle) and NAME.CONTROLLER.json (each controller over the same
    window) of each case docs/oracle/scenarios/NAME.toml
    as one table; cases: the link from the page to docs/oracle/scenarios."""
    from ahv_codegen.core import controllers

    folder = DOCS / "oracle"
    names = sorted(p.stem for p in (folder / "scenarios").glob("*.toml"))  # a case: its scenario
    flown = [c for c in controllers.NAMES if any(folder.glob(f"*.{c}.json"))]
    out = ["| case | window [s] | oracle (IPOPT iterations, wall s) | rms V / h | peak V / h | "
           + " | ".join(flown) + " |", "|---|---|---|---|---|" + "---|" * len(flown)]
    for name in names:
        o = read_json(folder / f"{name}.json")
        w0, w1 = o["window"]
        runs = {c: read_json(folder / f"{name}.{c}.json") for c in flown}
        for c, run in runs.items():  # after-switch metrics over the window: stopped at its end
            if run["t_final"] != w1:
                raise ValueError(f"docs/oracle/{name}.{c}.json: flown to {run['t_final']:g} s, not "
                                 f"to the end of the oracle's window [{w0:g}, {w1:g}] s "
                                 f"(ahv sim --t-final {w1:g})")
        cells = [_oracle_cell(run, o) for run in runs.values()]
        signs = "".join("+" if x > 0 else "-" for x in o["signs"])
        out.append(f"| [`{name}`](CASES/{name}.toml): Δ = {o['delta']:g}, signs {signs} | "
                   f"{w0:g}-{w1:g} | {o['status']} "
                   f"({o['iterations']}, {o['solve_seconds']:.0f} s) | "
                   f"{o['rms_V']:.2g} / {o['rms_h']:.2g} | {o['max_abs_V']:.2g} / "
                   f"{o['max_abs_h']:.2g} | " + " | ".join(cells) + " |")
    return "\n".join(out).replace("CASES", cases)


def oracle_corners(name: str) -> str:
    """docs/oracle/NAME.json, the table `ahv oracle --corners all` wrote: each controller's
    worst corner against the bound, then every corner's bound and ratios."""
    from ahv_codegen.studies import oracle_corners as corners

    return corners.markdown(read_json(DOCS / "oracle" / f"{name}.json"))


# --- the hook --------------------------------------------------------------------------------

RENDERERS: dict[str, Callable[..., str]] = {
    "scenario-keys": scenario_keys, "cli": cli, "exit-codes": exit_codes,
    "exit-code-extras": exit_code_extras,
    "docstring": docstring, "table5": table5, "peaks": peaks, "margins": margins,
    "campaign": campaign, "include": include,
    "bench": bench, "oracle-cases": oracle_cases, "oracle-corners": oracle_corners,
    "help": command_help,
}


def render(markdown: str) -> str:
    """markdown with every gen marker replaced and the numbers markers dropped; an unknown gen
    marker is a ValueError."""
    def one(match: re.Match[str]) -> str:
        name, arg = match.group(1), match.group(2)
        if name not in RENDERERS:
            raise ValueError(f"unknown generated part {name!r}; known: "
                             f"{', '.join(RENDERERS)}")
        text = RENDERERS[name](*([arg] if arg else []))
        return f"```text\n$ ahv {arg} --help\n{text}\n```" if name == "help" else text

    kept = [line for line in MARKER.sub(one, markdown).split("\n")
            if not NUMBERS_OPEN.match(line.strip()) and line.strip() != NUMBERS_CLOSE]
    return "\n".join(kept)


def on_page_markdown(markdown: str, page: Any, **_: Any) -> str:
    """mkdocs: fill the page's generated parts (a missing file or marker: one line, the build
    fails)."""
    from mkdocs.exceptions import PluginError

    try:
        return render(markdown)
    except (FileNotFoundError, ValueError, KeyError, ZeroDivisionError) as exc:  # one line
        raise PluginError(f"{page.file.src_uri}: {exc}") from None
