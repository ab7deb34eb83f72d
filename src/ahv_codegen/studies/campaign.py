"""`python -m ahv_codegen.campaign`: robustness sweeps of the closed loop over the uncertainty box.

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
task is a batch of --lanes runs (default ahv_codegen.batch.DEFAULT_LANES) advanced together in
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
    DIR/plots/*.png       histograms of rms_V / rms_h, trajectories of the worst runs
    DIR/.campaign.lock    held while a campaign process writes DIR (one at a time)

Every file is written to a temporary name and renamed into place, so a run file is complete
or absent. Rerunning the same command into DIR resumes: finished runs are skipped. A run file
carries the sha256 of the canonical JSON (sorted keys, no spaces) of its definition, metrics and
divergence; on resume a file that does not parse, breaks the record schema (RECORD_KEYS,
REQUIRED_METRICS, OPTIONAL_METRICS) or its checksum is run again, with one warning line naming
it, whatever it holds. A sound file of another campaign, and a DIR whose campaign.toml records a
different definition, are refused (exit 2): a campaign's results never mix with another's;
choose another --out, or delete DIR to start over.

Exit codes: 0 done (runs that diverge are results, counted in the summary), 2 bad input (one
line on stderr, nothing written; also a DIR holding another campaign, or --scheduler without
dask.distributed installed or reachable), 1 a run failed or the toolchain failed (finished runs
are kept: rerun to resume), 130 interrupted (Ctrl-C; rerun to resume).
"""

from __future__ import annotations

import argparse
import contextlib
import copy
import fcntl
import itertools
import json
import os
import signal
import sys
import threading
import time
import tomllib
from concurrent.futures import FIRST_COMPLETED, Executor, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator, Mapping, Sequence

import tomli_w

from ..core import controllers
from ..core import scenario as scenarios
from ..core.atomic import write_atomic
from .campaign_summary import (SERIES_COLUMNS, STATUSES, print_table, write_plots,
                               write_summary, worst_runs)
from ..cli.app import OneLineParser
from ..derive.models import DEFAULT_MODEL
from ..derive.models import load as load_definition
from ..core.errors import InputError, ToolchainError, report

#: Uncertain parameters of the default model (the AHV: 6); a campaign uses its scenario's model's.
N_PARAMS = DEFAULT_MODEL.n_params
RUNS_DIR = "runs"
DEFINITION_FILE = "campaign.toml"
LOCK_FILE = ".campaign.lock"
KEYS = ("scenario", "model", "delta", "controller", "t_switch", "t_final", "corners", "samples",
        "seed")
MAX_SAMPLES = 10**7


class CampaignError(InputError):
    """A bad campaign definition, flag or output folder: the message names it (exit 2)."""


class RunFailed(RuntimeError):
    """A run raised (not diverged: raised) on a worker (exit 1)."""


# --------------------------------------------------------------------------- uncertainty points

def corner_signs(corner: int, n: int = N_PARAMS) -> tuple[float, ...]:
    """Signs of corner c of n parameters: -1 on parameter j when bit (n - 1 - j) of c is set,
    else +1."""
    if not 0 <= corner < 2 ** n:
        raise ValueError(f"corner {corner} is not in 0..{2 ** n - 1}")
    return tuple(-1.0 if corner >> (n - 1 - j) & 1 else 1.0 for j in range(n))


def sample_signs(seed: int, sample: int, n: int = N_PARAMS) -> tuple[float, ...]:
    """Sample j of seed s: u ~ U[-1, 1]^n from child j of SeedSequence(s) (p = Delta * u)."""
    import numpy as np

    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(sample,)))
    return tuple(float(v) for v in rng.uniform(-1.0, 1.0, n))


def signs_label(signs: Sequence[float]) -> str:
    """'+-++-+' for a corner."""
    return "".join("+" if s > 0 else "-" for s in signs)


# --------------------------------------------------------------------------- one run

