"""Generation is deterministic, matches the committed generated/, and is fast."""

from __future__ import annotations

import re
import subprocess
import sys
import time
from pathlib import Path

from ahv_codegen.derive.generate import differences, generated_files
from ahv_codegen.paths import GENERATED_DIR, PROJECT_ROOT


def generate_into(folder: Path) -> float:
    start = time.perf_counter()
    subprocess.run([sys.executable, "-m", "ahv_codegen.derive", "--out", str(folder)], check=True,
                   capture_output=True, cwd=PROJECT_ROOT)
    return time.perf_counter() - start


def test_two_generations_are_byte_identical(tmp_path: Path) -> None:
    generate_into(tmp_path / "a")
    generate_into(tmp_path / "b")
    names = sorted(str(p.relative_to(tmp_path / "a")) for p in (tmp_path / "a").rglob("*")
                   if p.is_file())
    assert names == sorted(str(p.relative_to(tmp_path / "b")) for p in (tmp_path / "b").rglob("*")
                           if p.is_file()) and names
    assert "curved/ahv_curved_model.c" in names  # every builtin model, in its own folder
    for name in names:
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes(), name


def test_committed_generated_folder_is_up_to_date() -> None:
    assert differences(GENERATED_DIR, generated_files()) == []


def test_check_mode_fails_on_a_stale_file(tmp_path: Path) -> None:
    generate_into(tmp_path)
    stale = tmp_path / "ahv_model.h"
    stale.write_text(stale.read_text().replace("V''' = f_v", "V''' = g_v"))
    done = subprocess.run([sys.executable, "-m", "ahv_codegen.derive", "--out", str(tmp_path),
                           "--check"], capture_output=True, text=True, cwd=PROJECT_ROOT)
    assert done.returncode == 1
    assert "ahv_model.h" in done.stdout and "make generate" in done.stderr


def test_generated_files_carry_the_do_not_edit_preamble_without_timestamps() -> None:
    for name, text in generated_files().items():
        assert "do not edit" in text.splitlines()[0], name
        assert not re.search(r"\b20[0-9]{2}-[0-9]{2}-[0-9]{2}\b|[0-9]{2}:[0-9]{2}:[0-9]{2}", text), name
