"""`python -m ahv_codegen.prebuild`: an alias of `ahv prebuild`."""

import sys

from ..cli.prebuild import main

sys.exit(main())
