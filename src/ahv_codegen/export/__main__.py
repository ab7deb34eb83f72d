"""`python -m ahv_codegen.export`: an alias of `ahv export`."""

import sys

from ..cli import alias

sys.exit(alias("export"))
