"""An I/O failure is exit 1 in every command (fmu's full disk as sim's), and a killed campaign
leaves nothing on stderr but what it printed itself (no 'leaked semaphore' warnings)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from ahv_codegen.cli.fmu import main as fmu_main
from ahv_codegen.core.paths import PROJECT_ROOT
from test_faults import cache, one_line, small_disk  # noqa: F401


def test_fmu_on_a_full_disk_is_one_line_exit_1_like_sim(tmp_path: Path, cache: Path,
                                                        capsys) -> None:
    """--out can be made (so it is no bad argument) but the FMU does not fit in two pages."""
    with small_disk(tmp_path / "disk", 2 * os.sysconf("SC_PAGE_SIZE")) as disk:
        out = disk / "fmus"
        assert fmu_main(["--fmus", "plant", "--out", str(out)]) == 1
        line = one_line(capsys.readouterr().err)
        assert line.startswith(f"error: {out}/") and "No space left on device" in line, line
        assert "free space on that disk" in line
        assert list(out.iterdir()) == []  # no FMU, no temporary file


def test_fmu_into_a_folder_it_cannot_write_is_exit_2(tmp_path: Path, cache: Path,
                                                     capsys) -> None:
    out = tmp_path / "locked"
    out.mkdir(mode=0o500)
    if os.access(out, os.W_OK):  # root writes anywhere: make it a file in the way instead
        out.rmdir()
        out.write_text("x")
    assert fmu_main(["--fmus", "plant", "--out", str(out / "sub")]) == 2
    assert one_line(capsys.readouterr().err).startswith(f"error: --out {out}/sub")


@pytest.mark.slow
@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGKILL], ids=["SIGTERM", "SIGKILL"])
def test_a_killed_campaign_leaves_no_warning_on_stderr(tmp_path: Path, signum: int) -> None:
    """Killed with two workers running: stderr is read to its end, which comes only once the
    workers and multiprocessing's resource tracker (which warned of the pool's semaphores)
    have gone too."""
    out = tmp_path / "campaign"
    env = {"AHV_CODEGEN_CACHE": str(tmp_path / "cache"), **os.environ}
    proc = subprocess.Popen([sys.executable, "-m", "ahv_codegen.campaign", "--corners",
                             "--t-final", "20", "--t-switch", "5", "--workers", "2",
                             "--no-plots", "--out", str(out)], cwd=PROJECT_ROOT, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 180
        while not list(out.glob("runs/*.json")) and time.monotonic() < deadline:
            assert proc.poll() is None, proc.communicate()
            time.sleep(0.05)
        proc.send_signal(signum)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert "leaked" not in err and "Traceback" not in err, err
    if signum == signal.SIGKILL:  # nothing of its own either
        assert proc.returncode == -signum and err == "", err
    else:  # its own one line
        assert proc.returncode == 128 + signum and len(err.strip().splitlines()) == 1, err
        assert err.startswith("interrupted: "), err
