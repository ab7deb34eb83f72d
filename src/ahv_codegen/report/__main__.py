"""`python -m ahv_codegen.report`: an alias of `ahv report`."""

import sys

from .writer import main

sys.exit(main())
