"""The M-step of the order-1 (vector) mixture of experts in closed form: the expert
weights of all outputs by one exact solve, the gate by one multinomial logistic
regression (docs/equations.md, eqs. (E1) and (C1)).

With one mode, every output of an expert shares the regressors x_n, so the coupled
expert block (E) is a Sylvester equation that a change of output basis splits into
one weighted ridge per output; and the gate's classes share x_n too, so its block
is a plain multinomial logistic regression on the (n, P) samples.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import LinAlgError, cho_factor, cho_solve
from scipy.linalg.blas import dsyrk

from .blocks import softmax_block_samples

Array = NDArray[np.float64]

__all__ = ["expert_weights", "gate_weights", "spread_over_rank"]


def expert_weights(
    Xc: Array, Y: Array, resp: Array, cov: Array, alpha: float
) -> tuple[Array, Array]:
    """Exact maximiser of one expert's part of the EM objective, order 1.

    Maximises ``-1/2 sum_n h_n r_n^T S r_n - (alpha / 2) sum_j S_jj ||w_j||^2``
    over the weights W (J, P) and the bias b (J,), with ``r_n = y_n - W x_n - b``
    and ``S = cov^-1`` held fixed (docs/equations.md, eq. (E1)). Its stationarity
    condition is the Sylvester equation ``W C + alpha cov diag(S) W = C_yx``
    (C, C_yx the weighted, centred moments). ``alpha cov diag(S)`` is similar to
    the symmetric ``M = alpha D cov D`` with ``D = diag(S)^(1/2)``; in the output
    basis ``y~ = U^T D y`` of M's eigenvectors U, output i is an independent
    weighted ridge with penalty ``lambda_i`` (M's eigenvalue): the cost of J
    ridges on one Gram matrix, and no iteration.

    Parameters
    ----------
    Xc : (n, P) centred samples
    Y : (n, J) outputs
    resp : (n,) responsibilities (sample weights) of the expert
    cov : (J, J) the expert's covariance
    alpha : ridge penalty (>= 0)

    Returns
    -------
    weights : (J, P), bias : (J,)

    Examples
    --------
    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> X, W = rng.normal(size=(50, 3)), rng.normal(size=(2, 3))
    >>> Y = X @ W.T + 1.0
    >>> w, b = expert_weights(X, Y, np.ones(50), np.eye(2), 0.0)
    >>> bool(np.allclose(w, W) and np.allclose(b, 1.0))
    True
    """
    n, p = Xc.shape
    mass = float(resp.sum())
    omega = resp / (mass if mass > 0 else 1.0)
    xbar, ybar = omega @ Xc, omega @ Y
    root = np.sqrt(resp)[:, None]
    xs = Xc - xbar  # in place from here: the (n, P) passes are memory-bound
    xs *= root
    ys = (Y - ybar) * root
    d = np.sqrt(np.diag(np.linalg.inv(cov)))
    lam, u = np.linalg.eigh(alpha * (d[:, None] * cov * d[None, :]))
    lam = np.maximum(lam, 0.0)  # M is PSD; rounding may leave -eps
    to_new = u.T * d[None, :]  # V^-1 = U^T D: the decoupling output basis
    targets = ys @ to_new.T  # (n, J)
    if p <= n:
        gram = dsyrk(1.0, xs.T)  # upper triangle of xs^T xs
        rhs = xs.T @ targets  # (P, J)
        new = np.column_stack(
            [_ridge_solve(gram, rhs[:, i], lam[i]) for i in range(len(lam))]
        )
    else:
        # more features than samples: the dual (kernel) form of each ridge
        kernel = dsyrk(1.0, xs)
        dual = np.column_stack(
            [_ridge_solve(kernel, targets[:, i], lam[i]) for i in range(len(lam))]
        )
        new = xs.T @ dual
    weights = (u @ new.T) / d[:, None]  # back from the new basis: W = D^-1 U W~
    return weights, ybar - weights @ xbar


def _ridge_solve(upper: Array, rhs: Array, lam: float) -> Array:
    """``(A + lam I)^-1 rhs`` for the symmetric A whose upper triangle is given;
    the minimum-norm least-squares solution where the system is singular
    (lam = 0 with collinear samples)."""
    lhs = upper.copy()
    lhs.flat[:: lhs.shape[0] + 1] += lam
    try:
        return cho_solve(cho_factor(lhs, lower=False, overwrite_a=True), rhs)
    except LinAlgError:
        full = np.triu(upper) + np.triu(upper, 1).T
        full.flat[:: full.shape[0] + 1] += lam
        return np.linalg.lstsq(full, rhs, rcond=None)[0]


def gate_weights(
    Xc: Array,
    coef: Array,
    bias: Array,
    resp: Array,
    alpha: float,
    maxiter: int,
    tol: float,
) -> tuple[Array, Array]:
    """The order-1 gate block: multinomial logistic regression on the samples.

    Minimises ``-sum_n sum_k h_nk log softmax(b + V x_n)_k + alpha ||V||_F^2`` by
    L-BFGS over the full (K, P) weights and the biases, warm-started from ``coef``
    and ``bias``; never returns a point worse than the start (docs/equations.md,
    eq. (C1)). It is :func:`tme.blocks.softmax_block_samples` on a one-mode
    unfolding: one GEMM for the logits and one for the gradient per evaluation.

    Parameters
    ----------
    Xc : (n, P) centred samples
    coef : (K, P) starting weights
    bias : (K,) starting biases
    resp : (n, K) soft targets
    alpha : penalty
    maxiter, tol : L-BFGS iterations and gradient tolerance

    Returns
    -------
    coef : (K, P), bias : (K,)
    """
    # the order-1 case of the samples form of the softmax block: one mode, one
    # rank-one slot holding the whole weights
    k, p = coef.shape
    new, new_bias, *_ = softmax_block_samples(
        Xc[:, :, None], [coef[:, None, :]], 0, bias, resp, np.ones(len(Xc)),
        alpha, maxiter, tol,
    )  # fmt: skip
    return new.reshape(k, p), new_bias


def spread_over_rank(weights: Array, rank: int) -> Array:
    """Order-1 factors (G, rank, P) of dense weights (G, P): ``weights / rank`` in
    every rank slot, the split of least ``sum_r ||w_r||^2`` (= ||w||^2 / rank), so
    a penalty ``alpha`` on the factors is ``alpha / rank`` on the dense weights."""
    return np.repeat(weights[:, None, :] / rank, rank, axis=1)
