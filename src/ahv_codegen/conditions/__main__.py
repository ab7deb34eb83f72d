"""`python -m ahv_codegen.conditions`: an alias of `ahv conditions`."""

import sys

from ..studies.conditions import main

sys.exit(main())
