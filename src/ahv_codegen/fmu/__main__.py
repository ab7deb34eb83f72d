"""`python -m ahv_codegen.fmu`: an alias of `ahv fmu`."""

import sys

from ..cli import alias

sys.exit(alias("fmu"))
