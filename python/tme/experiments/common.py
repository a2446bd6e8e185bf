"""What the experiments share: RMSE, sample selection, grouped cross-validation,
warnings caught during fits, progress display, markdown tables, CSV and figures."""

from __future__ import annotations

import csv
import io
import sys
import warnings
from collections.abc import Callable, Iterable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any, TextIO, TypeVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..files import write_atomic

__all__ = [
    "Progress",
    "check_methods",
    "choose_by_cv",
    "evenly_spaced",
    "fit_gp",
    "iterate",
    "markdown_table",
    "method_inputs",
    "progress_lines",
    "pyplot",
    "recorded_warnings",
    "report_writer",
    "rmse",
    "save_figure",
    "write_rows_csv",
    "write_tables",
]

T = TypeVar("T")

#: A callback of the experiments, called with a one-line message after each step.
Progress = Callable[[str], None]


# ---------------------------------------------------------------------- settings


def check_methods(methods: Iterable[str], known: Sequence[str]) -> tuple[str, ...]:
    """``methods`` as a tuple, after checking they are distinct names of ``known``.

    Examples
    --------
    >>> check_methods(["RR"], ("TME", "RR"))
    ('RR',)
    >>> check_methods(("RR", "RR"), ("TME", "RR"))
    Traceback (most recent call last):
    ...
    ValueError: methods must be distinct names from ('TME', 'RR'); found ('RR', 'RR')
    """
    methods = tuple(methods)
    unknown = [m for m in methods if m not in known]
    if unknown or not methods or len(set(methods)) != len(methods):
        raise ValueError(
            f"methods must be distinct names from {known}; found {methods!r}"
        )
    return methods


# ----------------------------------------------------------------------- numbers


def rmse(a: ArrayLike, b: ArrayLike) -> float:
    """Root mean squared difference over every entry of ``a`` and ``b``.

    Examples
    --------
    >>> rmse([0.0, 3.0], [0.0, -1.0])
    2.8284271247461903
    """
    return float(np.sqrt(np.mean((np.asarray(a) - np.asarray(b)) ** 2)))


def method_inputs(method: str, frames: NDArray) -> NDArray:
    """Frames as ``method`` reads them: flattened for ridge regression (``"RR"``),
    as they are for the tensor methods.

    Examples
    --------
    >>> import numpy as np
    >>> method_inputs("RR", np.zeros((5, 8, 40))).shape
    (5, 320)
    """
    return frames.reshape(len(frames), -1) if method == "RR" else frames


def evenly_spaced(n: int, at_most: int | None) -> NDArray[np.intp]:
    """Indices of ``min(n, at_most)`` samples spread evenly over ``range(n)``.

    Examples
    --------
    >>> evenly_spaced(10, 4).tolist(), evenly_spaced(3, None).tolist()
    ([0, 3, 6, 9], [0, 1, 2])
    """
    if at_most is None or at_most >= n:
        return np.arange(n)
    return np.unique(np.linspace(0, n - 1, at_most).round().astype(np.intp))


def choose_by_cv(
    make: Callable[..., Any],
    grid: Sequence[dict[str, Any]],
    X: NDArray,
    Y: NDArray,
    *,
    groups: NDArray,
    folds: int,
    group_name: str,
    fit_params: dict[str, Any] | None = None,
) -> tuple[Any, dict[str, Any], str]:
    """The best candidate of ``grid`` by grouped K-fold CV, refitted on all data.

    Neighbouring samples of a recording are strongly correlated, so the folds are
    whole groups (:class:`sklearn.model_selection.GroupKFold`); the score is the
    negative RMSE. A grid of a single candidate is fitted directly, without CV.

    Parameters
    ----------
    make : callable
        ``make(**candidate)`` returns an unfitted estimator.
    grid : sequence of dict
        The candidates' parameters.
    X, Y : ndarray
        Training data.
    groups : ndarray of shape (n,)
        CV group of each sample.
    folds : int
        Number of folds.
    group_name : str
        What a group is (``"repetition"``), for the description.
    fit_params : dict, optional
        Passed to every ``fit``.

    Returns
    -------
    estimator, dict, str
        The refitted estimator, its parameters and how they were chosen.
    """
    fit_params = {} if fit_params is None else fit_params
    if len(grid) == 1:
        est = make(**grid[0]).fit(X, Y, **fit_params)
        return est, dict(grid[0]), "single candidate (no CV)"
    from sklearn.model_selection import GridSearchCV, GroupKFold

    search = GridSearchCV(
        make(),
        [{k: [v] for k, v in g.items()} for g in grid],
        scoring="neg_root_mean_squared_error",
        cv=GroupKFold(n_splits=folds),
        refit=True,
        error_score="raise",
    )
    search.fit(X, Y, groups=groups, **fit_params)
    return (
        search.best_estimator_,
        dict(search.best_params_),
        f"GroupKFold({folds}) by {group_name}, {len(grid)} candidates",
    )


def fit_gp(X: NDArray, Y: NDArray, max_train: int | None, seed: int) -> tuple[Any, int]:
    """A Gaussian process (scikit-learn) on at most ``max_train`` evenly spaced
    samples (exact GP is cubic in N): a constant times an RBF kernel plus white
    noise, length scale starting at sqrt(P), hyperparameters by the marginal
    likelihood, targets normalised.

    Returns
    -------
    estimator, int
        The fitted ``GaussianProcessRegressor`` and the number of samples used.
    """
    from sklearn.gaussian_process import GaussianProcessRegressor
    from sklearn.gaussian_process.kernels import RBF, WhiteKernel
    from sklearn.gaussian_process.kernels import ConstantKernel as C

    rows = evenly_spaced(len(X), max_train)
    p = X.shape[1]
    kernel = C(1.0, (1e-3, 1e3)) * RBF(
        np.sqrt(p), (1e-2 * np.sqrt(p), 1e2 * np.sqrt(p))
    ) + WhiteKernel(1e-2, (1e-6, 1e1))
    gp = GaussianProcessRegressor(
        kernel=kernel, normalize_y=True, random_state=seed
    ).fit(X[rows], Y[rows])
    return gp, len(rows)


