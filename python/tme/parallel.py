"""Independent fits run through joblib, so that the same code runs in one process,
on the local cores, or on a Dask cluster (docs/parallel.md).

Nothing here starts workers of its own: ``n_jobs=None`` runs sequentially unless
the caller has chosen a backend (``joblib.parallel_config(backend="dask")`` with a
``distributed.Client`` connected), as scikit-learn's ``n_jobs`` does. Every task
carries its own seed, drawn before any task runs, so the results do not depend on
how many workers there are or in which order they finish.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from contextlib import ExitStack, contextmanager
from typing import Any, TypeVar

from joblib import Parallel, delayed, effective_n_jobs, parallel_config

__all__ = ["batch_size", "iter_tasks", "map_tasks", "workers"]

T = TypeVar("T")


def map_tasks(
    function: Callable[..., T], tasks: Iterable[tuple[Any, ...]], n_jobs: int | None
) -> list[T]:
    """``[function(*task) for task in tasks]``, in order, through joblib.

    Parameters
    ----------
    function : callable
        A module-level function (workers import it by name).
    tasks : iterable of tuple
        The arguments of each call.
    n_jobs : int or None
        As scikit-learn's ``n_jobs``: None is one job unless a joblib backend
        context says otherwise, -1 all cores.

    Returns
    -------
    list
        The results, in the order of ``tasks``.

    Examples
    --------
    >>> map_tasks(pow, [(2, 3), (3, 2)], n_jobs=None)
    [8, 9]
    """
    return list(iter_tasks(function, tasks, n_jobs))


def iter_tasks(
    function: Callable[..., T], tasks: Iterable[tuple[Any, ...]], n_jobs: int | None
) -> Iterator[T]:
    """As :func:`map_tasks`, but yields each result, in order, as soon as it and
    those before it are done (for progress reports of long runs).

    Examples
    --------
    >>> list(iter_tasks(pow, [(2, 3), (3, 2)], n_jobs=None))
    [8, 9]
    """
    tasks = list(tasks)
    if len(tasks) < 2:  # nothing to share out: no backend start-up
        for t in tasks:
            yield function(*t)
        return
    parallel = Parallel(n_jobs=n_jobs, return_as="generator")
    yield from parallel(delayed(function)(*t) for t in tasks)


def batch_size(n_jobs: int | None) -> int:
    """How many tasks of a search that may stop early are dispatched together:
    the number of jobs joblib would run at once (1 when sequential).

    Examples
    --------
    >>> batch_size(None)
    1
    """
    return max(1, int(effective_n_jobs(n_jobs)))


@contextmanager
def workers(n_jobs: int | None = None, scheduler: str | None = None) -> Iterator[None]:
    """Within the block, every loop of independent fits runs on ``n_jobs`` local
    jobs, or on the Dask cluster whose scheduler listens at ``scheduler``.

    The cluster must already run (``dask scheduler`` and ``dask worker``, or a
    ``distributed.LocalCluster``): this connects a client to it and sets joblib's
    ``"dask"`` backend; it starts nothing. ``n_jobs`` is then the number of tasks
    in flight (default: every worker thread).

    Raises
    ------
    ImportError
        With ``scheduler`` when ``dask`` and ``distributed`` are not installed
        (``pip install 'tme[distributed]'``).
    ValueError
        When ``scheduler`` is not a host-and-port address (``tcp://HOST:PORT``).
    OSError
        When no scheduler answers at ``scheduler`` within 10 s.

    Examples
    --------
    >>> with workers(n_jobs=1):
    ...     map_tasks(pow, [(2, 2), (2, 3)], n_jobs=None)
    [4, 8]
    """
    with ExitStack() as stack:
        if scheduler is not None:
            try:
                from distributed import Client
            except ImportError as err:
                raise ImportError(
                    "a Dask scheduler needs the packages dask and distributed: "
                    "pip install 'tme[distributed]'"
                ) from err
            from distributed.comm import get_address_host_port

            try:  # an address Client cannot parse fails there with any error
                get_address_host_port(scheduler)
            except ValueError as err:
                raise ValueError(
                    f"{scheduler!r} is not a Dask scheduler address: {err}"
                ) from None
            try:
                stack.enter_context(Client(scheduler, timeout=10))
            except Exception as err:  # distributed raises many kinds of error
                raise OSError(
                    f"no Dask scheduler answered at {scheduler!r} within 10 s "
                    f"({type(err).__name__}: {err})"
                ) from None
            stack.enter_context(parallel_config(backend="dask", n_jobs=n_jobs or -1))
        elif n_jobs is not None:
            stack.enter_context(parallel_config(n_jobs=n_jobs))
        yield
