"""A campaign's run record: its schema (RECORD_KEYS, REQUIRED_METRICS, OPTIONAL_METRICS) and
checksum, so a resumed campaign trusts a run file only if it is whole and unedited."""

from __future__ import annotations

import json
from typing import Any, Mapping

from ..core.errors import shown
from ..core.statuses import STATUSES
from ..derive.model_def import ModelDefinition
from ..derive.models import DEFAULT_MODEL


RECORD_KEYS = frozenset({"run", "definition", "metrics", "divergence", "checksum"})
DEFINITION_KEYS = frozenset({"run", "kind", "point", "label", "delta", "controller", "t_switch",
                             "signs", "p"})
_NUMBER, _OR_NULL, _INT, _BOOL, _STR = "a number", "a number or null", "an integer", "a bool", \
    "a string"


def required_metrics(model: ModelDefinition) -> dict[str, str]:
    """The metrics a record of model must have, by type (named by its outputs and inputs); the
    checksum covers every other key too."""
    ys, us = [o.state for o in model.outputs], model.input_names
    return {
        **dict.fromkeys((*(f"rms_{y}" for y in ys), *(f"max_abs_{y}" for y in ys),
                         *(f"tv_{u}" for u in us), "t_final", "dt", "delta", "wall_seconds"),
                        _NUMBER),
        **dict.fromkeys((*(f"rms_{y}_after" for y in ys), *(f"max_abs_{y}_after" for y in ys)),
                        _OR_NULL),
        "guard_steps": _INT, "steps": _INT, "diverged": _BOOL, "controller": _STR,
    }


def optional_metrics(model: ModelDefinition) -> dict[str, str]:
    """Metrics of the newer loop: absent from older records, typed when present."""
    ys, us = [o.state for o in model.outputs], model.input_names
    return {**dict.fromkeys((f"sat_{u}" for u in us), _NUMBER),
            f"osc_{model.loop.lagged_input}": _OR_NULL, "osc_line": _OR_NULL,
            **dict.fromkeys((f"max_abs_{y}_final" for y in ys), _OR_NULL),
            "rbf_off_grid": _NUMBER,
            "oscillating": _BOOL, "lost_track": _BOOL, "status": _STR}


#: The AHV's (the schema of the paper's vehicle's records).
REQUIRED_METRICS = required_metrics(DEFAULT_MODEL)
OPTIONAL_METRICS = optional_metrics(DEFAULT_MODEL)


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
    return {**record, "checksum": checksum(json_normal(record))}


def _schema_problem(record: Any, model: ModelDefinition) -> str | None:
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
    required = required_metrics(model)
    for key, kind in [*required.items(), *optional_metrics(model).items()]:
        if (key in required or key in m) and not _is(m.get(key, ...), kind):
            return f"metrics.{key}: " + (f"got {shown(m[key])}; expected {kind}" if key in m
                                         else "missing")
    if "status" in m and m["status"] not in STATUSES:
        return f"metrics.status: got {shown(m['status'])}; expected one of {', '.join(STATUSES)}"
    if stop is not None and not (isinstance(stop, dict) and isinstance(stop.get("reason"), str)
                                 and _is(stop.get("time"), _NUMBER)):
        return "divergence is neither null nor a reason and a time"
    if m["diverged"] != (stop is not None) or ("status" in m and
                                               (m["status"] == "diverged") != m["diverged"]):
        return "diverged, status and divergence disagree"
    if not isinstance(record["checksum"], str):
        return "checksum is not a string"
    return None


def record_problem(record: Any, model: ModelDefinition = DEFAULT_MODEL) -> str | None:
    """Why a parsed run file of model cannot be trusted (schema, then checksum), or None."""
    problem = _schema_problem(record, model)
    if problem is None and record["checksum"] != checksum(record):
        problem = "checksum does not match its content (edited or damaged)"
    return problem



def json_normal(value: Any) -> Any:
    return json.loads(json.dumps(value))
