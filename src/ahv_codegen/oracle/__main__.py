"""`python -m ahv_codegen.oracle`: an alias of `ahv oracle`."""

import sys

from ..cli import alias

sys.exit(alias("oracle"))
