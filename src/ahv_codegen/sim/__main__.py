"""`python -m ahv_codegen.sim`: an alias of `ahv sim`."""

import sys

from ..cli import alias

sys.exit(alias("sim"))
