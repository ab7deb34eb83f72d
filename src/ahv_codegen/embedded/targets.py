"""The processors the export builds for and the PIL runs on, and the tools each needs.

One entry per target: its compiler, how QEMU runs a program for it, and the apt package that
provides each tool, so a missing tool is one line naming what to install.
"""

from __future__ import annotations

import shutil
from pathlib import Path
from dataclasses import dataclass

from ..core.errors import InputError, ToolchainError


@dataclass(frozen=True)
class Target:
    """One processor of the export's Makefile (its TARGET=name)."""

    name: str
    summary: str
    cc: str  # the C compiler
    tools: tuple[tuple[str, str], ...]  # (program, apt package) the build and the PIL run need
    run: tuple[str, ...]  # the QEMU command a program is appended to ((): runs natively)
    whole_loop: bool  # the PIL flies plant and controller on the target (no per-step link)
    arch: str = ""  # compiler flags of the processor
    processor: str = ""  # CMAKE_SYSTEM_PROCESSOR of a Linux target
    bare: bool = False  # no operating system: newlib, semihosting, cortex-m7/start.c
    libc: tuple[str, str] = ("", "")  # (a header of the cross C library, its apt package)

    @property
    def apt(self) -> str:
        return " ".join(sorted({package for _tool, package in self.tools}))

    @property
    def prefix(self) -> str:
        """The binutils prefix of the compiler (aarch64-linux-gnu-, ...; '' natively)."""
        return self.cc[:-3] if self.cc.endswith("gcc") else ""


M7_LINK = "--specs=rdimon.specs -nostartfiles"

TARGETS: dict[str, Target] = {t.name: t for t in (
    Target("native", "this machine", "cc", (("cc", "gcc"),), (), whole_loop=False),
    Target("aarch64", "64-bit ARM Linux (Cortex-A53/A72 class), qemu-user",
           "aarch64-linux-gnu-gcc", (("aarch64-linux-gnu-gcc", "gcc-aarch64-linux-gnu"),
                                     ("qemu-aarch64", "qemu-user")),
           ("qemu-aarch64", "-L", "/usr/aarch64-linux-gnu"), whole_loop=False,
           processor="aarch64",
           libc=("/usr/aarch64-linux-gnu/include/stdio.h", "libc6-dev-arm64-cross")),
    Target("armhf", "32-bit ARM Linux, hard float (Cortex-A7/A9 class), qemu-user",
           "arm-linux-gnueabihf-gcc", (("arm-linux-gnueabihf-gcc", "gcc-arm-linux-gnueabihf"),
                                       ("qemu-arm", "qemu-user")),
           ("qemu-arm", "-L", "/usr/arm-linux-gnueabihf"), whole_loop=False, processor="arm",
           libc=("/usr/arm-linux-gnueabihf/include/stdio.h", "libc6-dev-armhf-cross")),
    Target("cortex-m7", "bare Cortex-M7 with double-precision FPU (QEMU mps2-an500, semihosting)",
           "arm-none-eabi-gcc", (("arm-none-eabi-gcc", "gcc-arm-none-eabi"),
                                 ("arm-none-eabi-size", "binutils-arm-none-eabi"),
                                 ("qemu-system-arm", "qemu-system-arm")),
           ("qemu-system-arm", "-M", "mps2-an500", "-nographic", "-semihosting", "-kernel"),
           whole_loop=True, arch="-mcpu=cortex-m7 -mfpu=fpv5-d16 -mfloat-abi=hard -mthumb",
           bare=True),
)}
#: the targets the PIL runs on (not the machine itself)
CROSS: tuple[str, ...] = tuple(n for n in TARGETS if n != "native")


def target(name: str) -> Target:
    """The target called name, or an InputError naming the known ones."""
    try:
        return TARGETS[name]
    except KeyError:
        raise InputError(f"--target: unknown target {name!r} (known: {', '.join(TARGETS)})") from None


def check_tools(t: Target, extra: tuple[tuple[str, str], ...] = ()) -> None:
    """A ToolchainError naming the apt package of the first tool t needs that is not on PATH.
    newlib is a library, not a program: its C library is looked for through the compiler."""
    for tool, package in (*t.tools, *extra):
        if shutil.which(tool) is None:
            raise ToolchainError(f"{tool} not found: install it with `apt-get install {package}`")
    header, package = t.libc
    if header and not Path(header).exists():
        raise ToolchainError(f"{t.cc} has no C library ({header}): install it with "
                             f"`apt-get install {package}`")
    if t.bare and not _has_newlib(t.cc):
        raise ToolchainError(f"{t.cc} has no C library: install it with "
                             "`apt-get install libnewlib-arm-none-eabi`")


def _has_newlib(cc: str) -> bool:
    import subprocess

    found = subprocess.run([cc, "-print-file-name=libc.a"], capture_output=True, text=True)
    return found.returncode == 0 and found.stdout.strip() not in ("", "libc.a")
