"""Write an FMU (a zip archive) deterministically and atomically.

Fixed timestamps and permissions, names sorted: the same inputs give the same bytes. The archive
is written under a temporary name beside the target and renamed into place, so a reader sees
the old FMU or the new one, never half of one (a set of them: all renamed after all are written, with signals held off between the renames).
"""

from __future__ import annotations

import io
import zipfile
from pathlib import Path

from ..core.atomic import write_all_atomic, write_atomic

_EPOCH = (1980, 1, 1, 0, 0, 0)


def zip_bytes(files: dict[str, bytes]) -> bytes:
    """A zip archive of files (archive path -> content), deterministic."""
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as zf:
        for name in sorted(files):
            info = zipfile.ZipInfo(name, date_time=_EPOCH)
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            zf.writestr(info, files[name])
    return buffer.getvalue()


def write_fmu(path: Path, files: dict[str, bytes]) -> None:
    write_atomic(path, zip_bytes(files))


def write_archives(out_dir: Path, archives: dict[str, dict[str, bytes]]) -> list[Path]:
    """Each archive (file name -> members) under a temporary name in out_dir first, then all
    renamed into place: a failure leaves none of them new, half-written or stray."""
    return write_all_atomic(out_dir, {name: zip_bytes(files) for name, files in archives.items()})
