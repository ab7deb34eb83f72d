"""The search: CMA-ES (the `cma` package) in the space's unit box, each generation's candidates
flown together through the lane-batched rollout on the objective's campaign.

Generation 0 is the start point alone (the base scenario's values, or the space's starts), so
the history shows what the tune improved on. After each generation the state (every
generation's candidates and scores as CMA-ES was told them, the best so far, the history) is
written as JSON to DIR/state/gen_NNNN.json, under a temporary name and renamed. A killed tune
rerun with the same command rebuilds CMA-ES from the seed and tells it the recorded
generations again (data only, nothing of the folder is executed: no pickle), then continues
from its last generation; the search and the runs being deterministic, it ends with the same
result as one never stopped. DIR/tune.json records the definition; a DIR holding a
tune of another definition is refused (--budget may grow: the search then goes on).
"""

from __future__ import annotations

import json
import math
import sys
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from ..core.atomic import write_atomic
from ..studies.campaign import execute
from ..studies.pool import process_pool, stop_workers
from ..studies.records import json_normal
from ..studies.store import folder_lock
from .objective import Objective, runs
from .score import Score, score
from .space import Space, TuneError

STATE_DIR = "state"
DEFINITION_FILE = "tune.json"


@dataclass(frozen=True)
class TuneConfig:
    """One tune: what to search, on what, how long, where."""

    controller: str
    space: Space
    objective: Objective
    out: Path
    budget: int = 64  # candidate evaluations, generation 0 included
    popsize: int = 8
    seed: int = 1
    workers: int | None = None
    lanes: int | None = None

    def definition(self) -> dict[str, Any]:
        return json_normal({
            "controller": self.controller, "popsize": self.popsize, "seed": self.seed,
            "sigma": self.space.sigma,
            "space": [{"key": d.key, "bounds": [d.lo, d.hi], "log": d.log, "start": d.start}
                      for d in self.space.dimensions],
            "objective": self.objective.definition()})


@dataclass
class State:
    """Everything a resumed tune needs (written as JSON after each generation; es is rebuilt)."""

    generation: int
    evaluations: int
    es: Any  # cma.CMAEvolutionStrategy, None before generation 1 (not written)
    best: dict[str, Any] | None
    rows: list[dict[str, Any]] = field(default_factory=list)  # the history
    told: list[list[Any]] = field(default_factory=list)  # per generation >= 1: [units, scores]

    def record(self) -> dict[str, Any]:
        return {"generation": self.generation, "evaluations": self.evaluations,
                "best": self.best, "rows": self.rows, "told": self.told}


def check_config(config: TuneConfig) -> None:
    for flag, value, lo in (("--budget", config.budget, 1), ("--popsize", config.popsize, 2),
                            ("--seed", config.seed, 1)):
        if isinstance(value, bool) or not isinstance(value, int) or value < lo:
            raise TuneError(f"{flag}: got {value!r}; expected an integer >= {lo}")
    if config.workers is not None and config.workers < 1:
        raise TuneError(f"--workers: got {config.workers}; expected an integer >= 1")


def _new_es(config: TuneConfig) -> Any:
    import cma

    rng = np.random.RandomState(config.seed)  # its own: a replay of the told draws the same
    opts = {"bounds": [0.0, 1.0], "popsize": config.popsize, "seed": config.seed,
            "randn": rng.randn, "verbose": -9, "verb_disp": 0, "verb_log": 0,
            "verb_filenameprefix": str(config.out / STATE_DIR / "cma-"), "tolfun": 0,
            "tolx": 0, "tolflatfitness": 10**9, "tolstagnation": 10**9}
    return cma.CMAEvolutionStrategy(config.space.start_unit(), config.space.sigma, opts)


def _prepare(folder: Path, config: TuneConfig) -> State:
    """Record the definition in a new folder, or check it and load the last generation."""
    recorded, definition = folder / DEFINITION_FILE, config.definition()
    if recorded.exists():
        try:
            old = json.loads(recorded.read_text())
        except ValueError:  # not JSON: another file; a read fault is the disk's, one line
            old = None
        if old != definition:
            raise TuneError(f"--out {folder}: holds a tune of another definition (controller, "
                            "space, objective, popsize or seed); choose another --out, or "
                            "delete it to start over")
    else:
        write_atomic(recorded, (json.dumps(definition, indent=1) + "\n").encode())
    (folder / STATE_DIR).mkdir(exist_ok=True)
    for path in sorted((folder / STATE_DIR).glob("gen_*.json"), reverse=True):
        try:
            r = json.loads(path.read_text())
            return State(int(r["generation"]), int(r["evaluations"]), _replayed(config, r["told"]),
                         r["best"], list(r["rows"]), list(r["told"]))
        except (OSError, ValueError, KeyError, TypeError):  # does not load: the one before it
            print(f"warning: {path} does not load; resuming from the generation before",
                  file=sys.stderr)
    return State(generation=-1, evaluations=0, es=None, best=None)


