"""`python -m ahv_codegen.margin`: an alias of `ahv margin`."""

import sys

from ..studies.margin import main

sys.exit(main())
