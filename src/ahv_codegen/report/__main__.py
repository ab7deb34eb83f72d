"""`python -m ahv_codegen.report`: an alias of `ahv report`."""

import sys

from ..cli import alias

sys.exit(alias("report"))
