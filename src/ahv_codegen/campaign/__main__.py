"""`python -m ahv_codegen.campaign`: an alias of `ahv campaign`."""

import sys

from ..cli import alias

sys.exit(alias("campaign"))