@dataclass(frozen=True)
class RunSpec:
    """One closed-loop run: its index, its point in the campaign and the base scenario."""

    index: int
    kind: str  # "corner" or "sample"
    point: int  # corner number 0..63, or sample number
    delta: float
    controller: str
    t_switch: float
    signs: tuple[float, ...]  # p = delta * signs
    base: Mapping[str, Any] = field(compare=False, repr=False)

    @property
    def p(self) -> list[float]:
        return [self.delta * s for s in self.signs]

    @property
    def overrides(self) -> dict[str, Any]:
        """The scenario keys this run sets over the campaign's base scenario."""
        return {"controller": self.controller,
                "uncertainty": {"delta": self.delta, "t_switch": self.t_switch,
                                "signs": list(self.signs)}}

    def scenario(self) -> dict[str, Any]:
        """The resolved scenario of this run."""
        s = copy.deepcopy(dict(self.base))
        for key, value in self.overrides.items():
            s[key] = {**s[key], **value} if isinstance(value, dict) else value
        return s

    def definition(self) -> dict[str, Any]:
        """What identifies the run (JSON-ready): stored in its run file, checked on resume."""
        return {"run": self.index, "kind": self.kind, "point": self.point,
                "label": signs_label(self.signs) if self.kind == "corner" else "",
                "delta": self.delta, "controller": self.controller, "t_switch": self.t_switch,
                "signs": list(self.signs), "p": self.p}

    def describe(self) -> str:
        what = (f"corner {self.point} ({signs_label(self.signs)})" if self.kind == "corner"
                else f"sample {self.point}")
        return (f"run {self.index}: {what}, Delta = {self.delta:g}, {self.controller}, "
                f"t_switch = {self.t_switch:g} s")


def run_one(spec: RunSpec) -> dict[str, Any]:
    """Simulate one run; a plain, JSON-ready dict (runs on processes and Dask workers alike)."""
    from ..sim.simulate import simulate

    return _record(spec, simulate(spec.scenario()))


def run_batch(specs: Sequence[RunSpec], lanes: int) -> list[dict[str, Any]]:
    """Simulate runs `lanes` at a time in the lane-batched rollout (ahv_codegen.batch), without
    their logs (a record holds metrics only); the records of run_one, in the order of specs."""
    from ..sim.batch import simulate_batch

    results = simulate_batch([s.scenario() for s in specs], lanes=lanes, log=False)
    return [_record(spec, result) for spec, result in zip(specs, results)]


def _record(spec: RunSpec, result: Any) -> dict[str, Any]:
    from ..sim.outputs import metrics_record

    record = metrics_record(result)
    divergence = record.pop("divergence")
    return sealed({"run": spec.index, "definition": spec.definition(), "metrics": record,
                   "divergence": divergence})


# --------------------------------------------------------------------------- run records

RECORD_KEYS = frozenset({"run", "definition", "metrics", "divergence", "checksum"})
DEFINITION_KEYS = frozenset({"run", "kind", "point", "label", "delta", "controller", "t_switch",
                             "signs", "p"})
_NUMBER, _OR_NULL, _INT, _BOOL, _STR = "a number", "a number or null", "an integer", "a bool", \
    "a string"
#: The metrics a record must have, by type; the checksum covers every other key too.
REQUIRED_METRICS = {
    **dict.fromkeys(("rms_V", "rms_h", "max_abs_V", "max_abs_h", "tv_eta_c", "tv_delta_e",
                     "t_final", "dt", "delta", "wall_seconds"), _NUMBER),
    **dict.fromkeys(("rms_V_after", "rms_h_after", "max_abs_V_after", "max_abs_h_after"),
                    _OR_NULL),
    "guard_steps": _INT, "steps": _INT, "diverged": _BOOL, "controller": _STR,
}
#: Metrics of the newer loop: absent from older records, typed when present.
OPTIONAL_METRICS = {"sat_eta_c": _NUMBER, "sat_delta_e": _NUMBER, "osc_delta_e": _OR_NULL,
                    "max_abs_V_final": _OR_NULL, "max_abs_h_final": _OR_NULL,
                    "rbf_off_grid": _NUMBER,
                    "oscillating": _BOOL, "lost_track": _BOOL, "status": _STR}


