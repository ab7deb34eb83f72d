"""`python -m ahv_codegen.prebuild`: an alias of `ahv prebuild`."""

import sys

from ..cli import alias

sys.exit(alias("prebuild"))
