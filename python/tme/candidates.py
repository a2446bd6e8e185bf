"""The candidates of a held-out choice, each fitted and scored by a function of its
own arguments (so that joblib can run it in another process or on a Dask worker):
the samples in EM's coordinates (:class:`FitData`), a start fitted and scored
(:func:`fitted_start`), a truncated fit refined and scored (:func:`refined_cut`),
the row each adds to ``selection_`` (:class:`Candidate`) and the
one-standard-error rule that chooses among them (docs/equations.md, "Choices on
held-out samples").
"""

from __future__ import annotations

import time
from dataclasses import dataclass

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
from .starts import (
    auto_start,
    initial_responsibilities,
    split_responsibilities,
    widest_expert,
)

__all__ = [
    "Candidate",
    "EMSettings",
    "FitData",
    "Scores",
    "fitted_start",
    "one_standard_error_choice",
    "refined_cut",
    "split_start",
    "truncated",
]

#: EM iterations given to every truncated candidate of the rank search before it is
#: scored: enough for the remaining components to take up what the dropped one held.
TRUNCATED_ITER = 5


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


def one_standard_error_choice(
    scores: list[NDArray], reference: NDArray | None = None
) -> int:
    """Index of the first (simplest) candidate whose mean score is within one
    standard error of the best mean, the error being that of the best candidate's
    per-sample scores (the one-standard-error rule of Hastie, Tibshirani and
    Friedman, *The Elements of Statistical Learning*, section 7.10).

    ``reference`` (per-sample scores of a fit the candidates simplify) takes part
    in "the best" without being a candidate, so that a chain of simplifications,
    each measured against it, loses at most one standard error in all; when no
    candidate comes within one of the best, the best candidate is returned.

    Examples
    --------
    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> base = rng.normal(size=200)
    >>> one_standard_error_choice([base, base + 0.01, base - 1.0])
    0
    >>> one_standard_error_choice([base - 1.0, base, base + 0.01])
    1
    >>> one_standard_error_choice([base - 0.5, base], reference=base + 0.01)
    1
    """
    pool = scores if reference is None else [*scores, reference]
    means = [float(np.mean(s)) for s in pool]
    best = int(np.argmax(means))
    top = pool[best]
    se = float(np.std(top, ddof=1) / np.sqrt(top.size)) if top.size > 1 else 0.0
    within = [i for i, m in enumerate(means[: len(scores)]) if m >= means[best] - se]
    return within[0] if within else int(np.argmax(means[: len(scores)]))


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


@dataclass(frozen=True)
class EMSettings:
    """How every EM run of a fit runs: ``max_iter``, ``tol`` and ``verbose``."""

    max_iter: int
    tol: float
    verbose: int


@dataclass(frozen=True)
class Scores:
    """A candidate's row of the table and its per-sample held-out scores: the
    log-likelihoods and the squared errors (relative, see :meth:`FitData.held_out`)."""

    row: Candidate
    log_likelihoods: NDArray
    errors: NDArray


def scored(
    data: FitData,
    split: tuple[NDArray, NDArray],
    step: str,
    state: EMState,
    ranks: tuple[int, list[int]],
    t0: float,
) -> Scores:
    """Score ``state`` on the held-out rows of ``split`` (fitted rows, held-out
    rows); BIC from the fitted rows."""
    train, valid = split
    ll, errors, scale = data.held_out(state, valid)
    n_par = n_free_parameters(data.shape, ranks[0], ranks[1], data.Y.shape[1])
    train_ll = float(np.sum(data.held_out(state, train)[0]))
    row = Candidate(
        step=step,
        n_experts=len(ranks[1]),
        gate_rank=ranks[0],
        expert_ranks=tuple(ranks[1]),
        held_out=float(np.mean(ll)),
        held_out_se=float(np.std(ll, ddof=1) / np.sqrt(ll.size)),
        held_out_rmse=scale * float(np.sqrt(np.mean(errors))),
        bic=float(-2.0 * train_ll + n_par * np.log(len(train))),
        seconds=time.perf_counter() - t0,
    )
    return Scores(row, ll, errors)


