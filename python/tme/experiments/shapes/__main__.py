"""``python -m tme.experiments.shapes``: the same as ``tme reproduce shapes``."""

import sys

from ...cli import main

sys.exit(main(["reproduce", "shapes", *sys.argv[1:]]))
