"""`python -m ahv_codegen.margin`: an alias of `ahv margin`."""

import sys

from ..cli import alias

sys.exit(alias("margin"))