def _is(value: Any, kind: str) -> bool:
    number = isinstance(value, (int, float)) and not isinstance(value, bool)
    return {_NUMBER: number, _OR_NULL: number or value is None,
            _INT: isinstance(value, int) and not isinstance(value, bool),
            _BOOL: isinstance(value, bool), _STR: isinstance(value, str)}[kind]


def checksum(record: Mapping[str, Any]) -> str:
    """sha256 of the canonical JSON (sorted keys, no spaces) of definition, metrics, divergence."""
    import hashlib

    body = {k: record[k] for k in ("definition", "metrics", "divergence")}
    text = json.dumps(body, sort_keys=True, separators=(",", ":"), ensure_ascii=True)
    return hashlib.sha256(text.encode()).hexdigest()


def sealed(record: dict[str, Any]) -> dict[str, Any]:
    """The record with its checksum (what a run file holds)."""
    return {**record, "checksum": checksum(_json_normal(record))}


def _schema_problem(record: Any) -> str | None:
    if not isinstance(record, dict):
        return f"holds a JSON {type(record).__name__}, not a run record"
    if set(record) != RECORD_KEYS:
        keys = sorted(set(record) ^ RECORD_KEYS)
        return f"keys {', '.join(keys)} missing or unexpected"
    d, m, stop = record["definition"], record["metrics"], record["divergence"]
    if not isinstance(d, dict) or set(d) != DEFINITION_KEYS:
        return "definition is not a run definition"
    if not _is(record["run"], _INT) or record["run"] != d["run"]:
        return "run is not the definition's run number"
    if not isinstance(m, dict):
        return "metrics is not an object"
    for key, kind in [*REQUIRED_METRICS.items(), *OPTIONAL_METRICS.items()]:
        if (key in REQUIRED_METRICS or key in m) and not _is(m.get(key, ...), kind):
            return f"metrics.{key}: " + (f"got {m[key]!r}; expected {kind}" if key in m
                                         else "missing")
    if "status" in m and m["status"] not in STATUSES:
        return f"metrics.status: got {m['status']!r}; expected one of {', '.join(STATUSES)}"
    if stop is not None and not (isinstance(stop, dict) and isinstance(stop.get("reason"), str)
                                 and _is(stop.get("time"), _NUMBER)):
        return "divergence is neither null nor a reason and a time"
    if m["diverged"] != (stop is not None) or ("status" in m and
                                               (m["status"] == "diverged") != m["diverged"]):
        return "diverged, status and divergence disagree"
    if not isinstance(record["checksum"], str):
        return "checksum is not a string"
    return None


def record_problem(record: Any) -> str | None:
    """Why a parsed run file cannot be trusted (schema, then checksum), or None."""
    problem = _schema_problem(record)
    if problem is None and record["checksum"] != checksum(record):
        problem = "checksum does not match its content (edited or damaged)"
    return problem


def run_series(spec: RunSpec) -> dict[str, Any]:
    """Simulate one run again and return the time series the plots need (numpy arrays)."""
    from ..sim.simulate import simulate

    result = simulate(spec.scenario())
    return {"run": spec.index, "series": {c: result[c].copy() for c in SERIES_COLUMNS}}


# --------------------------------------------------------------------------- the campaign

