"""`python -m ahv_codegen.fmu`: see cli.py."""

from .cli import main

raise SystemExit(main())
