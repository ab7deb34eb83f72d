"""A campaign's output folder: its lock (one writer at a time), its recorded definition, the run
files a resumed campaign trusts, and writing one."""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import sys
import tomllib
from pathlib import Path
from typing import Any, Iterator, Mapping, Sequence

import tomli_w

from ..core.atomic import write_atomic
from .points import RunSpec
from .records import json_normal, record_problem
from .spec import CampaignError, CampaignSpec

RUNS_DIR = "runs"
DEFINITION_FILE = "campaign.toml"
LOCK_FILE = ".campaign.lock"


def run_path(out: Path, index: int) -> Path:
    return out / RUNS_DIR / f"{index:06d}.json"


def _normal_toml(data: Mapping[str, Any]) -> dict[str, Any]:
    return tomllib.loads(tomli_w.dumps(dict(data)))


@contextlib.contextmanager
def folder_lock(out: Path) -> Iterator[None]:
    """Create DIR and hold DIR/.campaign.lock: one campaign process writes a folder at a time
    (the lock goes with the process, SIGKILL included). The file is removed when the campaign
    ends, so a finished folder holds only results (a SIGKILL leaves it: harmless, the next
    campaign takes it)."""
    from ..sim.outputs import OutputError, check_writable

    try:
        check_writable(out)
    except OutputError as exc:
        raise CampaignError(str(exc)) from None
    path = out / LOCK_FILE
    fd = _take_lock(path, out)
    try:
        yield
    finally:
        path.unlink(missing_ok=True)  # while held: no other process holds this file
        os.close(fd)


def _take_lock(path: Path, out: Path) -> int:
    """The descriptor of path, locked. A lock taken on a file its holder removed meanwhile is
    of no use (the next process creates a new one): then try again on the new file."""
    while True:
        fd = os.open(path, os.O_CREAT | os.O_RDWR, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise CampaignError(f"--out {out}: another campaign process is writing it") from None
        try:
            if os.stat(path).st_ino == os.fstat(fd).st_ino:
                return fd
        except FileNotFoundError:
            pass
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
    from ..core.scenario import model_of

    done: dict[int, dict[str, Any]] = {}
    model = model_of(dict(specs[0].base)) if specs else None
    for spec in specs:
        path = run_path(out, spec.index)
        try:
            record = json.loads(path.read_text())
        except FileNotFoundError:
            continue
        except (OSError, ValueError, RecursionError):
            print(f"warning: {path} is unreadable; running it again", file=sys.stderr)
            continue
        problem = record_problem(record, model)
        if problem:
            print(f"warning: {path}: {problem}; running it again", file=sys.stderr)
            continue
        if record["definition"] != json_normal(spec.definition()):
            raise CampaignError(f"--out {out}: {path.name} does not belong to this campaign "
                                f"(expected {spec.describe()})")
        done[spec.index] = record
    return done


def write_record(out: Path, record: dict[str, Any]) -> None:
    write_atomic(run_path(out, record["run"]), (json.dumps(record, indent=1) + "\n").encode())

