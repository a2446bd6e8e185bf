#!/usr/bin/env python
"""Import times: the inference-only runtime against the package with its estimators.

Each statement runs in a fresh interpreter ``--repeat`` times (default 7); the time
is ``time.perf_counter`` around the statement inside that interpreter, so the
interpreter's own start-up is not counted. Prints best and median in seconds and
each one's ratio to ``import numpy``. Target (issue 14): ``import tme.runtime``
under 0.3 s on the 2-vCPU development machine.

Usage::

    python benches/python/bench_import.py [--repeat N]
"""

from __future__ import annotations

import argparse
import platform
import statistics
import subprocess
import sys

STATEMENTS = {
    "import numpy": "import numpy",
    "import tme.runtime": "import tme.runtime",
    "import tme": "import tme",
    "from tme import TensorMixtureOfExperts": "from tme import TensorMixtureOfExperts",
}


def seconds(statement: str) -> float:
    """Seconds ``statement`` takes in a fresh interpreter."""
    code = (
        "import time\nt0 = time.perf_counter()\n"
        f"{statement}\nprint(time.perf_counter() - t0)"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    )
    return float(out.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument("--repeat", type=int, default=7)
    args = parser.parse_args()
    print(
        f"machine: {platform.processor() or platform.machine()}, Python "
        f"{platform.python_version()}, {args.repeat} fresh interpreters each"
    )
    print("| statement | best s | median s | median / import numpy |")
    print("| --- | --- | --- | --- |")
    base = None
    for name, statement in STATEMENTS.items():
        times = [seconds(statement) for _ in range(args.repeat)]
        med = statistics.median(times)
        base = base or med
        print(f"| `{name}` | {min(times):.3f} | {med:.3f} | {med / base:.1f} |")


if __name__ == "__main__":
    main()
