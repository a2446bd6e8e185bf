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

import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from contextvars import ContextVar
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.special import softmax

from . import algebra
from .em import (
    EMProblem,
    EMState,
    linear_parts,
    n_free_parameters,
    sample_log_likelihoods,
)
from .starts import auto_start, initial_responsibilities

__all__ = [
    "Candidate",
    "FitData",
    "Selector",
    "fit_with_choices",
    "one_standard_error_choice",
    "reporting",
    "truncated",
]

#: EM iterations given to every truncated candidate of the rank search before it is
#: scored: enough for the remaining components to take up what the dropped one held.
_TRUNCATED_ITER = 5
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


@dataclass(frozen=True)
class Candidate:
    """One setting tried by a held-out choice: a row of ``selection_``."""

    step: str
    n_experts: int
    gate_rank: int
    expert_ranks: tuple[int, ...]
    held_out: float
    held_out_se: float
    held_out_rmse: float
    bic: float
    seconds: float
    chosen: bool = False

    def as_dict(self) -> dict[str, object]:
        """The row as plain Python values (for tables and JSON)."""
        return {
            "step": self.step,
            "n_experts": self.n_experts,
            "gate_rank": self.gate_rank,
            "expert_ranks": list(self.expert_ranks),
            "held_out": self.held_out,
            "held_out_se": self.held_out_se,
            "held_out_rmse": self.held_out_rmse,
            "bic": self.bic,
            "seconds": self.seconds,
            "chosen": self.chosen,
        }


@dataclass
class FitData:
    """The training samples of one fit in the EM's coordinates (centred, scaled)
    and what every :class:`EMProblem` built on a subset of them needs."""

    Xc: NDArray
    Y: NDArray
    shape: tuple[int, ...]
    gate_alpha: float
    expert_alpha: float
    reg: float
    output_scale: float
    log2_y: int

    def problem(
        self, rows: NDArray | slice, gate_rank: int, ranks: list[int]
    ) -> EMProblem:
        """The EM problem on the samples ``rows`` at the given ranks."""
        Xc, Y = self.Xc[rows], self.Y[rows]
        n = Y.shape[0]
        return EMProblem(
            Xc=Xc,
            unfolded=algebra.unfoldings(Xc, self.shape),
            Y=Y,
            shape=self.shape,
            gate_rank=gate_rank,
            ranks=ranks,
            gate_alpha=self.gate_alpha,
            expert_alpha=self.expert_alpha,
            eps=self.reg * n * self.output_scale,
            # each density of y is 2**(-J ey) times that of the fitted outputs
            log_offset=-n * Y.shape[1] * self.log2_y * np.log(2.0),
        )

    def held_out(self, state: EMState, rows: NDArray) -> tuple[NDArray, NDArray, float]:
        """What a candidate is scored by on the samples ``rows``, from one forward
        pass: the per-sample log-likelihoods in the caller's units of y; the
        per-sample squared errors of the mixture's mean prediction, summed over the
        outputs and relative to the square of ``scale``; and ``scale``, the largest
        magnitude of y in the caller's units (relative, so that no square of an
        error of large data overflows)."""
        logits, mu = linear_parts(state, self.Xc[rows])
        Y = self.Y[rows]
        ll = sample_log_likelihoods(logits, mu, state.cov, Y)
        ll -= self.Y.shape[1] * self.log2_y * np.log(2.0)
        pred = np.einsum("nk,knj->nj", softmax(logits, axis=1), mu)
        top = float(np.abs(self.Y).max()) or 1.0
        err = np.sum(((pred - Y) / top) ** 2, axis=1)
        return ll, err, float(np.ldexp(top, self.log2_y))


def one_standard_error_choice(scores: list[NDArray]) -> int:
    """Index of the first (simplest) candidate whose mean score is within one
    standard error of the best mean, the error being that of the best candidate's
    per-sample scores (the one-standard-error rule of Hastie, Tibshirani and
    Friedman, *The Elements of Statistical Learning*, section 7.10).

    Examples
    --------
    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> base = rng.normal(size=200)
    >>> one_standard_error_choice([base, base + 0.01, base - 1.0])
    0
    >>> one_standard_error_choice([base - 1.0, base, base + 0.01])
    1
    """
    means = [float(np.mean(s)) for s in scores]
    best = int(np.argmax(means))
    top = scores[best]
    se = float(np.std(top, ddof=1) / np.sqrt(top.size)) if top.size > 1 else 0.0
    return next(i for i, m in enumerate(means) if m >= means[best] - se)


def truncated(
    state: EMState, gate_rank: int | None = None, expert: tuple[int, int] | None = None
) -> EMState:
    """A copy of ``state`` with the gate cut to its ``gate_rank`` strongest rank-one
    components per class, or expert ``expert[0]`` cut to ``expert[1]`` per output
    (the strongest by the product of their factor norms)."""
    gate = [f.copy() for f in state.gate_factors]
    experts = [[f.copy() for f in e] for e in state.expert_factors]
    if gate_rank is not None:
        gate = _strongest(gate, gate_rank)
    if expert is not None:
        e, r = expert
        experts[e] = _strongest(experts[e], r)
    return EMState(
        gate,
        state.gate_bias.copy(),
        experts,
        state.expert_bias.copy(),
        state.cov.copy(),
        init_used=state.init_used,
    )


