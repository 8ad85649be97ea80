"""Entry point kept for ``python -m controller.hil``: the two-process HIL run lives in
``controller.bench.two_process``."""
import sys

from controller.bench.two_process import main

if __name__ == "__main__":
    sys.exit(main())