@dataclass(frozen=True)
class CampaignSpec:
    """What to run. Build it with CampaignSpec.create (validates) or from_toml."""

    scenario: Mapping[str, Any]  # the resolved base scenario (t_final applied)
    deltas: tuple[float, ...]
    controllers: tuple[str, ...]
    t_switches: tuple[float, ...]
    corners: bool = False
    samples: int = 0
    seed: int = 0

    @classmethod
    def create(cls, *, scenario: str | Path | Mapping[str, Any] = "paper", model: str | None = None,
               delta: float | Sequence[float] | None = None,
               controller: str | Sequence[str] | None = None,
               t_switch: float | Sequence[float] | None = None, t_final: float | None = None,
               corners: bool = False, samples: int = 0, seed: int = 0,
               where: Callable[[str], str] | None = None) -> CampaignSpec:
        """Validate and resolve; defaults (delta, controller, t_switch) come from the scenario.
        where(key) names a key in error messages (default: the key itself)."""
        raw = {"scenario": scenario, "model": model, "delta": delta, "controller": controller,
               "t_switch": t_switch, "t_final": t_final, "corners": corners, "samples": samples,
               "seed": seed}
        raw = {k: (str(v) if isinstance(v, Path) else v) for k, v in raw.items() if v is not None}
        where = where or _plain
        return _resolve(_normalise(raw, where), where)

    @classmethod
    def from_toml(cls, path: str | Path) -> CampaignSpec:
        return _resolve(*_read_campaign_file(Path(path)))

    @property
    def n_params(self) -> int:
        """Uncertain parameters of the scenario's model: the corners are 2^n_params."""
        return load_definition(self.scenario["model"]).n_params

    @property
    def points(self) -> list[tuple[str, int, tuple[float, ...]]]:
        n = self.n_params
        corners = [("corner", c, corner_signs(c, n)) for c in range(2 ** n)] if self.corners \
            else []
        return corners + [("sample", j, sample_signs(self.seed, j, n))
                          for j in range(self.samples)]

    def runs(self) -> list[RunSpec]:
        """Every run, in index order (deltas x controllers x t_switches x points)."""
        product = itertools.product(self.deltas, self.controllers, self.t_switches, self.points)
        return [RunSpec(k, kind, point, d, c, t, signs, self.scenario)
                for k, (d, c, t, (kind, point, signs)) in enumerate(product)]

    def __len__(self) -> int:
        n_points = (2 ** self.n_params if self.corners else 0) + self.samples
        return len(self.deltas) * len(self.controllers) * len(self.t_switches) * n_points

    def definition(self) -> dict[str, Any]:
        """The resolved definition (campaign.toml): load it back with from_toml."""
        return {"delta": list(self.deltas), "controller": list(self.controllers),
                "t_switch": list(self.t_switches), "t_final": self.scenario["t_final"],
                "corners": self.corners, "samples": self.samples, "seed": self.seed,
                "scenario": copy.deepcopy(dict(self.scenario))}

    def toml(self) -> str:
        return ("# The resolved definition of this campaign (python -m ahv_codegen.campaign).\n"
                "# Resuming into this folder needs the same definition; rerun it with\n"
                "# --campaign <this file>. [scenario] is the resolved base scenario.\n"
                + tomli_w.dumps(self.definition()))


# --------------------------------------------------------------------------- validation

def _plain(key: str) -> str:
    return key


def _listed(value: Any, key: str, where: Callable[[str], str]) -> list[Any]:
    items = value if isinstance(value, (list, tuple)) else [value]
    if not items:
        raise CampaignError(f"{where(key)}: an empty list; give at least one value")
    return list(items)


def _check_scenario_key(key: str, piece: dict[str, Any], where: Callable[[str], str]) -> Any:
    try:
        clean = scenarios.validate(piece)
    except scenarios.ScenarioError as exc:
        raise CampaignError(f"{where(key)}: {exc}") from None
    value = next(iter(clean.values()))
    return next(iter(value.values())) if isinstance(value, dict) else value