def _strongest(factors: list[NDArray], rank: int) -> list[NDArray]:
    norms = np.prod([np.linalg.norm(f, axis=2) for f in factors], axis=0)  # (G, R)
    order = np.argsort(-norms, axis=1)[:, :rank]  # (G, rank)
    return [np.take_along_axis(f, order[:, :, None], axis=1) for f in factors]


@dataclass
class Selector:
    """The candidates of one held-out choice and how each start is run.

    ``run(problem, resp_or_state)`` runs EM; ``starts`` how many data-driven
    starts each candidate gets.
    """

    data: FitData
    train: NDArray
    valid: NDArray
    init: str
    labels: NDArray | None
    n_init: int
    max_iter: int
    tol: float
    verbose: int
    rs: np.random.RandomState
    progress: Callable[[Candidate], None] | None = None
    table: list[Candidate] = field(default_factory=list)

    def fit_starts(
        self, rows: NDArray | slice, k: int, gate_rank: int, ranks: list[int]
    ) -> EMState:
        """The best of the starts on ``rows``: by held-out log-likelihood (each
        start a row of the table) when there are several."""
        problem = self.data.problem(rows, gate_rank, ranks)
        labels = None if self.labels is None else self.labels[rows]
        starts = 1 if self.init == "labels" else self.n_init
        states, scores, rows_of = [], [], []
        for start in range(starts):
            t0 = time.perf_counter()
            rng = np.random.default_rng(self.rs.randint(2**31 - 1))
            kind = self.init
            if kind == "auto":
                kind = auto_start(len(self.data.shape), start)
            state = problem.start(
                initial_responsibilities(kind, problem, labels, rng), rng
            )
            problem.run_em(state, self.max_iter, self.tol, self.verbose)
            state.init_used = kind
            if starts > 1:
                state.init_used = f"{kind} (start {start + 1} of {starts})"
                step = f"start {start + 1} ({kind})"
                scores.append(self.record(step, state, (gate_rank, ranks), t0))
                rows_of.append(len(self.table) - 1)
            states.append(state)
        if starts == 1:
            return states[0]
        best = int(np.argmax([np.mean(s) for s in scores]))
        self._mark(rows_of[best])
        return states[best]

    def record(
        self,
        step: str,
        state: EMState,
        ranks: tuple[int, list[int]],
        t0: float,
        by_error: bool = False,
    ) -> NDArray:
        """Score ``state`` on the held-out samples and add its row to the table.
        Returns the per-sample scores the choice uses: the log-likelihoods, or with
        ``by_error`` the negated squared errors."""
        scores, errors, scale = self.data.held_out(state, self.valid)
        n_par = n_free_parameters(
            self.data.shape, ranks[0], ranks[1], self.data.Y.shape[1]
        )
        train_ll = float(np.sum(self.data.held_out(state, self.train)[0]))
        self.table.append(
            Candidate(
                step=step,
                n_experts=len(ranks[1]),
                gate_rank=ranks[0],
                expert_ranks=tuple(ranks[1]),
                held_out=float(np.mean(scores)),
                held_out_se=float(np.std(scores, ddof=1) / np.sqrt(scores.size)),
                held_out_rmse=scale * float(np.sqrt(np.mean(errors))),
                bic=float(-2.0 * train_ll + n_par * np.log(len(self.train))),
                seconds=time.perf_counter() - t0,
            )
        )
        if self.progress is not None:
            self.progress(self.table[-1])
        return -errors if by_error else scores

    def _mark(self, row: int) -> None:
        self.table[row] = replace(self.table[row], chosen=True)

    def choose(self, rows: list[int], scores: list[NDArray]) -> int:
        """Mark and return the 1-SE choice among the candidates at table ``rows``."""
        i = one_standard_error_choice(scores)
        self._mark(rows[i])
        return i

    def refine(self, state: EMState, gate_rank: int, ranks: list[int]) -> EMState:
        """A few EM iterations of a truncated candidate on the training part."""
        problem = self.data.problem(self.train, gate_rank, ranks)
        problem.forward(state)
        problem.run_em(state, _TRUNCATED_ITER, 0.0, 0)
        return state

    def choose_ranks(
        self, state: EMState, gate_auto: bool, expert_auto: bool, max_rank: int
    ) -> tuple[EMState, int, list[int]]:
        """Ranks by truncating a fit at the largest ranks: the gate first, then each
        expert in turn, every candidate refined for a few iterations and scored."""
        k = len(state.expert_factors)
        gate_rank = state.gate_factors[0].shape[1]
        ranks = [f[0].shape[1] for f in state.expert_factors]
        if gate_auto:
            rows, scores, states = [], [], []
            for r in range(1, max_rank + 1):
                t0 = time.perf_counter()
                cand = self.refine(truncated(state, gate_rank=r), r, ranks)
                scores.append(
                    self.record("gate rank", cand, (r, ranks), t0, by_error=True)
                )
                rows.append(len(self.table) - 1)
                states.append(cand)
            i = self.choose(rows, scores)
            state, gate_rank = states[i], i + 1
        if expert_auto:
            for e in range(k):
                rows, scores, states = [], [], []
                for r in range(1, max_rank + 1):
                    t0 = time.perf_counter()
                    trial = ranks.copy()
                    trial[e] = r
                    cand = self.refine(
                        truncated(state, expert=(e, r)), gate_rank, trial
                    )
                    scores.append(
                        self.record(
                            f"expert {e} rank", cand, (gate_rank, trial), t0, True
                        )
                    )
                    rows.append(len(self.table) - 1)
                    states.append(cand)
                i = self.choose(rows, scores)
                state, ranks[e] = states[i], i + 1
        return state, gate_rank, ranks

    def choose_experts(
        self, max_experts: int, gate_rank: int, rank_of: Callable[[int], list[int]]
    ) -> EMState:
        """The number of experts: 1, 2, ... fitted on the training part and scored,
        until ``_EXPERT_PATIENCE`` in a row fail to beat the best by one standard
        error (or ``max_experts``)."""
        rows, scores, states = [], [], []
        best_mean, misses = -np.inf, 0
        for k in range(1, max_experts + 1):
            t0 = time.perf_counter()
            ranks = rank_of(k)
            state = self.fit_starts(self.train, k, gate_rank, ranks)
            s = self.record("experts", state, (gate_rank, ranks), t0)
            rows.append(len(self.table) - 1)
            scores.append(s)
            states.append(state)
            se = float(np.std(s, ddof=1) / np.sqrt(s.size))
            if float(np.mean(s)) > best_mean + se:
                best_mean, misses = max(best_mean, float(np.mean(s))), 0
            else:
                best_mean = max(best_mean, float(np.mean(s)))
                misses += 1
                if misses >= _EXPERT_PATIENCE:
                    break
        return states[self.choose(rows, scores)]


