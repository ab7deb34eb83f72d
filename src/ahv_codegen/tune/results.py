"""A finished tune's files: best.toml (a scenario overlay, commented with the objective it won),
history.csv (every candidate, its score and worst run), convergence.png, and verify.json (best.toml
flown on the objective's held-out cases)."""

from __future__ import annotations

import csv
import io
import json
from typing import Any

import tomli_w

from ..core.atomic import write_atomic
from ..studies.campaign_summary import status
from ..studies.pool import process_pool
from ..studies.records import json_normal
from .objective import runs
from .plot import convergence_png
from .search import State, TuneConfig, evaluate, run_search

FILES = ("best.toml", "history.csv", "convergence.png", "verify.json")


def best_toml(config: TuneConfig, state: State) -> str:
    best, start = state.best, state.rows[0]
    overlay = {"controller": config.controller, **config.space.overlay(best["values"])}
    lines = [
        f"# {config.controller} tuned by `ahv tune` (CMA-ES, popsize {config.popsize}, seed "
        f"{config.seed}, {state.evaluations} candidates):",
        f"# score {best['score']:.6g} (generation {best['generation']}, candidate "
        f"{best['candidate']}) against {start['score']:.6g} at the start point.",
        f"# Objective: {config.objective.describe()}.",
        f"# Its worst run: {best['worst_run']}.",
        f"# The keys over the base scenario {config.objective.base['name']!r} (a scenario file "
        "lists only what it changes: `--scenario best.toml`).",
    ]
    return "\n".join(lines) + "\n" + tomli_w.dumps(json_normal(overlay))


def history_csv(state: State) -> str:
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=list(state.rows[0]), lineterminator="\n")
    writer.writeheader()
    for row in state.rows:
        writer.writerow({k: (repr(v) if isinstance(v, float) else v) for k, v in row.items()})
    return buffer.getvalue()


def verification(config: TuneConfig, state: State) -> dict[str, Any]:
    """best.toml flown on every held-out case: each case's score, failures and worst run."""
    if not config.objective.holdout:
        return {"holdout": [], "statement": "the objective declares no [[holdout]] case"}
    from ..sim.batch import DEFAULT_LANES

    cases = []
    executor = process_pool(config.workers)
    try:
        for case in config.objective.holdout:
            specs = runs([case], config.controller, config.space.overlay(state.best["values"]),
                         config.objective.base)
            s = evaluate(config, [state.best["values"]], executor,
                         config.lanes or DEFAULT_LANES, cases=[case])[0]
            cases.append({"name": case.name, "runs": len(specs), "score": s.value,
                          "failed": s.failed, "oscillating": s.oscillating,
                          "worst_run": {"definition": s.worst["definition"],
                                        "status": status(s.worst),
                                        **{m: s.worst["metrics"].get(m)
                                           for m in case.metrics or config.objective.metrics}}})
    finally:
        executor.shutdown(wait=True, cancel_futures=True)
    failed = sum(c["failed"] for c in cases)
    return {"holdout": cases, "statement": f"{failed} of {sum(c['runs'] for c in cases)} "
                                           "held-out runs diverged or lost"}


def tune(config: TuneConfig, progress: bool = False) -> tuple[State, dict[str, Any]]:
    """Search (or resume), then write the files; the final state and the verification."""
    state = run_search(config, progress=progress)
    out = config.out
    verify = verification(config, state)
    write_atomic(out / "history.csv", history_csv(state).encode())
    convergence_png(state.rows, out / "convergence.png")
    write_atomic(out / "verify.json", (json.dumps(json_normal(verify), indent=1) + "\n").encode())
    write_atomic(out / "best.toml", best_toml(config, state).encode())
    return state, verify
