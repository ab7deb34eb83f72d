"""Robustness sweeps of the closed loop over the uncertainty box (the command: `ahv campaign`).

What to run is a CampaignSpec (flags, or a TOML file with the same keys); it expands into one
RunSpec per run, the cartesian product deltas x controllers x t_switches x uncertainty points,
with the points varying fastest:

    run = ((i_delta * n_controllers + i_controller) * n_t_switches + i_t_switch) * n_points
          + i_point

The points are the 2^n sign corners of the scenario's model's n uncertain parameters (the AHV:
64; corner c has sign -1 on parameter j, in the model's order, the AHV's d_m, d_S, d_rho, d_Iyy,
d_cbar, d_ce, when bit n - 1 - j of c is set: corner 0 is all +Delta, the paper scenario's
default, corner 2^n - 1 all -Delta), then the random samples: sample j is uniform in the box,
p = Delta * u with u ~ U[-1, 1]^n drawn from default_rng(SeedSequence(seed, spawn_key=(j,))),
which is child j of SeedSequence(seed).spawn(). So run k is the same whatever the number of
workers or the runs already done, and sample j is the same point at every Delta, controller and
switch time (paired comparisons).

`execute(specs, executor)` fans the runs out over any concurrent.futures executor: a process
pool (the default, --workers) or a Dask cluster (--scheduler, through Client.get_executor). A
task is a batch of --lanes runs (default ahv_codegen.sim.batch.DEFAULT_LANES) advanced together in
one call of the lane-batched rollout (`run_batch`), or with --lanes 1 one run through the scalar
rollout (`run_one`); both are top-level and return plain dicts, so both executors can ship them.
A run's numbers do not depend on the batch it ran in, so a resumed campaign is the same as one
run at once.

The output folder DIR:

    DIR/campaign.toml     the resolved definition; `--campaign DIR/campaign.toml` reruns it
    DIR/runs/000123.json  one file per run: its definition, metrics, divergence and checksum
    DIR/summary.csv       one row per run, sorted by run (no wall-clock column: reproducible)
    DIR/summary.json      aggregates over every run (a diverged run ranks worst; see
                          campaign_summary), the diverged, lost and oscillating runs, the
                          identical corners (S and rho swapped); "timing" aside
    DIR/plots/*.png       histograms of rms_V / rms_h, trajectories of the worst runs (rms_V,
                          rms_h, the first diverged and lost) and of the oscillating run
                          still oscillating most at the end (most_oscillating.png)
    DIR/.campaign.lock    held while a campaign process writes DIR (one at a time), then removed

Every file is written to a temporary name and renamed into place, so a run file is complete
or absent. Rerunning the same command into DIR resumes: finished runs are skipped. A run file
carries the sha256 of the canonical JSON (sorted keys, no spaces) of its definition, metrics and
divergence; on resume a file that does not parse, breaks the record schema (RECORD_KEYS,
REQUIRED_METRICS, OPTIONAL_METRICS) or its checksum is run again, with one warning line naming
it, whatever it holds. A sound file of another campaign, and a DIR whose campaign.toml records a
different definition, are refused (exit 2): a campaign's results never mix with another's;
choose another --out, or delete DIR to start over.

The jobs, one module each: points (uncertainty points, RunSpec, running one or a batch),
records (the run record's schema and checksum), spec (CampaignSpec and its validation), store
(the folder, its lock, resuming), pool (processes, Dask, the workers' watchdog); this module
runs a campaign (execute, run_campaign) and is the campaign API: it re-exports their names.
"""

from __future__ import annotations

import itertools
import os
import sys
import time
from concurrent.futures import FIRST_COMPLETED, Executor, Future, wait
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable

from ..core.scenario import model_of
from ..sim.simulate import held_signals
from .campaign_summary import print_table, write_plots, write_summary, worst_runs  # noqa: F401
from .points import (RunSpec, corner_signs, run_batch, run_one, run_series,  # noqa: F401
                     sample_signs, signs_label)
from .pool import POLL_SECONDS, dask_client, gather, process_pool, stop_workers  # noqa: F401
from .records import checksum, json_normal, record_problem, sealed  # noqa: F401
from .spec import CampaignError, CampaignSpec, spec_from_args  # noqa: F401
from .store import finished_runs, folder_lock, prepare_folder, run_path, write_record  # noqa: F401


class RunFailed(RuntimeError):
    """A run raised (not diverged: raised) on a worker (exit 1)."""


# --------------------------------------------------------------------------- execution