def fit_with_choices(
    data: FitData,
    p: Any,
    init: str,
    labels: NDArray | None,
    rs: np.random.RandomState,
    verbose: int,
    progress: Callable[[Candidate], None] | None = None,
) -> tuple[EMState, list[Candidate]]:
    """The EM fit of :meth:`TensorMixtureOfExperts.fit` for checked parameters
    ``p`` (a ``MixtureParams``): one run when nothing is to be chosen, else the
    held-out choices of the module docstring and a refit on all samples.

    Returns the final state and the table of candidates (empty when nothing was
    chosen)."""
    n = data.Y.shape[0]
    auto_k, auto_gate = p.n_experts is None, p.gate_rank is None
    auto_experts = p.expert_ranks is None
    several_starts = p.n_init > 1 and init != "labels"
    everything = np.arange(n)
    if not (auto_k or auto_gate or auto_experts or several_starts):
        sel = Selector(
            data,
            everything,
            everything[:0],
            init,
            labels,
            1,
            p.max_iter,
            p.tol,
            verbose,
            rs,
        )
        state = sel.fit_starts(slice(None), p.n_experts, p.gate_rank, p.expert_ranks)
        return state, []
    n_valid = round(p.validation_fraction * n)
    k_top = p.max_experts if auto_k else p.n_experts
    if n_valid < 2 or n - n_valid < max(2, k_top):
        raise ValueError(
            f"choosing {_what(auto_k, auto_gate, auto_experts)} on held-out samples "
            f"needs at least 2 held-out and {max(2, k_top)} fitted samples; "
            f"validation_fraction={p.validation_fraction} of n_samples={n} gives "
            f"{n_valid} and {n - n_valid}"
        )
    order = rs.permutation(n)
    progress = progress or _LISTENER.get()
    sel = Selector(
        data,
        np.sort(order[n_valid:]),
        np.sort(order[:n_valid]),
        init,
        labels,
        p.n_init,
        p.max_iter,
        p.tol,
        verbose,
        rs,
        progress,
    )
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
        t0 = time.perf_counter()
        state = sel.fit_starts(sel.train, k, gate_rank, ranks_of(k, p.max_rank))
        sel.record("largest ranks", state, (gate_rank, ranks_of(k, p.max_rank)), t0)
        state, gate_rank, ranks = sel.choose_ranks(
            state, auto_gate, auto_experts, p.max_rank
        )
    elif not auto_k:
        ranks = ranks_of(k, 1)
        state = sel.fit_starts(sel.train, k, gate_rank, ranks)
    else:
        ranks = ranks_of(k, 1)
        gate_rank = 1 if auto_gate else p.gate_rank
    # refit the choice on all the samples, from where its held-out fit ended
    problem = data.problem(slice(None), gate_rank, ranks)
    problem.forward(state)
    used = state.init_used
    state.history, state.converged, state.collapsed = [], False, set()
    problem.run_em(state, p.max_iter, p.tol, verbose)
    state.init_used = f"{used}, chosen on held-out samples, refitted on all"
    return state, sel.table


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
