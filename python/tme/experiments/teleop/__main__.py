"""``python -m tme.experiments.teleop``: the same as ``tme teleop``."""

import sys

from ...cli import main

sys.exit(main(["teleop", *sys.argv[1:]]))
