"""`python -m ahv_codegen.cruise`: an alias of `ahv cruise`."""

import sys

from ..cli import alias

sys.exit(alias("cruise"))
