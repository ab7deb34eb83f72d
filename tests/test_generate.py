"""Generation matches the committed generated/, lays out every builtin model, flags staleness."""

from __future__ import annotations

import re
import subprocess
import sys
import time
from pathlib import Path

from ahv_codegen.derive.generate import differences, generated_files
from ahv_codegen.core.paths import output_folder
from ahv_codegen.derive.models import BUILTIN, load
from ahv_codegen.core.paths import GENERATED_DIR, PROJECT_ROOT


def generate_into(folder: Path) -> float:
    start = time.perf_counter()
    subprocess.run([sys.executable, "-m", "ahv_codegen.derive", "--out", str(folder)], check=True,
                   capture_output=True, cwd=PROJECT_ROOT)
    return time.perf_counter() - start


def test_every_builtin_model_is_emitted_into_its_own_folder(tmp_path: Path) -> None:
    """Without --model, every builtin model (two emissions byte-identical: test_models.py)."""
    generate_into(tmp_path)
    for name in BUILTIN:
        model = load(name)
        assert (output_folder(tmp_path, model) / f"{model.prefix}_model.c").is_file(), name
    assert (tmp_path / "curved" / "ahv_curved_model.c").is_file()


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


def test_check_of_one_builtin_model_in_another_folder_names_that_folder(tmp_path: Path) -> None:
    """`derive --model curved --out X --check` compares X: a stale X says X and the derive
    command that rewrites it, not generated/ and `make generate` (which never writes X)."""
    command = [sys.executable, "-m", "ahv_codegen.derive", "--model", "curved", "--out",
               str(tmp_path)]
    subprocess.run(command, check=True, capture_output=True, cwd=PROJECT_ROOT)
    stale = tmp_path / "ahv_curved_model.h"
    stale.write_text(stale.read_text() + "\n")
    done = subprocess.run([*command, "--check"], capture_output=True, text=True, cwd=PROJECT_ROOT)
    assert done.returncode == 1
    assert done.stderr.startswith(f"{tmp_path} is stale") and "make generate" not in done.stderr
    assert f"--model curved --out {tmp_path}`" in done.stderr


def test_generated_files_carry_the_do_not_edit_preamble_without_timestamps() -> None:
    for name, text in generated_files().items():
        assert "do not edit" in text.splitlines()[0], name
        assert not re.search(r"\b20[0-9]{2}-[0-9]{2}-[0-9]{2}\b|[0-9]{2}:[0-9]{2}:[0-9]{2}", text), name
