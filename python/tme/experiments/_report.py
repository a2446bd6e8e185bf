"""What the experiments share for their output: CSV tables and matplotlib figures.

One CSV writer (full-precision floats, written atomically like the model files) and
one lazy import of matplotlib on the Agg backend (the optional ``plots`` extra).
"""

from __future__ import annotations

import csv
import io
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

from ..io import write_atomic


def write_rows_csv(
    rows: Iterable[dict[str, Any]], columns: Sequence[str], path: str | Path
) -> Path:
    """Write ``rows`` as CSV with the header ``columns``; floats with ``repr`` (full
    precision). The file is written whole or not at all."""
    buffer = io.StringIO(newline="")
    writer = csv.DictWriter(buffer, fieldnames=list(columns))
    writer.writeheader()
    for row in rows:
        writer.writerow(
            {k: repr(v) if isinstance(v, float) else v for k, v in row.items()}
        )
    return write_atomic(path, buffer.getvalue().encode())


def pyplot() -> Any:
    """matplotlib.pyplot on the Agg backend (lazy import of the ``plots`` extra)."""
    try:
        import matplotlib
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError(
            "the figures need matplotlib: pip install 'tme[plots]' "
            "(or pip install matplotlib)"
        ) from exc
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt
