"""`python -m ahv_codegen.bench`: an alias of `ahv bench`."""

import sys

from ..cli import alias

sys.exit(alias("bench"))
