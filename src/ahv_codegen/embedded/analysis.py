"""Static analysis of an export folder: cppcheck (warning, style, portability) and clang-tidy
(clang-analyzer-*, cert-*) on the controller and the project's own files, and cppcheck's MISRA
C:2012 addon on the project's own files, each finding either fixed in templates/ or justified
below (docs/embedded.md, "Static analysis", lists them).

The controller's C is CasADi's printing (templates/c_source.c.j2 adds only a comment): its MISRA
findings are counted in the docs, not justified one by one.
"""

from __future__ import annotations

import re
import subprocess
from dataclasses import dataclass
from pathlib import Path

from ..core.errors import ToolchainError

CPPCHECK = ("cppcheck", "-q", "--std=c99", "--max-configs=1", "-I.", "-Ipil")
#: cppcheck 2.10 reads a negated hexadecimal float literal wrongly and calls
#: !(x >= -0x1.92...p-1 && x <= 0x1.92...p-1) always false (the own sin and cos' range test)
SUPPRESSED = ("--suppress=incorrectLogicOperator:*_own_math.h",)
TIDY_CHECKS = "-*,clang-analyzer-*,cert-*"

#: MISRA C:2012 rules the project's own files break on purpose, and why (per file kind)
JUSTIFIED: dict[tuple[str, str], str] = {
    ("interface", "2.5"): "the layout offsets (AHV_CS_, AHV_CP_, AHV_PARAM_) and work-array sizes "
                          "are the caller's interface: a controller uses only some",
    ("own_math", "10.3"): "fast_math.c.j2 (shared, byte for byte, with the closed loop): the "
                          "integer k of exp's range reduction is held in a double on purpose",
    ("own_math", "10.4"): "fast_math.c.j2: the exponent bits (uint64_t) plus the bias 1023, and "
                          "double constants with an integer literal",
    ("own_math", "12.1"): "fast_math.c.j2: Horner steps p = p * z + c, precedence as in C",
    ("own_math", "12.3"): "fast_math.c.j2: one declaration of several locals (no comma operator "
                          "at run time)",
    ("own_math", "17.7"): "fast_math.c.j2: memcpy's returned pointer (the type pun of C99)",
    ("own_math", "21.1"): "the wrappers' #define exp/sin/cos: after <math.h> has been read, so "
                          "libm's declarations keep their names and only the wrapped file's "
                          "calls go to the own functions; a text rewrite of CasADi's C would "
                          "be a second copy of the controller",
    ("harness", "2.2"): "PIL/demo harness, not flight code: a dead store the checker sees in a "
                        "loop over a work array of size SZ_W + 1",
    ("harness", "5.9"): "harness: the same static helper (fnv) in two programs",
    ("harness", "8.4"): "cortex-m7/start.c: the vector table has external linkage for the linker",
    ("harness", "8.6"): "harness: main defined without a prior declaration",
    ("harness", "8.9"): "harness: file-scope statics (controller state, work arrays) so nothing "
                        "is on the stack and the caller's layout is visible",
    ("harness", "8.11"): "cortex-m7/start.c: extern arrays of unknown size are the linker's "
                         "section addresses",
    ("harness", "9.3"): "harness: a partly initialised array ({0.0}) is the C idiom for zeros",
    ("harness", "10.3"): "harness: a bool expression stored in an int (failed |= ... < 0)",
    ("harness", "10.4"): "harness: size_t against an int count, double against an integer literal",
    ("harness", "11.4"): "cortex-m7/start.c: addresses of the linker's sections and of the CPACR "
                         "register are integers by nature",
    ("harness", "12.1"): "harness: arithmetic precedence as in C",
    ("harness", "12.3"): "harness: one declaration of several locals",
    ("harness", "14.4"): "harness: a CasADi function's int status tested as a condition",
    ("harness", "15.5"): "harness: an early return on error",
    ("harness", "15.6"): "harness: one-statement loop bodies without braces",
    ("harness", "17.7"): "harness: memcpy's returned pointer",
    ("harness", "21.6"): "harness: the PIL and the demo talk through stdio (the controller does not)",
    ("harness", "21.8"): "cortex-m7/start.c: exit() hands the status to semihosting",
}


@dataclass(frozen=True)
class Finding:
    file: str
    line: int
    check: str  # cppcheck id, clang-tidy check or misra-c2012-R.N

    @property
    def rule(self) -> str:
        return self.check.removeprefix("misra-c2012-")


def kind(file: str, prefix: str) -> str:
    """Which part of the export a file is: CasADi's printing (the controller's and, for the PIL,
    the plant's C), the interface headers, the closed loop's own math, or the PIL/demo harness."""
    name, controller = Path(file).name, f"{prefix}_controller"
    if name in (f"{controller}.c", f"{prefix}_model.c"):
        return "casadi"
    if name.endswith(("_own_math.h", "_own_math.c")):
        return "own_math"
    if name in (f"{controller}.h", f"{prefix}_model.h", f"{prefix}_ctrl_params.h",
                f"{prefix}_ctrl_params.c"):
        return "interface"
    return "harness"


def _run(command: list[str], folder: Path) -> str:
    try:
        done = subprocess.run(command, cwd=folder, capture_output=True, text=True)
    except FileNotFoundError:
        raise ToolchainError(f"{command[0]} not found: install it with `apt-get install "
                             f"{command[0]}`") from None
    return done.stdout + done.stderr


def cppcheck(folder: Path, files: list[str], *extra: str) -> list[Finding]:
    text = _run([*CPPCHECK, *SUPPRESSED, *extra, *files], folder)
    return [Finding(m[1], int(m[2]), m[3]) for m in
            re.finditer(r"^([^\s:]+):(\d+):\d+: (?:error|warning|style|portability|performance): "
                        r".*\[([\w.-]+)\]$", text, re.M)]


def clang_tidy(folder: Path, files: list[str]) -> list[Finding]:
    text = _run(["clang-tidy", f"-checks={TIDY_CHECKS}", *files, "--", "-std=c99", "-I.",
                 "-Ipil"], folder)
    return [Finding(m[1], int(m[2]), m[3]) for m in
            re.finditer(r"^(\S+?):(\d+):\d+: (?:warning|error): .*\[([\w.,-]+)\]$", text, re.M)]


def unjustified(findings: list[Finding], prefix: str) -> list[Finding]:
    """MISRA findings in the project's own files that JUSTIFIED does not cover."""
    return [f for f in findings if kind(f.file, prefix) != "casadi"
            and (kind(f.file, prefix), f.rule) not in JUSTIFIED]