def execute(specs: Iterable[RunSpec], executor: Executor, *, window: int = 64,
            on_record: Callable[[dict[str, Any]], None] | None = None,
            lanes: int = 1) -> list[dict[str, Any]]:
    """Run every spec on executor (at most `window` tasks in flight); the records, sorted by run.

    With lanes > 1 a task is up to `lanes` consecutive runs in one batched rollout (run_batch;
    every run of a campaign has the base scenario's structure, and a run gives the same numbers
    in any batch, so a resumed campaign is the uninterrupted one), with lanes = 1 one run
    (run_one, the scalar rollout).
    on_record is called in this process as each run finishes (write it, tick a bar). A run that
    raises cancels the rest and raises RunFailed; diverged runs are ordinary records.
    """
    pending = iter(specs)
    running: dict[Future, list[RunSpec]] = {}
    records: list[dict[str, Any]] = []

    def fill() -> None:
        while len(running) < window:
            batch = list(itertools.islice(pending, max(1, lanes)))
            if not batch:
                return
            if lanes > 1:  # even a batch of one: the same numbers as in any other batch
                running[executor.submit(run_batch, batch, lanes)] = batch
            else:
                for spec in batch:
                    running[executor.submit(run_one, spec)] = [spec]

    def take(finished: set[Future]) -> None:
        for future in finished:
            batch = running.pop(future)
            try:
                result = future.result()
            except Exception as exc:
                what = batch[0].describe() if len(batch) == 1 else \
                    f"runs {batch[0].index}-{batch[-1].index} (a batch)"
                raise RunFailed(f"{what} failed: "
                                f"{type(exc).__name__}: {exc}".splitlines()[0]) from exc
            for record in (result if isinstance(result, list) else [result]):
                record = json_normal(record)
                records.append(record)
                if on_record:
                    on_record(record)

    try:
        with held_signals():  # a signal takes effect between two polls (see pool.py)
            fill()
        while running:
            with held_signals():
                finished, _ = wait(running, POLL_SECONDS, return_when=FIRST_COMPLETED)
                take(finished)
                fill()
    finally:
        with held_signals():
            for future in running:
                future.cancel()
    return sorted(records, key=lambda r: r["run"])



@dataclass
class CampaignResult:
    """A finished campaign: every record (sorted by run), the summary and the files written."""

    spec: CampaignSpec
    records: list[dict[str, Any]]
    summary: dict[str, Any]
    new_runs: int
    wall_seconds: float
    files: list[Path]


def run_campaign(spec: CampaignSpec, out: str | Path, executor: Executor | Any = None, *,
                 workers: int | None = None, plots: bool = True, progress: bool = False,
                 window: int | None = None, lanes: int | None = None) -> CampaignResult:
    """Run (or resume) spec into out; executor: a concurrent.futures Executor, a dask Client,
    or None for a process pool of `workers` processes (created and shut down here). lanes:
    runs per batched rollout (default ahv_codegen.sim.batch.DEFAULT_LANES; 1: one run per call)."""
    from ..sim.batch import DEFAULT_LANES, MAX_LANES

    lanes = DEFAULT_LANES if lanes is None else lanes
    if isinstance(lanes, bool) or not isinstance(lanes, int) or not 1 <= lanes <= MAX_LANES:
        raise CampaignError(f"--lanes: got {lanes!r}; expected an integer in 1..{MAX_LANES}")
    out = Path(out)
    with folder_lock(out):
        return _run_locked(spec, out, executor, workers, plots, progress, window, lanes)


def _prebuild_batch(spec: CampaignSpec, lanes: int, runs: int) -> None:
    """Generate and compile the batched loop here, once, before the workers need it (a
    toolchain failure is then one BuildError in this process)."""
    if lanes > 1 and runs > 1:
        from ..sim.batch import load_batch
        from ..compiled.params import structure_of

        load_batch(structure_of(dict(spec.scenario)), lanes, spec.scenario["model"])


def _run_locked(spec: CampaignSpec, out: Path, executor: Executor | Any, workers: int | None,
                plots: bool, progress: bool, window: int | None, lanes: int) -> CampaignResult:
    from tqdm import tqdm

    start = time.perf_counter()
    specs = spec.runs()
    prepare_folder(out, spec)
    done = finished_runs(out, specs)
    todo = [s for s in specs if s.index not in done]
    _prebuild_batch(spec, lanes, len(todo))
    owned = executor is None
    label = "dask" if hasattr(executor, "get_executor") else None
    if owned:
        parallel = workers or os.cpu_count() or 1
        parallel = max(1, min(parallel, max(len(todo), 2 if plots else 1)))
        executor = process_pool(parallel)
        label = f"{parallel} process" + ("es" if parallel > 1 else "")
    elif hasattr(executor, "get_executor"):  # a dask Client
        parallel = max(1, sum(executor.nthreads().values()))
        label = f"dask ({parallel} threads)"
        executor = executor.get_executor(pure=False)
    else:
        parallel = getattr(executor, "_max_workers", 16)
        label = label or type(executor).__name__
    try:
        with tqdm(total=len(specs), initial=len(done), unit="run", disable=not progress,
                  file=sys.stderr, desc="campaign") as bar:
            def on_record(record: dict[str, Any]) -> None:
                write_record(out, record)
                bar.update(1)

            fresh = execute(todo, executor, window=window or max(32, 4 * parallel),
                            on_record=on_record, lanes=lanes)
        run_wall = time.perf_counter() - start
        records = sorted([*done.values(), *fresh], key=lambda r: r["run"])
        timing = {"wall_seconds": run_wall, "new_runs": len(fresh), "resumed_runs": len(done),
                  "executor": label, "lanes": lanes,
                  "runs_per_second": len(fresh) / run_wall if fresh and run_wall > 0 else None,
                  "run_wall_seconds_total": sum(r["metrics"]["wall_seconds"] for r in records)}
        summary, files = write_summary(out, spec.definition(), records, timing)
        if plots:
            model = model_of(dict(spec.scenario))
            wanted = worst_runs(summary, model)
            series = {r["run"]: r["series"]
                      for r in gather(executor, run_series, [specs[k] for k in wanted])}
            files += write_plots(out, records, summary, series, model)
    except KeyboardInterrupt:
        if owned:
            stop_workers(executor)
        raise
    finally:
        if owned:
            executor.shutdown(wait=True, cancel_futures=True)
    return CampaignResult(spec, records, summary, len(fresh), time.perf_counter() - start, files)

