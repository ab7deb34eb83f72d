"""Writing a run's outputs: every file goes to a temporary name first, then all are renamed.

A reader never sees a half-written file; if anything fails before the renames, no output of the
run is left behind. A folder that cannot hold the outputs is an OutputError before any work (bad
input, exit 2); a write that fails on the way out (a full disk) is a WriteError (exit 1).
"""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np

from ..core import scenario as scenarios
from ..core.atomic import OutputError, WriteError, check_writable, describe  # noqa: F401 (the commands take them from here)
from ..core.atomic import write_all_atomic
from .simulate import SimResult

OUTPUT_FILES = ("metrics.json", "timeseries.csv", "timeseries.npz", "scenario.toml")


def metrics_record(result: SimResult) -> dict:
    record = dict(result.metrics)
    d = result.divergence
    record["divergence"] = None if d is None else {
        "reason": d.reason, "time": d.time, "step": d.step, "state": d.state.tolist()}
    return record


def _csv_bytes(result: SimResult) -> bytes:
    buffer = io.StringIO()
    np.savetxt(buffer, result.log, delimiter=",", fmt="%.17g", header=",".join(result.columns),
               comments="")
    return buffer.getvalue().encode()


def _npz_bytes(result: SimResult) -> bytes:
    buffer = io.BytesIO()
    np.savez(buffer, columns=np.array(result.columns),
             **{name: result.log[:, i] for i, name in enumerate(result.columns)})
    return buffer.getvalue()


def write_outputs(folder: Path, result: SimResult) -> list[Path]:
    """metrics.json, timeseries.csv/.npz and scenario.toml, renamed into place together."""
    contents = {
        "metrics.json": (json.dumps(metrics_record(result), indent=2) + "\n").encode(),
        "timeseries.csv": _csv_bytes(result),
        "timeseries.npz": _npz_bytes(result),
        "scenario.toml": scenarios.dumps(result.scenario).encode(),
    }
    return write_all_atomic(folder, contents, "choose another --out")


def fmt(value: float | None, spec: str = "12.4g") -> str:
    """A metric for the console: 'n/a' where it has no data (JSON null)."""
    if value is not None:
        return format(value, spec)
    width = spec.split(".")[0]
    return format("n/a", f">{width}" if width else "")
