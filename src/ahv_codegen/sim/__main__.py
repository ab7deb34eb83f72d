"""`python -m ahv_codegen.sim`: an alias of `ahv sim`."""

import sys

from ..cli.sim import main

sys.exit(main())
