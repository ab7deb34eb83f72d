"""Which figure files are already drawn from the same data by the same code, so that a second
report with nothing changed rewrites only its text (drawing 21 figures as PNG and PDF is what a
report costs once its runs are cached).

A figure's key is the sha256 of the runs' data digest (ReportData.digest: the cache keys of the
runs), of the source of the report package and the controller registry, and of matplotlib's
version. DIR/runs/figures.json records, per figure, that key and the sha256 of each file written;
a figure is drawn again unless both match (a file edited or removed is drawn again).
"""

from __future__ import annotations

import functools
import hashlib
import json
from pathlib import Path

import matplotlib

from ..core import controllers
from ..core.atomic import write_atomic

RECORD = "figures.json"


@functools.lru_cache(maxsize=1)
def code_digest() -> str:
    """The source the figures are drawn by: this package, the controllers' labels, matplotlib
    (read once per process: the code a process draws with is the code it imported)."""
    sources = sorted(Path(__file__).parent.glob("*.py")) + [Path(controllers.__file__)]
    h = hashlib.sha256(matplotlib.__version__.encode())
    for path in sources:
        h.update(path.name.encode() + path.read_bytes())
    return h.hexdigest()


def figure_key(data_digest: str, stem: str, code: str) -> str:
    return hashlib.sha256(f"{data_digest}|{code}|{stem}".encode()).hexdigest()


def _sha(path: Path) -> str | None:
    try:
        return hashlib.sha256(path.read_bytes()).hexdigest()
    except OSError:
        return None


def read_record(cache: Path) -> dict[str, dict[str, str]]:
    """stem -> {"key": ..., file name: sha256}; empty if missing or unreadable."""
    try:
        record = json.loads((cache / RECORD).read_text())
    except (OSError, ValueError):
        return {}
    return record if isinstance(record, dict) else {}


def up_to_date(record: dict[str, dict[str, str]], stem: str, key: str, files: list[Path]) -> bool:
    entry = record.get(stem)
    if not isinstance(entry, dict) or entry.get("key") != key:
        return False
    return all((sha := _sha(p)) is not None and entry.get(p.name) == sha for p in files)


def entry(key: str, files: list[Path]) -> dict[str, str]:
    return {"key": key, **{p.name: _sha(p) or "" for p in files}}


def write_record(cache: Path, record: dict[str, dict[str, str]]) -> None:
    write_atomic(cache / RECORD, (json.dumps(record, indent=1, sort_keys=True) + "\n").encode())
