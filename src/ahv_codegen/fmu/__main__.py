"""`python -m ahv_codegen.fmu`: see cli.py."""

from ..cli.fmu import main

raise SystemExit(main())
