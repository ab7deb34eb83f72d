"""Writing a run's outputs: every file goes to a temporary name first, then all are renamed.

A reader never sees a half-written file; if anything fails before the renames, no output of the
run is left behind. A folder that cannot hold the outputs is an OutputError before any work (bad
input, exit 2); a write that fails on the way out (a full disk) is a WriteError (exit 1).
"""

from __future__ import annotations

import io
import json
import os
import signal
import tempfile
from pathlib import Path

import numpy as np

from ..core import scenario as scenarios
from ..core.atomic import OutputError, WriteError, check_writable, describe  # noqa: F401 (the commands take them from here)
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
    staged: list[tuple[str, Path]] = []
    current = folder
    try:
        for name, data in contents.items():
            current = folder / name
            fd, tmp = tempfile.mkstemp(dir=folder, prefix=f".{name}.", suffix=".tmp")
            staged.append((tmp, current))
            with os.fdopen(fd, "wb") as fh:
                fh.write(data)
            os.chmod(tmp, 0o644)
        # no signal between the renames: the set of outputs is complete or absent
        blocked = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
        try:
            for tmp, final in staged:
                current = final
                os.replace(tmp, final)
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, blocked)
    except BaseException as exc:
        for tmp, _ in staged:
            Path(tmp).unlink(missing_ok=True)
        if isinstance(exc, OSError):  # e.g. a full disk: one line, nothing of the run left
            raise WriteError(describe(current, exc, "choose another --out")) from None
        raise
    return [final for _, final in staged]
