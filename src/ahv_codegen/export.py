"""`python -m ahv_codegen.export`: see ahv_codegen.embedded.cli."""

import sys

from .embedded.cli import main_export

if __name__ == "__main__":
    sys.exit(main_export())
