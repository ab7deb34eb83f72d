"""`python -m ahv_codegen.campaign`: an alias of `ahv campaign`."""

import sys

from ..studies.campaign import main

sys.exit(main())