@contextmanager
def recorded_warnings() -> Iterator[list[str]]:
    """Record the warnings raised inside the block instead of raising or showing them.

    Yields a list that, once the block is left, holds the sorted names of the
    warning categories raised (each once).

    Examples
    --------
    >>> import warnings
    >>> with recorded_warnings() as caught:
    ...     warnings.warn("slow", RuntimeWarning)
    >>> caught
    ['RuntimeWarning']
    """
    names: list[str] = []
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        yield names
    names.extend(sorted({w.category.__name__ for w in record}))


# ---------------------------------------------------------------------- progress


def _tqdm() -> Any:
    """tqdm's progress bar class, or None when tqdm (an optional extra) is missing."""
    try:
        from tqdm import tqdm
    except ImportError:
        return None
    return tqdm


class _PlainBar:
    """The stand-in for a tqdm bar without tqdm: a line on stderr per tenth done."""

    def __init__(self, total: int | None, desc: str) -> None:
        self.total = total
        self.desc = desc
        self.done = 0
        self.tenths_shown = 0

    def update(self) -> None:
        self.done += 1
        if not self.total:
            print(f"{self.desc}: {self.done}", file=sys.stderr, flush=True)
            return
        tenth = 10 * self.done // self.total
        if tenth != self.tenths_shown:
            self.tenths_shown = tenth
            print(f"{self.desc}: {self.done}/{self.total}", file=sys.stderr, flush=True)


def iterate(items: Iterable[T], desc: str, quiet: bool = False) -> Iterable[T]:
    """``items`` behind a progress bar on stderr (``items`` itself when quiet).

    The bar is tqdm's; without tqdm, a plain line on stderr every tenth of the way.

    Examples
    --------
    >>> list(iterate(range(3), "steps", quiet=True))
    [0, 1, 2]
    """
    if quiet:
        return items
    tqdm = _tqdm()
    if tqdm is not None:
        return tqdm(items, desc=desc, file=sys.stderr, leave=False)
    return _plain_iterate(items, desc)


def _plain_iterate(items: Iterable[T], desc: str) -> Iterator[T]:
    total = len(items) if isinstance(items, Sequence) else None
    bar = _PlainBar(total, desc)
    for item in items:
        yield item
        bar.update()


@contextmanager
def progress_lines(total: int, desc: str, quiet: bool = False) -> Iterator[Progress]:
    """A ``progress(message)`` callback for a run of ``total`` steps.

    Each call prints ``message`` on stdout (above the bar) and advances a progress
    bar on stderr (tqdm's, or plain lines without tqdm). When ``quiet``, the
    callback does nothing.

    Examples
    --------
    >>> with progress_lines(2, "fits", quiet=True) as progress:
    ...     progress("first fit done")
    """
    if quiet:
        yield lambda message: None
        return
    tqdm = _tqdm()
    if tqdm is None:
        plain = _PlainBar(total, desc)

        def report_plain(message: str) -> None:
            print(message, flush=True)
            plain.update()

        yield report_plain
        return
    with tqdm(total=total, desc=desc, file=sys.stderr, leave=False) as bar:

        def report(message: str) -> None:
            bar.write(message, file=sys.stdout)
            bar.update()

        yield report


def report_writer(quiet: bool, stream: TextIO | None = None) -> Callable[..., None]:
    """A ``print``-like function for a report: to ``stream`` (default: stdout), or
    nothing at all when ``quiet``.

    Examples
    --------
    >>> write = report_writer(quiet=False)
    >>> write("RMSE", 0.5)
    RMSE 0.5
    >>> report_writer(quiet=True)("not shown")
    """
    if quiet:
        return lambda *args: None
    return lambda *args: print(*args, file=stream or sys.stdout, flush=True)


# ------------------------------------------------------------------ tables, files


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


def write_tables(
    write: Callable[..., None],
    description: str,
    tables: Iterable[tuple[str, str]],
) -> None:
    """Write a report with ``write`` (a ``print``-like function): ``description``,
    then for each ``(title, table)`` a blank line, the title (unless empty) and the
    table.

    Parameters
    ----------
    write : callable
        Called with the text of one line (or with nothing, for a blank line).
    description : str
        The first lines of the report.
    tables : iterable of (str, str)
        Titles and tables (markdown, as :func:`markdown_table` writes them).

    Examples
    --------
    >>> write_tables(print, "Run of 2 fits.", [("Table I", "| a |"), ("", "| b |")])
    Run of 2 fits.
    <BLANKLINE>
    Table I
    | a |
    <BLANKLINE>
    | b |
    """
    write(description)
    for title, table in tables:
        write()
        if title:
            write(title)
        write(table)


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
            "the figures need matplotlib: pip install 'tme[experiments]' "
            "(or pip install matplotlib)"
        ) from exc
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig: Any, path: str | Path, dpi: int) -> Path:
    """Save the matplotlib figure ``fig`` to ``path`` at ``dpi``, close it, and
    return the path."""
    path = Path(path)
    # Rendered in memory, then written atomically: an interrupted run leaves the old
    # figure or none, never a truncated one.
    buffer = io.BytesIO()
    fig.savefig(buffer, dpi=dpi, format=path.suffix.lstrip(".") or "png")
    pyplot().close(fig)
    return write_atomic(path, buffer.getvalue())
