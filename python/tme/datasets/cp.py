"""Data from a tensor mixture of experts with random CP gate and experts: the test
bed of the automatic number of experts and ranks (docs/reproduction.md)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["make_cp_mixture"]


def _random_cp(rng: np.random.Generator, shape: tuple[int, ...], rank: int) -> NDArray:
    """A sum of ``rank`` outer products of N(0, 1) vectors, over sqrt(rank)."""
    out = np.zeros(shape)
    for _ in range(rank):
        term = np.ones(())
        for i in shape:
            term = np.multiply.outer(term, rng.standard_normal(i))
        out += term
    return out / np.sqrt(rank)


def make_cp_mixture(
    n_samples: int,
    shape: Sequence[int],
    expert_ranks: Sequence[int],
    gate_rank: int = 1,
    noise: float = 0.05,
    random_state: Any = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.int64]]:
    """Samples of a TME whose gate and experts are random CP tensors.

    ``X`` has i.i.d. N(0, 1) entries. Class 0's gate tensor is zero and class k's
    (k >= 1) a random CP tensor of rank ``gate_rank``, so the gate's differences have
    that rank; a sample's expert is its most probable gate class. Expert k's weights
    are a random CP tensor of rank ``expert_ranks[k]`` (each rank-one term the outer
    product of N(0, 1) vectors, the sum divided by sqrt(rank)), no biases, and
    ``y = <W_k, X> + noise * std(<W_k, X>) * N(0, 1)`` (one output).

    Parameters
    ----------
    n_samples : int
    shape : sequence of int
        Shape of one sample.
    expert_ranks : sequence of int
        One CP rank per expert; its length is the number of experts (at least 1).
    gate_rank : int, default=1
    noise : float, default=0.05
        Noise standard deviation relative to that of the noise-free outputs.
    random_state : int, numpy Generator or None, default=None

    Returns
    -------
    X : ndarray of shape (n_samples, *shape)
    y : ndarray of shape (n_samples,)
    labels : ndarray of shape (n_samples,), dtype int64
        The expert of each sample.

    Examples
    --------
    >>> X, y, labels = make_cp_mixture(500, (4, 5), [1, 2, 1], random_state=0)
    >>> X.shape, y.shape, sorted(set(labels.tolist()))
    ((500, 4, 5), (500,), [0, 1, 2])
    """
    shape = tuple(int(i) for i in shape)
    ranks = [int(r) for r in expert_ranks]
    if n_samples < 1 or not ranks or min(ranks) < 1 or gate_rank < 1 or not shape:
        raise ValueError(
            "make_cp_mixture needs n_samples >= 1, a sample shape, at least one "
            f"expert rank and ranks >= 1; found n_samples={n_samples}, "
            f"shape={shape}, expert_ranks={ranks}, gate_rank={gate_rank}"
        )
    rng = np.random.default_rng(random_state)
    k = len(ranks)
    X = rng.standard_normal((n_samples, *shape))
    flat = X.reshape(n_samples, -1)
    gate = np.stack([_random_cp(rng, shape, gate_rank) * (c > 0) for c in range(k)])
    experts = np.stack([_random_cp(rng, shape, r) for r in ranks])
    labels = np.argmax(flat @ gate.reshape(k, -1).T, axis=1).astype(np.int64)
    clean = np.einsum("np,np->n", flat, experts.reshape(k, -1)[labels])
    y = clean + noise * clean.std() * rng.standard_normal(n_samples)
    return X, y, labels