def fitted_start(
    data: FitData,
    rows: NDArray | slice,
    ranks: tuple[int, list[int]],
    kind: str,
    labels: NDArray | None,
    seed: int,
    em: EMSettings,
    scoring: tuple[tuple[NDArray, NDArray], str] | None = None,
) -> tuple[EMState, Scores | None]:
    """EM on the samples ``rows`` at ``ranks`` (gate rank, expert ranks) from the
    start ``kind`` (``labels`` are those of ``rows``), seeded by ``seed``; with
    ``scoring`` (the split and the step's name), the state's scores too."""
    t0 = time.perf_counter()
    problem = data.problem(rows, ranks[0], ranks[1])
    rng = np.random.default_rng(seed)
    state = problem.start(initial_responsibilities(kind, problem, labels, rng), rng)
    problem.run_em(state, em.max_iter, em.tol, em.verbose)
    state.init_used = kind
    if scoring is None:
        return state, None
    split, step = scoring
    return state, scored(data, split, step, state, ranks, t0)


def split_start(
    data: FitData,
    rows: NDArray,
    ranks: tuple[int, list[int]],
    previous: EMState,
    kind: str,
    seed: int,
    em: EMSettings,
    scoring: tuple[tuple[NDArray, NDArray], str],
) -> tuple[EMState, Scores]:
    """EM with one expert more than ``previous`` (a fit on the samples ``rows``),
    started by splitting its worst expert (greedy growth, docs/equations.md,
    "Choices on held-out samples"): the samples assigned to it (argmax of the
    posterior) are fitted by a two-expert mixture from the start ``kind``, whose
    posterior shares its responsibility between the two.

    Returns the state at ``ranks`` (gate rank, expert ranks, one more expert) and
    its scores."""
    t0 = time.perf_counter()
    rng = np.random.default_rng(seed)
    before = [f[0].shape[1] for f in previous.expert_factors]
    problem = data.problem(rows, previous.gate_factors[0].shape[1], before)
    state = EMState(  # a copy: the forward pass must not touch ``previous``
        previous.gate_factors,
        previous.gate_bias,
        previous.expert_factors,
        previous.expert_bias,
        cov=previous.cov,
    )
    problem.forward(state)
    resp, _ = problem.e_step(state)
    expert = widest_expert(resp, previous.cov)
    members = np.flatnonzero(resp.argmax(axis=1) == expert)
    # off the members (all samples, if fewer than 2), a random share: equal
    # halves would start the two experts identical, and EM could keep them so
    share = rng.uniform(0.25, 0.75, len(resp))
    if len(members) >= 2:
        sub_rows = np.asarray(rows)[members]
        sub = data.problem(sub_rows, ranks[0], [before[expert]] * 2)
        sub_state = sub.start(initial_responsibilities(kind, sub, None, rng), rng)
        sub.run_em(sub_state, em.max_iter, em.tol, 0)
        share[members] = sub.e_step(sub_state)[0][:, 0]
    grown = data.problem(rows, ranks[0], ranks[1])
    out = grown.start(split_responsibilities(resp, expert, share), rng)
    grown.run_em(out, em.max_iter, em.tol, em.verbose)
    out.init_used = "split"
    split, step = scoring
    return out, scored(data, split, step, out, ranks, t0)


def refined_cut(
    data: FitData,
    split: tuple[NDArray, NDArray],
    step: str,
    cut: EMState,
    ranks: tuple[int, list[int]],
) -> tuple[EMState, Scores]:
    """A truncated fit (:func:`truncated`) refined by ``TRUNCATED_ITER`` EM
    iterations on the fitted rows of ``split``, and its scores."""
    t0 = time.perf_counter()
    problem = data.problem(split[0], ranks[0], ranks[1])
    problem.forward(cut)
    problem.run_em(cut, TRUNCATED_ITER, 0.0, 0)
    return cut, scored(data, split, step, cut, ranks, t0)


def start_kind(init: str, order: int, start: int) -> str:
    """The start of data-driven start number ``start`` for ``init``."""
    return auto_start(order, start) if init == "auto" else init
