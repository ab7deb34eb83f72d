"""`python -m ahv_codegen` is the simulation CLI (`python -m ahv_codegen.sim`)."""

import sys

from .cli.sim import main

sys.exit(main())
