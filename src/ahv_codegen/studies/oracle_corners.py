"""Every sign corner at one Delta against the oracle (the command: `ahv oracle --corners`).

The bound of each distinct plant over its recovery window [t_switch, t_switch + 20 s] from the
trim before the switch (corners whose model is the same, the AHV's S and rho entering as their
product, share one solve), each controller's run stopped at the window's end, and its ratio to
the bound per output. The worst corner of a controller is the largest ratio, and a run that
diverged or was lost there ranks above every finished one: a failure is never hidden by a
ratio. Solved bounds are kept one file per corner, so a stopped sweep resumes where it was.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Sequence

from ..core import scenario as scenarios
from ..core.atomic import write_atomic
from ..core.errors import InputError
from ..derive.model_def import ModelDefinition
from ..oracle.request import DEFAULT_WEIGHTS
from ..sim.outputs import fmt
from . import names
from .points import corner_signs, signs_label
from .pool import run_on_pool

#: A run's status that is a failure, whatever its ratio: it ranks above every finished run.
FAILED = ("diverged", "lost")


def representatives(corners: Sequence[int], delta: float, model: ModelDefinition
                    ) -> dict[int, int]:
    """Each corner's representative: the lowest corner with the same model at Delta
    (margin.identical_to), whose solve it shares."""
    from .margin import identical_to

    return {c: min(i["corner"] for i in identical_to(c, delta, model)) for c in corners}


def corner_scenario(spec: str, delta: float, signs: Sequence[float],
                    controller: str | None = None) -> dict[str, Any]:
    """The scenario spec at Delta and a corner's signs (and the controller, if given)."""
    over: dict[str, Any] = {"uncertainty": {"delta": delta, "signs": list(signs)}}
    if controller is not None:
        over["controller"] = controller
    return scenarios.load(spec, over)


def _solve(job: tuple[str, float, int, int]) -> dict[str, Any]:
    """The oracle's record over one corner's recovery window (a pool job)."""
    from ..oracle.recovery import recovery

    spec, delta, corner, n = job
    return {"corner": corner, **recovery(corner_scenario(spec, delta, corner_signs(corner, n)))}


def _cached(path: Path) -> dict[str, Any]:
    """A kept solve; one that is not a solve's record is named, never a traceback."""
    try:
        record = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise InputError(f"{path}: not a kept solve ({exc}); delete it to solve again") \
            from None
    if not isinstance(record, dict) or "status" not in record:
        raise InputError(f"{path}: not a kept solve; delete it to solve again")
    return record


def solve_bounds(spec: str, delta: float, corners: Sequence[int], n: int, cache: Path,
                 workers: int | None) -> dict[int, dict[str, Any]]:
    """The oracle's record of each representative corner, solved where cache holds none
    (cache/cK.json, written as each solve ends: a stopped sweep keeps what it solved; a
    failed solve is not kept, a rerun tries it again)."""
    done = {c: _cached(cache / f"c{c}.json") for c in corners
            if (cache / f"c{c}.json").is_file()}
    todo = [(spec, delta, c, n) for c in corners if c not in done]

    def keep(record: dict[str, Any]) -> None:
        done[record["corner"]] = record
        if record["status"] == "failed":
            return
        cache.mkdir(parents=True, exist_ok=True)
        write_atomic(cache / f"c{record['corner']}.json",
                     (json.dumps(record, indent=1) + "\n").encode())

    if todo and workers == 1:  # in this process: no pool to start
        for job in todo:
            keep(_solve(job))
    elif todo:
        run_on_pool(_solve, todo, workers, keep)
    return done


def fly(spec: str, delta: float, corners: Sequence[int], controllers: Sequence[str]
        ) -> dict[str, dict[int, dict[str, Any]]]:
    """Each controller's run at each corner, stopped at the end of the oracle's window: its
    after-switch metrics are over the window."""
    from ..oracle.recovery import window_end
    from ..sim.batch import simulate_batch
    from ..sim.outputs import metrics_record

    n = scenarios.model_of(scenarios.load(spec)).n_params
    runs = []
    for c in controllers:
        for k in corners:
            s = corner_scenario(spec, delta, corner_signs(k, n), c)
            runs.append({**s, "t_final": window_end(s)})
    results = iter(simulate_batch(runs, log=False))
    return {c: {k: metrics_record(next(results)) for k in corners} for c in controllers}


def ratios(run: dict[str, Any], bound: dict[str, Any], model: ModelDefinition
           ) -> dict[str, float] | None:
    """run's rms error over the window per output over the bound's; None where there is nothing
    to compare (no optimum, a failed run, a zero bound)."""
    if bound["status"] != "optimal" or run["status"] in FAILED:
        return None
    out = {}
    for y in names.outputs(model):
        if bound[f"rms_{y}"] <= 0:
            return None
        out[y] = run[f"rms_{y}_after"] / bound[f"rms_{y}"]
    return out


