"""The `ahv-<command>` console scripts (`ahv_codegen.cli.scripts:<command>`), each an alias of
`ahv <command>`.

A script's target module is imported before its function runs. The command modules import the
runtime at their top, so a script pointing into them would meet a Ctrl-C during those imports
without a handler (a traceback); this module is as light as the package's own `__init__`, so the
handlers are in place before the command's imports, as for `ahv`.
"""

from __future__ import annotations

import functools
from collections.abc import Callable

from . import COMMANDS, alias


def __getattr__(name: str) -> Callable[..., int]:
    """The function of `ahv-<name>`: alias(name, argv=None), for any command (PEP 562)."""
    if name in COMMANDS:
        return functools.partial(alias, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
