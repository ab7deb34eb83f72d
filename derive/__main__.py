"""`python -m ahv_codegen.derive`: an alias of `ahv derive`."""

import sys

from ..cli import alias

sys.exit(alias("derive"))
