"""`python -m ahv_codegen.pil`: see ahv_codegen.embedded.cli."""

import sys

from .embedded.cli import main_pil

if __name__ == "__main__":
    sys.exit(main_pil())
