"""Compile an FMU's sources/ into its platform binary, exporting only the FMI API.

Portable flags (no -march=native: an FMU is copied to other machines), -fvisibility=hidden on
top of the wrapper's own visibility pragma, an undeclared function an error (it would otherwise
link as an undefined symbol and fail only when the FMU is loaded), the compiler from $CC like the
rest of the project.
"""

from __future__ import annotations

import platform
import subprocess
import tempfile
from pathlib import Path

from ..compiled.build import BuildError, compiler_command

FLAGS: tuple[str, ...] = ("-O2", "-std=c99", "-fPIC", "-shared", "-fvisibility=hidden",
                          "-Werror=implicit-function-declaration")


def platform_folder(fmi_version: int) -> tuple[str, str]:
    """(binaries/ folder name, shared-library suffix) of this machine for FMI 2 or 3."""
    system, machine = platform.system(), platform.machine().lower()
    arch = {"amd64": "x86_64", "arm64": "aarch64"}.get(machine, machine)
    suffix = {"Linux": ".so", "Darwin": ".dylib"}.get(system)
    if suffix is None:
        raise BuildError(f"building FMU binaries on {system} is not supported (Linux, macOS)")
    if fmi_version == 2:
        if arch != "x86_64":
            raise BuildError(f"FMI 2 names no binaries folder for {system} on {arch}")
        return {"Linux": "linux64", "Darwin": "darwin64"}[system], suffix
    return f"{arch}-{ {'Linux': 'linux', 'Darwin': 'darwin'}[system]}", suffix


def compile_binary(sources: dict[str, bytes], compiled: tuple[str, ...], include: Path) -> bytes:
    """The shared library built from the named sources (others are #included), with the FMI
    headers found in sources or in include."""
    with tempfile.TemporaryDirectory(prefix="ahv-fmu-") as tmp:
        root = Path(tmp)
        for name, data in sources.items():
            (root / name).write_bytes(data)
        out = root / "fmu.so"
        command = [*compiler_command(), *FLAGS, f"-I{root}", f"-I{include}",
                   *(str(root / c) for c in compiled), "-o", str(out), "-lm"]
        try:
            done = subprocess.run(command, capture_output=True, text=True, check=False)
        except FileNotFoundError:
            raise BuildError(f"C compiler {command[0]!r} not found: install one or set CC") from None
        if done.returncode != 0:
            raise BuildError(f"compiling the FMU failed: {done.stderr.strip()}")
        return out.read_bytes()