def below_bound(run: dict[str, Any], bound: dict[str, Any]) -> bool:
    """Whether run's window cost (the oracle's weights) is below the bound's: the oracle's
    answer is then not the optimum (a local one), and the ratios there are not against it."""
    if bound["status"] != "optimal" or run["status"] in FAILED:
        return False
    cost = sum(w * run[f"rms_{y}_after"] ** 2 for y, w in zip(bound["outputs"],
                                                              bound["weights"]))
    return cost < bound["cost"]


def worst(table: dict[str, Any], controller: str, output: str) -> dict[str, Any]:
    """The controller's worst corner for output: a failed run first (the earliest divergence),
    else the largest ratio; with how many corners failed and how many had no bound."""
    rows = table["corners"]
    failed = [r for r in rows if r["runs"][controller]["status"] in FAILED]
    unbounded = [r for r in rows if r["bound"]["status"] != "optimal"]
    if failed:
        row = min(failed, key=lambda r: (r["runs"][controller].get("divergence") or {})
                  .get("time", float("inf")))
        ratio = None
    else:
        compared = [r for r in rows if r["ratios"][controller] is not None]
        row = max(compared, key=lambda r: r["ratios"][controller][output]) if compared else None
        ratio = row["ratios"][controller][output] if row else None
    return {"corner": None if row is None else row["corner"], "ratio": ratio,
            "status": None if row is None else row["runs"][controller]["status"],
            "failed": len(failed), "unbounded": len(unbounded),
            "below_bound": sum(controller in r["below_bound"] for r in rows)}


def corner_table(spec: str, delta: float, corners: Sequence[int],
                 controllers: Sequence[str], cache: Path, workers: int | None
                 ) -> dict[str, Any]:
    """The sweep's result: per corner its signs, its representative, the bound, each controller's
    run and ratios; per controller and output its worst corner."""
    model = scenarios.model_of(scenarios.load(spec))
    rep = representatives(corners, delta, model)
    bounds = solve_bounds(spec, delta, sorted(set(rep.values())), model.n_params, cache,
                          workers)
    runs = fly(spec, delta, corners, controllers)
    keep = ("status", "rms_V_after", "rms_h_after", "max_abs_h_after", "divergence")
    outputs = list(names.outputs(model))
    rows = []
    for k in corners:
        b = {**bounds[rep[k]], "outputs": outputs, "weights": list(DEFAULT_WEIGHTS)}
        flown = {c: {f: runs[c][k].get(f) for f in keep if f in runs[c][k]} for c in controllers}
        rows.append({"corner": k, "signs": signs_label(corner_signs(k, model.n_params)),
                     "same_as": rep[k],
                     "bound": {f: v for f, v in b.items() if f not in ("corner", "outputs")},
                     "runs": flown, "ratios": {c: ratios(runs[c][k], b, model)
                                               for c in controllers},
                     "below_bound": [c for c in controllers if below_bound(runs[c][k], b)]})
    table = {"scenario": spec, "delta": delta, "controllers": list(controllers),
             "outputs": outputs, "corners": rows}
    table["worst"] = {c: {y: worst(table, c, y) for y in table["outputs"]} for c in controllers}
    return table


def markdown(table: dict[str, Any], output: str = "h") -> str:
    """The worst corner per controller, then every corner's bound and ratios (for output)."""
    cs = table["controllers"]
    head = [f"| controller | worst corner (rms_{output} over the window, × the oracle's) | "
            "failed | no bound | below the bound |", "|---|---|---|---|---|"]
    for c in cs:
        w = table["worst"][c][output]
        where = "none" if w["corner"] is None else (
            f"{w['corner']}: {w['status']}" if w["ratio"] is None
            else f"{w['corner']}: × {fmt(w['ratio'], '.3g').strip()}")
        head.append(f"| {c} | {where} | {w['failed']} | {w['unbounded']} | "
                    f"{w['below_bound']} |")
    rows = [f"| corner | signs | oracle rms_{output} [m] | " + " | ".join(cs) + " |",
            "|---|---|---|" + "---|" * len(cs)]
    for r in table["corners"]:
        b = r["bound"]
        bound = fmt(b[f"rms_{output}"], ".3g").strip() if b["status"] == "optimal" \
            else b["status"]
        cells = []
        for c in cs:
            ratio, run = r["ratios"][c], r["runs"][c]
            cells.append(f"× {fmt(ratio[output], '.3g').strip()}" if ratio is not None
                         else run["status"] if b["status"] == "optimal"
                         else f"{run['status']}, no bound")
        rows.append(f"| {r['corner']} | {r['signs']} | {bound} | " + " | ".join(cells) + " |")
    return "\n".join(head) + "\n\n" + "\n".join(rows)
