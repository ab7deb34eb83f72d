"""`python -m ahv_codegen.bench`: an alias of `ahv bench`."""

import sys

from ..studies.bench import main

sys.exit(main())
