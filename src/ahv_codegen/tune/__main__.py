"""`python -m ahv_codegen.tune`: an alias of `ahv tune`."""

import sys

from ..cli import alias

sys.exit(alias("tune"))
