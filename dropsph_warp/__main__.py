"""``python -m dropsph_warp ...``: the same as the ``dropsph`` command."""

import sys

from dropsph_warp.cli import main

if __name__ == "__main__":
    sys.exit(main())
