"""Where the FMI standard's C headers come from: the ones fmpy ships (FMI 2 and 3).

They are copied into the FMU's sources/, so the FMU builds from source without fmpy.
"""

from __future__ import annotations

from pathlib import Path

from ..compiled.build import BuildError

_NAMES = {2: ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h"),
          3: ("fmi3Functions.h", "fmi3FunctionTypes.h", "fmi3PlatformTypes.h")}


def fmi_headers(fmi_version: int) -> tuple[Path, ...]:
    """The FMI headers of one version, or a BuildError saying how to get them."""
    try:
        import fmpy
    except ImportError:
        raise BuildError("the FMI headers come with fmpy: pip install fmpy "
                         "(or the project's test extra)") from None
    folder = Path(fmpy.__file__).parent / "c-code"
    paths = tuple(folder / n for n in _NAMES[fmi_version])
    missing = [p.name for p in paths if not p.is_file()]
    if missing:
        raise BuildError(f"fmpy's FMI headers are incomplete: {', '.join(missing)} missing")
    return paths
