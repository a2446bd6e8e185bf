"""Choices made on held-out samples: which start to keep, which ranks, how many
experts (docs/equations.md, "Selection").

A fit that chooses anything splits off ``validation_fraction`` of the training
samples, fits the candidates on the rest, scores each on the held-out samples (starts
and numbers of experts by the mean log-likelihood, ranks by the mean squared error
of the prediction, which an over-fitted covariance does not swamp), keeps the
smallest candidate within one standard error of the best
(the standard error of the best one's per-sample scores), and refits the choice on
all the training samples, warm-started from its held-out fit, as scikit-learn's
``*CV`` estimators refit the best candidate.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager
from contextvars import ContextVar
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .candidates import (
    Candidate,
    EMSettings,
    FitData,
    Scores,
    fitted_start,
    one_standard_error_choice,
    refined_cut,
    split_start,
    start_kind,
    truncated,
)
from .em import EMState
from .parallel import batch_size, map_tasks

__all__ = [
    "Candidate",
    "FitData",
    "Selector",
    "fit_with_choices",
    "held_out_split",
    "one_standard_error_choice",
    "reporting",
    "truncated",
]

#: Numbers of experts that fail in a row to beat the best by one standard error
#: before the search over the number of experts stops.
_EXPERT_PATIENCE = 2


#: Who hears of each candidate as it is scored (see :func:`reporting`).
_LISTENER: ContextVar[Callable[[Candidate], None] | None] = ContextVar(
    "tme_candidate_listener", default=None
)


@contextmanager
def reporting(listener: Callable[[Candidate], None]) -> Iterator[None]:
    """Within the block, every fit that chooses on held-out samples calls
    ``listener(candidate)`` after scoring each candidate (the command line's
    progress bar listens so).

    Examples
    --------
    >>> seen = []
    >>> with reporting(seen.append):
    ...     pass
    >>> seen
    []
    """
    token = _LISTENER.set(listener)
    try:
        yield
    finally:
        _LISTENER.reset(token)


@dataclass
class Selector:
    """The candidates of one held-out choice: how each is fitted, and the table
    of what was tried.

    Every candidate is a task of :mod:`tme.candidates`, run through
    :func:`tme.parallel.map_tasks` with ``n_jobs``; each start's seed is drawn
    from ``rs`` before its batch runs, in the order a sequential run draws them.
    """

    data: FitData
    train: NDArray
    valid: NDArray
    init: str
    labels: NDArray | None
    n_init: int
    em: EMSettings
    rs: np.random.RandomState
    progress: Callable[[Candidate], None] | None = None
    n_jobs: int | None = None
    table: list[Candidate] = field(default_factory=list)
    #: Per-sample scores (negated squared errors) of the fit the rank search cuts.
    reference: NDArray | None = None

    @property
    def split(self) -> tuple[NDArray, NDArray]:
        return self.train, self.valid

    @property
    def starts(self) -> int:
        """Starts per candidate: one from labels, else ``n_init``."""
        return 1 if self.init == "labels" else self.n_init

    def _seeds(self, n: int) -> list[int]:
        return [int(v) for v in self.rs.randint(2**31 - 1, size=n)]

    def _start_tasks(
        self,
        rows: NDArray | slice,
        ranks: tuple[int, list[int]],
        seeds: list[int],
        score_one: bool,
    ) -> list[tuple[Any, ...]]:
        """One task per seed, a start of a candidate; scored when there are
        several starts, or with ``score_one``."""
        labels = None if self.labels is None else self.labels[rows]
        tasks = []
        for start, seed in enumerate(seeds):
            kind = start_kind(self.init, len(self.data.shape), start)
            scoring = None
            if score_one or len(seeds) > 1:
                scoring = (self.split, f"start {start + 1} ({kind})")
            tasks.append((self.data, rows, ranks, kind, labels, seed, self.em, scoring))
        return tasks

    def _best_start(
        self, results: list[tuple[EMState, Scores | None]]
    ) -> tuple[EMState, Scores | None]:
        """The one start, or the best by held-out log-likelihood (each a row of
        the table)."""
        if len(results) == 1:
            return results[0]
        rows = [self._add(s.row) for _, s in results if s is not None]
        means = [float(np.mean(s.log_likelihoods)) for _, s in results if s is not None]
        best = int(np.argmax(means))
        self._mark(rows[best])
        for i, (state, _) in enumerate(results):
            state.init_used = f"{state.init_used} (start {i + 1} of {len(results)})"
        return results[best]

    def fit_starts(
        self, rows: NDArray | slice, gate_rank: int, ranks: list[int]
    ) -> EMState:
        """The best of the starts on ``rows``: by held-out log-likelihood (each
        start a row of the table) when there are several."""
        tasks = self._start_tasks(
            rows, (gate_rank, ranks), self._seeds(self.starts), False
        )
        return self._best_start(map_tasks(fitted_start, tasks, self.n_jobs))[0]

    def fit_largest(self, gate_rank: int, ranks: list[int]) -> EMState:
        """The fit at the largest ranks that the rank search cuts: its starts
        (rows when several) and its own row, "largest ranks"."""
        tasks = self._start_tasks(
            self.train, (gate_rank, ranks), self._seeds(self.starts), True
        )
        state, s = self._best_start(map_tasks(fitted_start, tasks, self.n_jobs))
        assert s is not None  # scored: score_one
        self._add(replace(s.row, step="largest ranks"))
        self.reference = -s.errors
        return state

    def _add(self, row: Candidate) -> int:
        """Append ``row`` to the table, tell the listener; its index."""
        self.table.append(row)
        if self.progress is not None:
            self.progress(row)
        return len(self.table) - 1

    def _mark(self, row: int) -> None:
        self.table[row] = replace(self.table[row], chosen=True)

    def _choose_cut(
        self, step: str, cuts: list[tuple[EMState, tuple[int, list[int]]]]
    ) -> int:
        """Refine and score the truncated fits ``cuts`` (state, ranks), add their
        rows, and mark and return the 1-SE choice by held-out squared error."""
        tasks = [(self.data, self.split, step, cut, r) for cut, r in cuts]
        results = map_tasks(refined_cut, tasks, self.n_jobs)
        rows = [self._add(s.row) for _, s in results]
        # each cut is measured against the fit at the largest ranks, so that
        # the cuts of the gate and of every expert lose one standard error in all
        i = one_standard_error_choice(
            [-s.errors for _, s in results], reference=self.reference
        )
        self._mark(rows[i])
        cuts[i] = (results[i][0], cuts[i][1])
        return i

    def choose_ranks(
        self, state: EMState, gate_auto: bool, expert_auto: bool, max_rank: int
    ) -> tuple[EMState, int, list[int]]:
        """Ranks by truncating a fit at the largest ranks: the gate first, then each
        expert in turn, every candidate refined for a few iterations and scored."""
        k = len(state.expert_factors)
        gate_rank = state.gate_factors[0].shape[1]
        ranks = [f[0].shape[1] for f in state.expert_factors]
        top = range(1, max_rank + 1)
        if gate_auto:
            cuts = [(truncated(state, gate_rank=r), (r, ranks)) for r in top]
            i = self._choose_cut("gate rank", cuts)
            state, gate_rank = cuts[i][0], i + 1
        if expert_auto:
            for e in range(k):
                trials = [[*ranks[:e], r, *ranks[e + 1 :]] for r in top]
                cuts = [
                    (truncated(state, expert=(e, r)), (gate_rank, t))
                    for r, t in zip(top, trials, strict=True)
                ]
                i = self._choose_cut(f"expert {e} rank", cuts)
                state, ranks = cuts[i][0], trials[i]
        return state, gate_rank, ranks

    def choose_experts(
        self, max_experts: int, gate_rank: int, rank_of: Callable[[int], list[int]]
    ) -> EMState:
        """The number of experts: 1, 2, ... fitted on the training part and scored,
        until ``_EXPERT_PATIENCE`` in a row fail to beat the best by one standard
        error (or ``max_experts``). From 3 experts on, one more start grows the
        best fit of one expert fewer by splitting its worst expert
        (:func:`tme.candidates.split_start`; at 2, splitting the one expert is
        the ordinary start).

        The seeds of every number's starts are drawn first; with several jobs, as
        many numbers as jobs are fitted at once and those past the stop dropped
        (the split starts, which need the number before, one at a time), so the
        table and the choice are those of a sequential run."""
        starts = self.starts
        seeds = self._seeds(max_experts * starts)
        # drawn only where a split can happen, so that other fits keep their seeds
        grows = max_experts >= 3 and self.init != "labels"
        split_seeds = self._seeds(max_experts) if grows else []
        tasks = [
            self._start_tasks(
                self.train,
                (gate_rank, rank_of(k)),
                seeds[(k - 1) * starts : k * starts],
                True,
            )
            for k in range(1, max_experts + 1)
        ]
        rows, scores, states = [], [], []
        best_mean, misses = -np.inf, 0
        batch = batch_size(self.n_jobs)
        for first in range(0, max_experts, batch):
            group = tasks[first : first + batch]
            done = map_tasks(fitted_start, [t for g in group for t in g], self.n_jobs)
            for at in range(0, len(done), starts):
                k = first + at // starts + 1
                results = done[at : at + starts]
                if grows and k >= 3:
                    split = (self.split, f"start {starts + 1} (split)")
                    ranks = (gate_rank, rank_of(k))
                    results = [
                        *results,
                        split_start(
                            self.data,
                            self.train,
                            ranks,
                            states[-1],
                            start_kind(self.init, len(self.data.shape), 0),
                            split_seeds[k - 1],
                            self.em,
                            split,
                        ),
                    ]
                state, s = self._best_start(results)
                assert s is not None  # every start of this search is scored
                rows.append(self._add(replace(s.row, step="experts")))
                scores.append(s.log_likelihoods)
                states.append(state)
                mean, se = s.row.held_out, s.row.held_out_se
                misses = 0 if mean > best_mean + se else misses + 1
                best_mean = max(best_mean, mean)
                if misses >= _EXPERT_PATIENCE:
                    break
            if misses >= _EXPERT_PATIENCE:
                break
        i = one_standard_error_choice(scores)
        self._mark(rows[i])
        return states[i]


def fit_with_choices(
    data: FitData,
    p: Any,
    init: str,
    labels: NDArray | None,
    rs: np.random.RandomState,
    verbose: int,
    progress: Callable[[Candidate], None] | None = None,
    groups: NDArray | None = None,
    n_jobs: int | None = None,
) -> tuple[EMState, list[Candidate]]:
    """The EM fit of :meth:`TensorMixtureOfExperts.fit` for checked parameters
    ``p`` (a ``MixtureParams``): one run when nothing is to be chosen, else the
    held-out choices of the module docstring and a refit on all samples.
    ``groups`` (group index per sample, or None) makes the held-out part whole
    groups (see :func:`held_out_split`); ``n_jobs`` runs the candidates through
    joblib (:mod:`tme.parallel`).

    Returns the final state and the table of candidates (empty when nothing was
    chosen)."""
    n = data.Y.shape[0]
    auto_k, auto_gate = p.n_experts is None, p.gate_rank is None
    auto_experts = p.expert_ranks is None
    several_starts = p.n_init > 1 and init != "labels"
    everything = np.arange(n)
    em = EMSettings(p.max_iter, p.tol, verbose)
    if not (auto_k or auto_gate or auto_experts or several_starts):
        sel = Selector(data, everything, everything[:0], init, labels, 1, em, rs)
        return sel.fit_starts(slice(None), p.gate_rank, p.expert_ranks), []
    k_top = p.max_experts if auto_k else p.n_experts
    train, valid = held_out_split(
        n,
        p.validation_fraction,
        groups,
        rs,
        max(2, k_top),
        f"choosing {_what(auto_k, auto_gate, auto_experts)} on held-out samples",
    )
    progress = progress or _LISTENER.get()
    sel = Selector(data, train, valid, init, labels, p.n_init, em, rs, progress, n_jobs)
    gate_rank = p.max_rank if auto_gate else p.gate_rank

    def ranks_of(k: int, top: int) -> list[int]:
        return [top] * k if auto_experts else _ranks_for(p.expert_ranks, k)

    if auto_k:
        # the number of regimes shows at the lowest ranks; ranks come after
        state = sel.choose_experts(
            p.max_experts, 1 if auto_gate else p.gate_rank, lambda k: ranks_of(k, 1)
        )
        k = len(state.expert_factors)
    else:
        k = p.n_experts
    if auto_gate or auto_experts:
        state = sel.fit_largest(gate_rank, ranks_of(k, p.max_rank))
        state, gate_rank, ranks = sel.choose_ranks(
            state, auto_gate, auto_experts, p.max_rank
        )
    elif not auto_k:
        ranks = ranks_of(k, 1)
        state = sel.fit_starts(sel.train, gate_rank, ranks)
    else:
        ranks = ranks_of(k, 1)
        gate_rank = 1 if auto_gate else p.gate_rank
    used = state.init_used
    if init == "labels" and (auto_gate or auto_experts):
        # the labels start the chosen ranks afresh: the chain of cuts that found
        # them can leave EM in a poorer basin than the labels do
        seed = int(rs.randint(2**31 - 1))
        state = fitted_start(
            data, slice(None), (gate_rank, ranks), init, labels, seed, em
        )[0]
        state.init_used = "labels, ranks chosen on held-out samples, refitted on all"
        return state, sel.table
    # refit the choice on all the samples, from where its held-out fit ended
    problem = data.problem(slice(None), gate_rank, ranks)
    problem.forward(state)
    state.history, state.converged, state.collapsed = [], False, set()
    problem.run_em(state, p.max_iter, p.tol, verbose)
    state.init_used = f"{used}, chosen on held-out samples, refitted on all"
    return state, sel.table


def held_out_split(
    n: int,
    fraction: float,
    groups: NDArray | None,
    rs: np.random.RandomState,
    min_fitted: int,
    what: str,
) -> tuple[NDArray, NDArray]:
    """The (fitted, held-out) rows of a held-out choice, each sorted.

    Without ``groups``, ``round(fraction * n)`` random samples are held out. With
    ``groups`` (a group index per sample, e.g. the repetition of a recording),
    whole groups are held out, as near that count (and at least 2 samples) as
    whole groups allow: taken in random order, each one that does not overshoot,
    then the smallest group left if that comes nearer (:func:`_whole_groups`).
    Neighbouring samples of a recording are nearly copies of each other, and a
    random split would score a candidate on samples it was, in effect, fitted on.

    Raises
    ------
    ValueError
        When the split leaves fewer than 2 held-out or ``min_fitted`` fitted
        samples, or groups are given and there is only one.

    Examples
    --------
    >>> rs = np.random.RandomState(0)
    >>> fit, held = held_out_split(6, 0.3, np.array([0, 0, 1, 1, 2, 2]), rs, 2, "x")
    >>> len(held), len(set(np.array([0, 0, 1, 1, 2, 2])[held]))
    (2, 1)
    """
    n_valid = round(fraction * n)
    if groups is None:
        order = rs.permutation(n)
        valid, train = order[:n_valid], order[n_valid:]
    else:
        n_groups = int(groups.max()) + 1
        if n_groups < 2:
            raise ValueError(
                f"{what} with groups needs at least 2 groups (one is held out); found 1"
            )
        sizes = np.bincount(groups, minlength=n_groups)
        chosen = _whole_groups(sizes, rs.permutation(n_groups), max(n_valid, 2))
        held = np.isin(groups, chosen)
        valid, train = np.flatnonzero(held), np.flatnonzero(~held)
    if len(valid) < 2 or len(train) < min_fitted:
        how = "" if groups is None else " (whole groups)"
        raise ValueError(
            f"{what} needs at least 2 held-out and {min_fitted} fitted samples; "
            f"validation_fraction={fraction} of n_samples={n} gives "
            f"{len(valid)} held out{how} and {len(train)} fitted"
        )
    return np.sort(train), np.sort(valid)


def _whole_groups(sizes: NDArray, order: NDArray, target: int) -> list[int]:
    """Groups to hold out: in ``order``, each that keeps the held-out count within
    ``target``, until it is reached; when it is not, the smallest group left is
    added if that brings the count nearer to ``target``, or if fewer than 2 are held
    out (so one large group is not held out where small ones do, nor a lone sample
    where two are needed)."""
    chosen, held = [], 0
    for g in order:
        if held + sizes[g] <= target:
            chosen.append(int(g))
            held += int(sizes[g])
            if held == target:
                return chosen
    rest = [int(g) for g in order if int(g) not in chosen]
    if rest:
        g = min(rest, key=lambda r: sizes[r])
        if held < 2 or held + sizes[g] - target < target - held:
            chosen.append(g)
    return chosen


def _ranks_for(ranks: list[int], k: int) -> list[int]:
    return ranks if len(ranks) == k else [ranks[0]] * k


def _what(auto_k: bool, auto_gate: bool, auto_experts: bool) -> str:
    parts = [
        name
        for name, on in (
            ("the number of experts", auto_k),
            ("the gate rank", auto_gate),
            ("the expert ranks", auto_experts),
        )
        if on
    ]
    return " and ".join(parts) if parts else "among the starts"
