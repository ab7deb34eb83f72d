"""`python -m ahv_codegen`: an alias of `ahv sim` (the simulation, as it always was)."""

import sys

from .cli import alias

sys.exit(alias("sim"))
