"""`python -m ahv_codegen.cruise`: an alias of `ahv cruise`."""

import sys

from ..studies.cruise import main

sys.exit(main())
