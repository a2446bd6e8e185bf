"""``python -m tme.cli``: the ``tme`` command line."""

import sys

from . import main

sys.exit(main())
