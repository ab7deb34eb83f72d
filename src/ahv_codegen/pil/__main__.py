"""`python -m ahv_codegen.pil`: an alias of `ahv pil`."""

import sys

from ..cli import alias

sys.exit(alias("pil"))