def _replayed(config: TuneConfig, told: list[list[Any]]) -> Any:
    """CMA-ES as it was after the told generations: new from the seed, each generation asked
    (its random draws) and told the recorded candidates and scores."""
    if not told:
        return None
    es = _new_es(config)
    for units, values in told:
        asked = es.ask()
        if len(asked) != len(units):
            raise ValueError("a generation of another population size")
        es.tell([np.asarray(u, dtype=float) for u in units], [float(v) for v in values])
    return es


def _save(folder: Path, state: State) -> None:
    write_atomic(folder / STATE_DIR / f"gen_{state.generation:04d}.json",
                 (json.dumps(json_normal(state.record())) + "\n").encode())


def _prebuild(specs: list, lanes: int) -> None:
    """Compile each structure's batched loop here once, before the workers need it."""
    from ..compiled.params import structure_of
    from ..sim.batch import load_batch

    if lanes > 1:
        for structure, model in {(structure_of(dict(s.base)), s.base["model"]) for s in specs}:
            load_batch(structure, lanes, model)


def evaluate(config: TuneConfig, candidates: list[list[float]], executor: Any, lanes: int,
             cases: Any = None) -> list[Score]:
    """The Score of each candidate (values in the space's units), all flown in one pass."""
    cases = config.objective.campaign if cases is None else cases
    base = config.objective.base
    per = [runs(cases, config.controller, config.space.overlay(v), base) for v in candidates]
    n = len(per[0])
    specs = [replace(s, index=k * n + s.index) for k, group in enumerate(per) for s in group]
    _prebuild(specs, lanes)
    records = execute(specs, executor, window=64, lanes=lanes)
    weights = config.objective.weights(cases)
    return [score(records[k * n:(k + 1) * n], per[k], config.objective, weights)
            for k in range(len(candidates))]


def worst_text(config: TuneConfig, s: Score) -> str:
    """'case: Delta 0.2, corner 27 (+--+--) diverged' of a score's worst run."""
    d = s.worst["definition"]
    index, names = d["run"] % sum(map(len, config.objective.campaign)), []
    for case in config.objective.campaign:
        names += [case.name] * len(case)
    where = f"corner {d['point']} ({d['label']})" if d["kind"] == "corner" else "its signs"
    return f"{names[index]}: Delta {d['delta']:g}, {where} {s.worst['metrics']['status']}"


def _row(config: TuneConfig, generation: int, k: int, values: list[float], s: Score
         ) -> dict[str, Any]:
    return {"generation": generation, "candidate": k, "score": s.value, "failed": s.failed,
            "oscillating": s.oscillating, "worst_run": worst_text(config, s),
            **{d.key: v for d, v in zip(config.space.dimensions, values)}}


def run_search(config: TuneConfig, progress: bool = False) -> State:
    """Run (or resume) the search into config.out; the final state (best, history)."""
    from tqdm import tqdm

    from ..sim.batch import DEFAULT_LANES

    check_config(config)
    lanes = config.lanes or DEFAULT_LANES
    out = config.out
    with folder_lock(out):
        state = _prepare(out, config)
        total = 1 + math.ceil(max(0, config.budget - 1) / config.popsize)
        todo = total - 1 - state.generation
        if todo <= 0:
            return state
        executor = process_pool(config.workers)
        try:
            with tqdm(total=total, initial=state.generation + 1, unit="gen", disable=not progress,
                      file=sys.stderr, desc="tune") as bar:
                while state.generation + 1 < total:
                    state = _generation(config, state, executor, lanes)
                    _save(out, state)
                    bar.set_postfix(best=f"{state.best['score']:.4g}")
                    bar.update(1)
        except KeyboardInterrupt:
            stop_workers(executor)
            raise
        finally:
            executor.shutdown(wait=True, cancel_futures=True)
    return state


def _generation(config: TuneConfig, state: State, executor: Any, lanes: int) -> State:
    generation = state.generation + 1
    es = state.es
    if generation == 0:
        units = [config.space.start_unit()]
    else:
        es = es or _new_es(config)
        units = [list(map(float, x)) for x in es.ask()]
    values = [[d.start for d in config.space.dimensions]] if generation == 0 else \
        [config.space.values(u) for u in units]  # the start exactly, not through the log
    scores = evaluate(config, values, executor, lanes)
    told = state.told
    if generation > 0:
        es.tell([np.asarray(u) for u in units], [s.value for s in scores])
        told = [*told, [units, [s.value for s in scores]]]
    rows = [*state.rows, *(_row(config, generation, k, v, s)
                           for k, (v, s) in enumerate(zip(values, scores)))]
    best = state.best
    for k, s in enumerate(scores):
        if best is None or s.value < best["score"]:
            best = {"score": s.value, "generation": generation, "candidate": k,
                    "values": values[k], "failed": s.failed, "worst_run": worst_text(config, s)}
    return State(generation, state.evaluations + len(units), es, best, rows, told)
