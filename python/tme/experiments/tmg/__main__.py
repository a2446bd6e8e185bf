"""``python -m tme.experiments.tmg``: the same as ``tme reproduce tmg``."""

import sys

from ...cli import main

sys.exit(main(["reproduce", "tmg", *sys.argv[1:]]))
