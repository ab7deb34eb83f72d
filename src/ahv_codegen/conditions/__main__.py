"""`python -m ahv_codegen.conditions`: an alias of `ahv conditions`."""

import sys

from ..cli import alias

sys.exit(alias("conditions"))
