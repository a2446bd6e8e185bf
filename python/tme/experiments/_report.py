"""What the experiments share for their output: progress, CSV tables and figures.

One progress display (tqdm bars on stderr, silenced by ``quiet``), one CSV writer
(full-precision floats, written atomically like the model files) and one lazy import
of matplotlib on the Agg backend (the optional ``plots`` extra).
"""

from __future__ import annotations

import csv
import io
import sys
from collections.abc import Callable, Iterable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any, TypeVar

from ..files import write_atomic

T = TypeVar("T")


def iterate(items: Iterable[T], desc: str, quiet: bool = False) -> Iterable[T]:
    """``items`` behind a tqdm progress bar on stderr (``items`` itself when quiet).

    Examples
    --------
    >>> list(iterate(range(3), "steps", quiet=True))
    [0, 1, 2]
    """
    if quiet:
        return items
    from tqdm import tqdm

    return tqdm(items, desc=desc, file=sys.stderr, leave=False)


@contextmanager
def progress_lines(
    total: int, desc: str, quiet: bool = False
) -> Iterator[Callable[[str], None]]:
    """A ``progress(message)`` callback for a run of ``total`` steps.

    Each call prints ``message`` on stdout (above the bar) and advances a tqdm bar on
    stderr. When ``quiet``, the callback does nothing.

    Examples
    --------
    >>> with progress_lines(2, "fits", quiet=True) as progress:
    ...     progress("first fit done")
    """
    if quiet:
        yield lambda message: None
        return
    from tqdm import tqdm

    with tqdm(total=total, desc=desc, file=sys.stderr, leave=False) as bar:

        def report(message: str) -> None:
            bar.write(message, file=sys.stdout)
            bar.update()

        yield report


def markdown_table(header: Sequence[str], rows: Iterable[Sequence[Any]]) -> str:
    """A markdown table: the header, the separator and one line per row.

    Cells are written with ``str``; an empty cell is written as a single space.

    Examples
    --------
    >>> print(markdown_table(["method", "RMSE"], [["TME", 0.07], ["**all**", ""]]))
    | method | RMSE |
    | --- | --- |
    | TME | 0.07 |
    | **all** | |
    """

    def line(cells: Iterable[Any]) -> str:
        return "|" + "|".join(f" {c} " if str(c) else " " for c in cells) + "|"

    return "\n".join(
        [line(header), line("---" for _ in header), *(line(r) for r in rows)]
    )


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