def _no_duplicates(values: list[Any], key: str, where: Callable[[str], str]) -> tuple[Any, ...]:
    for i, v in enumerate(values):
        if v in values[:i]:
            raise CampaignError(f"{where(key)}: {v!r} is given twice")
    return tuple(values)


def _integer(value: Any, key: str, where: Callable[[str], str], lo: int, hi: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        raise CampaignError(f"{where(key)}: got {value!r}; expected an integer in [{lo}, {hi}]")
    return value


#: The list keys, each value checked as the scenario key it sets.
_LIST_KEYS: dict[str, Callable[[Any], dict[str, Any]]] = {
    "delta": lambda v: {"uncertainty": {"delta": v}},
    "controller": lambda v: {"controller": v},
    "t_switch": lambda v: {"uncertainty": {"t_switch": v}},
}


def _normalise(raw: Mapping[str, Any], where: Callable[[str], str]) -> dict[str, Any]:
    """Check each key given (types, ranges, duplicates); cross-key checks come in _resolve."""
    out: dict[str, Any] = {}
    for key, value in raw.items():
        if key not in KEYS:
            raise CampaignError(f"{where(key)}: unknown key; allowed: {', '.join(KEYS)}")
        if key == "scenario":
            if not isinstance(value, (str, dict)) or (isinstance(value, str) and not value.strip()):
                raise CampaignError(f"{where(key)}: got {type(value).__name__} {value!r}; expected "
                                    "a builtin scenario name, a .toml file or a [scenario] table")
            out[key] = value
        elif key in _LIST_KEYS:
            checked = [_check_scenario_key(key, _LIST_KEYS[key](v), where)
                       for v in _listed(value, key, where)]
            out[key] = _no_duplicates(checked, key, where)
        elif key in ("t_final", "model"):
            out[key] = _check_scenario_key(key, {key: value}, where)
        elif key == "corners":
            if not isinstance(value, bool):
                raise CampaignError(f"{where(key)}: got {value!r}; expected true or false")
            out[key] = value
        elif key == "samples":
            out[key] = _integer(value, key, where, 0, MAX_SAMPLES)
        elif key == "seed":
            out[key] = _integer(value, key, where, 0, 2**63 - 1)
    return out


def _resolve(values: Mapping[str, Any], where: Callable[[str], str]) -> CampaignSpec:
    """The CampaignSpec of normalised values: the base scenario, defaults, cross-key checks."""
    source = values.get("scenario", "paper")
    extra = {key: values[key] for key in ("t_final", "model") if key in values}
    try:
        if isinstance(source, dict):
            base = scenarios.load("paper", {**source, **extra})
        else:
            base = scenarios.load(source, extra)
    except scenarios.ScenarioError as exc:
        text = str(exc).removeprefix("--scenario: ")
        raise CampaignError(f"{where('scenario')}: {text}") from None
    unc = base["uncertainty"]
    spec = CampaignSpec(scenario=base,
                        deltas=tuple(values.get("delta", (unc["delta"],))),
                        controllers=tuple(values.get("controller", (base["controller"],))),
                        t_switches=tuple(values.get("t_switch", (unc["t_switch"],))),
                        corners=values.get("corners", False), samples=values.get("samples", 0),
                        seed=values.get("seed", 0))
    for t in spec.t_switches:
        if t >= base["t_final"]:
            raise CampaignError(f"{where('t_switch')}: {t!r} is not below t_final "
                                f"{base['t_final']!r}: the uncertainty would never switch on")
    if not spec.corners and not spec.samples:
        raise CampaignError(f"{where('corners')}: nothing to run: ask for the sign corners "
                            "(--corners, corners = true) and/or random samples (--samples N)")
    return spec


def _read_campaign_file(path: Path) -> tuple[dict[str, Any], Callable[[str], str]]:
    """The normalised values of a campaign TOML file and the namer of its keys."""
    def where(key: str) -> str:
        return f"--campaign {path}: {key}"

    try:
        data = tomllib.loads(path.read_text())
    except OSError as exc:
        raise CampaignError(f"--campaign: cannot read {str(path)!r} ({exc.strerror})") from None
    except UnicodeDecodeError:
        raise CampaignError(f"--campaign: {str(path)!r} is not UTF-8 text") from None
    except tomllib.TOMLDecodeError as exc:
        raise CampaignError(f"--campaign {path}: not valid TOML ({exc})") from None
    values = _normalise(data, where)
    source = values.get("scenario")
    if isinstance(source, str) and source not in scenarios.builtin_names():
        if not Path(source).is_absolute():  # a path in the file is relative to the file
            values["scenario"] = str(path.parent / source)
    return values, where


# --------------------------------------------------------------------------- the output folder

def run_path(out: Path, index: int) -> Path:
    return out / RUNS_DIR / f"{index:06d}.json"


def _normal_toml(data: Mapping[str, Any]) -> dict[str, Any]:
    return tomllib.loads(tomli_w.dumps(dict(data)))


@contextlib.contextmanager
def folder_lock(out: Path) -> Iterator[None]:
    """Create DIR and hold DIR/.campaign.lock: one campaign process writes a folder at a time
    (the lock goes with the process, SIGKILL included)."""
    from ..sim.outputs import OutputError, check_writable

    try:
        check_writable(out)
    except OutputError as exc:
        raise CampaignError(str(exc)) from None
    fd = os.open(out / LOCK_FILE, os.O_CREAT | os.O_RDWR, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise CampaignError(f"--out {out}: another campaign process is writing it") from None
        yield
    finally:
        os.close(fd)


def prepare_folder(out: Path, spec: CampaignSpec) -> None:
    """Check a resumed DIR holds this campaign, or record the definition in a new one."""
    recorded = out / DEFINITION_FILE
    if recorded.exists():
        try:
            old = tomllib.loads(recorded.read_text())
        except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
            raise CampaignError(f"--out {out}: {DEFINITION_FILE} is unreadable; remove the "
                                "folder or choose another --out") from None
        new = _normal_toml(spec.definition())
        if old != new:
            keys = sorted(k for k in set(old) | set(new) if old.get(k) != new.get(k))
            raise CampaignError(f"--out {out}: holds another campaign (differs in "
                                f"{', '.join(keys)}); resume it with --campaign "
                                f"{recorded}, or choose another --out")
    elif (out / RUNS_DIR).exists() and any((out / RUNS_DIR).iterdir()):
        raise CampaignError(f"--out {out}: has {RUNS_DIR}/ but no {DEFINITION_FILE}; not a "
                            "campaign folder this tool can resume")
    else:
        write_atomic(recorded, spec.toml().encode())
    (out / RUNS_DIR).mkdir(exist_ok=True)
    for stale in (out / RUNS_DIR).glob(".*.tmp"):  # left by a writer killed mid-write
        stale.unlink(missing_ok=True)


def finished_runs(out: Path, specs: Sequence[RunSpec]) -> dict[int, dict[str, Any]]:
    """The records already in DIR/runs: a record that is unreadable, breaks the schema or its
    checksum is run again (one warning line); a sound one of another campaign is refused."""
    done: dict[int, dict[str, Any]] = {}
    for spec in specs:
        path = run_path(out, spec.index)
        try:
            record = json.loads(path.read_text())
        except FileNotFoundError:
            continue
        except (OSError, ValueError):
            print(f"warning: {path} is unreadable; running it again", file=sys.stderr)
            continue
        problem = record_problem(record)
        if problem:
            print(f"warning: {path}: {problem}; running it again", file=sys.stderr)
            continue
        if record["definition"] != _json_normal(spec.definition()):
            raise CampaignError(f"--out {out}: {path.name} does not belong to this campaign "
                                f"(expected {spec.describe()})")
        done[spec.index] = record
    return done


def write_record(out: Path, record: dict[str, Any]) -> None:
    write_atomic(run_path(out, record["run"]), (json.dumps(record, indent=1) + "\n").encode())


def _json_normal(value: Any) -> Any:
    return json.loads(json.dumps(value))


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

    try:
        fill()
        while running:
            finished, _ = wait(running, return_when=FIRST_COMPLETED)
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
                    record = _json_normal(record)
                    records.append(record)
                    if on_record:
                        on_record(record)
            fill()
    finally:
        for future in running:
            future.cancel()
    return sorted(records, key=lambda r: r["run"])


def _watch_parent(parent: int) -> None:
    while os.getppid() == parent:
        time.sleep(1.0)
    os._exit(1)  # the campaign process died (e.g. SIGKILL): do not linger as an orphan


def _worker_init(parent: int) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the campaign process's to handle
    threading.Thread(target=_watch_parent, args=(parent,), daemon=True).start()


def stop_workers(executor: Any) -> None:
    """End a process pool's workers now (on Ctrl-C: a batch in flight would take seconds to
    finish; its runs are not written, so a rerun does them again). The pool's own thread then
    finds it broken and may trip over futures already cancelled (InvalidStateError): that is
    the end we asked for, not an error to print."""
    from concurrent.futures import InvalidStateError

    previous = threading.excepthook

    def quiet(args: threading.ExceptHookArgs) -> None:
        if not issubclass(args.exc_type, InvalidStateError):
            previous(args)

    threading.excepthook = quiet
    for process in list((getattr(executor, "_processes", None) or {}).values()):
        process.terminate()


def process_pool(workers: int | None = None) -> ProcessPoolExecutor:
    """The default executor: `workers` spawned processes (default os.cpu_count()), reused."""
    import multiprocessing

    return ProcessPoolExecutor(max_workers=workers or os.cpu_count() or 1,
                               mp_context=multiprocessing.get_context("spawn"),
                               initializer=_worker_init, initargs=(os.getpid(),))


def dask_client(address: str) -> Any:
    """A dask.distributed Client on the scheduler at address (dask imported only here)."""
    try:
        from dask.distributed import Client
    except ImportError:
        raise CampaignError("--scheduler: needs dask.distributed, which is not installed: "
                            "pip install 'ahv-codegen[dask]'") from None
    try:
        return Client(address, timeout="10s", set_as_default=False)
    except (OSError, TimeoutError, ValueError) as exc:
        text = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise CampaignError(f"--scheduler: cannot connect to {address!r} ({text})") from None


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
    runs per batched rollout (default ahv_codegen.batch.DEFAULT_LANES; 1: one run per call)."""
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
            wanted = worst_runs(summary)
            series = {r["run"]: r["series"] for r in
                      (f.result() for f in [executor.submit(run_series, specs[k]) for k in wanted])}
            files += write_plots(out, records, summary, series)
    except KeyboardInterrupt:
        if owned:
            stop_workers(executor)
        raise
    finally:
        if owned:
            executor.shutdown(wait=True, cancel_futures=True)
    return CampaignResult(spec, records, summary, len(fresh), time.perf_counter() - start, files)


# --------------------------------------------------------------------------- command line

def parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog="python -m ahv_codegen.campaign",
                description="Robustness sweeps of the RBF-DSC closed loop over the uncertainty "
                            "box: runs = deltas x controllers x t-switches x (corners + samples).")
    p.add_argument("--campaign", type=Path, metavar="FILE",
                   help="a campaign TOML file (keys: scenario, model, delta, controller, "
                        "t_switch, t_final, corners, samples, seed); flags override its keys")
    p.add_argument("--scenario", help="base scenario: builtin name or TOML file (default: paper)")
    p.add_argument("--model", help="builtin model flown (default: the scenario's)")
    p.add_argument("--corners", action="store_true", default=None,
                   help="the 2^n sign corners of the model's n uncertainties (the AHV: 64)")
    p.add_argument("--samples", type=int, metavar="N", help="N random points in the box")
    p.add_argument("--seed", type=int, help="seed of the random samples (default 0)")
    p.add_argument("--delta", type=float, nargs="+", help="Delta value(s), e.g. 0.1 0.2")
    p.add_argument("--controller", nargs="+", help=f"of {', '.join(controllers.NAMES)}")
    p.add_argument("--t-switch", type=float, nargs="+",
                   help="switch time(s) of the uncertainty [s]")
    p.add_argument("--t-final", type=float, help="run length [s]")
    p.add_argument("--workers", type=int, help="worker processes (default: os.cpu_count())")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="run on this Dask scheduler instead (needs ahv-codegen[dask])")
    p.add_argument("--out", type=Path, help="output folder (default: results/campaign)")
    p.add_argument("--lanes", type=int, metavar="L",
                   help="runs per batched rollout call (default: ahv_codegen.batch.DEFAULT_LANES; "
                        "1: one run per call, the scalar rollout)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots (and re-runs)")
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
    return p


_FLAG_KEYS = {"scenario": "scenario", "model": "model", "corners": "corners", "samples": "samples", "seed": "seed",
              "delta": "delta", "controller": "controller", "t_switch": "t_switch",
              "t_final": "t_final"}


def spec_from_args(args: argparse.Namespace) -> CampaignSpec:
    """The campaign of the flags over the --campaign file; errors name the flag or the key."""
    file_values, file_where = (_read_campaign_file(args.campaign) if args.campaign
                               else ({}, _plain))
    flags = {key: getattr(args, attr) for attr, key in _FLAG_KEYS.items()
             if getattr(args, attr) is not None}

    def flag_where(key: str) -> str:
        return "--" + key.replace("_", "-")

    values = {**file_values, **_normalise(flags, flag_where)}

    def where(key: str) -> str:
        if key in flags or not args.campaign:
            return flag_where(key)
        return file_where(key)

    return _resolve(values, where)


def failure_exit(exc: BaseException) -> int | None:
    """Print the one line for a campaign command's failure and return its exit code (2 bad
    input, 130 interrupted, 1 a run or the toolchain failed); None: not ours, re-raise."""
    if isinstance(exc, InputError):
        return report(exc)
    if isinstance(exc, KeyboardInterrupt):
        print("interrupted: finished runs are kept; rerun the same command to resume",
              file=sys.stderr)
        return 130
    if isinstance(exc, (RunFailed, ToolchainError, OSError)):  # finished runs are kept
        return report(exc, then="; finished runs are kept, rerun to resume")
    return None


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    client = None
    try:
        if args.workers is not None and args.workers < 1:
            raise CampaignError(f"--workers: got {args.workers}; expected an integer >= 1")
        if args.workers is not None and args.scheduler:
            raise CampaignError("--workers: not with --scheduler (the cluster has its workers)")
        spec = spec_from_args(args)
        out = args.out or Path("results") / "campaign"
        if args.scheduler:
            client = dask_client(args.scheduler)
        result = run_campaign(spec, out, client, workers=args.workers, plots=not args.no_plots,
                              progress=not args.quiet and sys.stderr.isatty(), lanes=args.lanes)
    except BaseException as exc:
        code = failure_exit(exc)
        if code is None:
            raise
        return code
    finally:
        if client is not None:
            client.close()
    if not args.quiet:
        try:
            print(print_table(result.summary, out, plots=not args.no_plots), flush=True)
        except BrokenPipeError:  # e.g. `| head -1`: the results are on disk, nothing is lost
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    return 0


if __name__ == "__main__":
    # Import the package module, so that what the workers unpickle is ahv_codegen.campaign.*,
    # not __main__.* (a Dask worker has no such __main__).
    from ahv_codegen.studies.campaign import main as _main

    sys.exit(_main())
