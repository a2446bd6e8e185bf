"""The starts of EM: the initial responsibilities from which the first M-step fits
every expert and the gate (docs/equations.md, "Starts").

Each start returns an (n, K) array of responsibilities in the problem's internal
coordinates. Identical experts get identical responsibilities and EM cannot move
them apart, so every start that begins from one regression breaks the symmetry
explicitly: ``"trr"`` with a random direction per expert, ``"subspace"`` with a small
mixture fitted where the regression's factors live.
"""

from __future__ import annotations

import warnings

import numpy as np
from numpy.typing import NDArray
from scipy.special import log_softmax, logsumexp, softmax
from sklearn.cluster import KMeans
from sklearn.exceptions import ConvergenceWarning

from . import algebra, blocks
from .em import EMProblem, log_gaussians
from .ridge import fit_ridge_factors

__all__ = [
    "AUTO_STARTS",
    "STARTS",
    "initial_responsibilities",
    "regression_mixture",
    "split_responsibilities",
    "subspace_basis",
    "widest_expert",
]

#: The starts ``init`` may name (besides "auto").
STARTS = ("labels", "subspace", "trr", "kmeans", "random")
#: The data-driven starts of ``init="auto"``, in turn when there are several, for
#: tensor inputs and for vectors (whose TRR spans one direction per output: too
#: narrow a subspace to tell experts apart).
AUTO_STARTS = ("subspace", "kmeans", "trr")
AUTO_STARTS_VECTOR = ("kmeans", "trr")


def auto_start(order: int, start: int) -> str:
    """The start ``init="auto"`` uses for start number ``start`` (from 0) of a fit
    on inputs of tensor order ``order``, without labels.

    Examples
    --------
    >>> [auto_start(2, i) for i in range(4)]
    ['subspace', 'kmeans', 'trr', 'subspace']
    >>> auto_start(1, 0)
    'kmeans'
    """
    kinds = AUTO_STARTS if order > 1 else AUTO_STARTS_VECTOR
    return kinds[start % len(kinds)]


#: ALS sweeps of the TRR that ``"trr"`` and ``"subspace"`` start from.
_TRR_SWEEPS = 30
#: Random starts, and EM iterations each, of the mixture of regressions of
#: ``"subspace"`` (closed-form M-steps in a few dozen dimensions: cheap).
_SUBSPACE_STARTS = 20
_SUBSPACE_ITER = 200
#: Rank of the TRR whose factor spans ``"subspace"`` projects on, whatever the
#: experts' ranks: two directions per mode and output tell regimes apart while each
#: stays well estimated (on the 64 x 64 shapes, ranks 1 and 3 gave worse starts:
#: 58-76 % and 65-75 % of the samples assigned right, against 74-80 % at rank 2).
_SUBSPACE_RANK = 2
#: Most directions kept per mode by ``"subspace"``, and in all (the product).
_SUBSPACE_MODE_CAP = 8
_SUBSPACE_TOTAL_CAP = 64


def initial_responsibilities(
    init: str,
    problem: EMProblem,
    labels: NDArray | None,
    rng: np.random.Generator,
) -> NDArray:
    """Responsibilities (n, K) of one start; ``init`` is one of :data:`STARTS`."""
    k = problem.k
    if init == "labels":
        assert labels is not None
        return np.eye(k)[labels]
    if init == "random" or k == 1:
        return rng.dirichlet(np.ones(k), size=problem.n)
    if init == "kmeans":
        return _kmeans(problem.Y, k, rng)
    if init == "trr":
        factors, bias = _trr(problem, max(problem.ranks), rng)
        resp = _perturbed_trr(problem, factors, bias, rng)
    else:
        factors, _ = _trr(problem, _SUBSPACE_RANK, rng)
        resp = _subspace(problem, factors, rng)
    return _smoothed(resp)


def _kmeans(Y: NDArray, k: int, rng: np.random.Generator) -> NDArray:
    std = Y.std(axis=0)
    Z = (Y - Y.mean(axis=0)) / np.where(std > 0, std, 1.0)
    with warnings.catch_warnings():
        # Fewer distinct outputs than experts: k-means says so, EM copes.
        warnings.simplefilter("ignore", ConvergenceWarning)
        km = KMeans(n_clusters=k, n_init=1, random_state=int(rng.integers(2**31 - 1)))
        assign = km.fit_predict(Z)
    return _smoothed(np.eye(k)[assign])


def widest_expert(resp: NDArray, cov: NDArray) -> int:
    """The expert that explains its samples worst: the largest responsibility
    mass times the trace of its noise covariance (its share of the residual sum
    of squares), the one a greedy growth of the mixture splits.

    Examples
    --------
    >>> import numpy as np
    >>> resp = np.array([[0.9, 0.1], [0.8, 0.2]])
    >>> widest_expert(resp, np.stack([np.eye(1), 5 * np.eye(1)]))
    0
    """
    return int(np.argmax(resp.sum(axis=0) * np.trace(cov, axis1=1, axis2=2)))


def split_responsibilities(resp: NDArray, expert: int, share: NDArray) -> NDArray:
    """Responsibilities (n, K + 1) with ``expert``'s split in two: a sample keeps
    ``share`` (n,) of its responsibility for ``expert`` there and moves the rest
    to a new last expert; smoothed as every start is.

    Examples
    --------
    >>> import numpy as np
    >>> r = split_responsibilities(np.eye(2), 1, np.array([0.5, 0.0]))
    >>> np.round(r, 3).tolist()
    [[0.933, 0.033, 0.033], [0.033, 0.033, 0.933]]
    """
    out = np.hstack([resp, resp[:, expert : expert + 1] * (1.0 - share[:, None])])
    out[:, expert] *= share
    return _smoothed(out)


def _smoothed(resp: NDArray) -> NDArray:
    # A little smoothing keeps every expert alive in the first M-step.
    return 0.9 * resp + 0.1 / resp.shape[1]


def _trr(
    problem: EMProblem, rank: int, rng: np.random.Generator
) -> tuple[list[NDArray], NDArray]:
    """One CP ridge per output on all samples at ``rank``: factors (J, R, I_d) per
    mode and biases (J,)."""
    weights = np.ones(problem.n)
    targets = problem.Y.T.copy()  # (J, n)
    factors = blocks.cross_moment_start(
        problem.Xc, targets, weights, problem.shape, rank, rng
    )
    moments = None
    if blocks.use_moments(problem.shape, rank, problem.j):
        moments = blocks.Moments(problem.Xc, problem.Y, weights[None], problem.shape)
    factors, bias, _, _ = fit_ridge_factors(
        problem.unfolded,
        targets,
        weights,
        factors,
        problem.expert_alpha,
        _TRR_SWEEPS,
        1e-6,
        moments=moments,
        moment_sets=np.zeros(problem.j, dtype=np.intp),
    )
    return factors, bias


def _perturbed_trr(
    problem: EMProblem,
    factors: list[NDArray],
    bias: NDArray,
    rng: np.random.Generator,
) -> NDArray:
    """The E-step of K experts that all start at the TRR, each moved along its own
    random rank-one direction, under a uniform gate and the TRR's residual
    covariance. The step of expert k along unit direction E_k is chosen so that
    ``<E_k, X>`` has the residuals' standard deviation on the training samples."""
    fitted = problem.Xc @ algebra.dense_weights(factors).T + bias  # (n, J)
    resid = problem.Y - fitted
    cov = resid.T @ resid / problem.n + np.eye(problem.j) * problem.eps / problem.n
    scale = np.sqrt(np.maximum(np.diag(cov), 1e-300))
    mu = np.empty((problem.k, problem.n, problem.j))
    for e in range(problem.k):
        direction = [rng.standard_normal((problem.j, 1, i)) for i in problem.shape]
        step = problem.Xc @ algebra.dense_weights(direction).T  # (n, J)
        step *= scale / np.maximum(step.std(axis=0), 1e-300)
        mu[e] = fitted + step
    log_joint = log_gaussians(problem.Y, mu, np.stack([cov] * problem.k))
    log_joint -= log_joint.max(axis=1, keepdims=True)
    resp = np.exp(log_joint)
    return resp / resp.sum(axis=1, keepdims=True)


def subspace_basis(factors: list[NDArray]) -> list[NDArray]:
    """Per mode d, an orthonormal basis (I_d, m_d) of the span of the mode-d factors
    of every output: the directions the TRR's weights use. At most
    ``_SUBSPACE_MODE_CAP`` per mode and ``_SUBSPACE_TOTAL_CAP`` in all, the
    strongest (largest singular values) kept.

    Examples
    --------
    >>> import numpy as np
    >>> f = [np.eye(3)[None, :2], np.ones((1, 2, 4)) / 2]
    >>> [b.shape for b in subspace_basis(f)]
    [(3, 2), (4, 1)]
    """
    bases = []
    for f in factors:
        stacked = f.reshape(-1, f.shape[-1])  # (J * R, I_d)
        u, s, _ = np.linalg.svd(stacked.T, full_matrices=False)
        keep = max(1, int(np.sum(s > s[0] * 1e-8)) if s.size and s[0] > 0 else 1)
        bases.append(u[:, : min(keep, _SUBSPACE_MODE_CAP)])
    # trim the widest modes until the projected space is small enough
    while np.prod([b.shape[1] for b in bases]) > _SUBSPACE_TOTAL_CAP:
        widest = int(np.argmax([b.shape[1] for b in bases]))
        bases[widest] = bases[widest][:, :-1]
    return bases


def _subspace(
    problem: EMProblem, factors: list[NDArray], rng: np.random.Generator
) -> NDArray:
    """The responsibilities of a mixture of linear regressions fitted to the samples
    projected on the TRR's factor spans (a few dozen features instead of P), the
    best of ``_SUBSPACE_STARTS`` random starts by its log-likelihood."""
    core = problem.Xc.reshape(problem.n, *problem.shape)
    for b in subspace_basis(factors):
        # axis 1 is always the next mode: each contraction moves its mode last
        core = np.tensordot(core, b, axes=([1], [0]))
    Z = core.reshape(problem.n, -1)
    best_value, best_resp = -np.inf, None
    for _ in range(_SUBSPACE_STARTS):
        resp, value = regression_mixture(
            Z,
            problem.Y,
            rng.dirichlet(np.ones(problem.k), size=problem.n),
            problem.expert_alpha,
            problem.eps / problem.n,
            _SUBSPACE_ITER,
        )
        if value > best_value:
            best_value, best_resp = value, resp
    assert best_resp is not None
    return best_resp


def regression_mixture(
    Z: NDArray,
    Y: NDArray,
    resp: NDArray,
    alpha: float,
    floor: float,
    max_iter: int,
    tol: float = 1e-8,
) -> tuple[NDArray, float]:
    """EM for a small vector mixture of experts: ``y ~ sum_k g_k(z) N(b_k + A_k z,
    Sigma_k)`` with a softmax gate ``g(z)`` linear in z, a ridge ``alpha`` on the
    A_k and on the gate's weights, and ``floor * I`` added to each Sigma_k, from
    responsibilities ``resp`` (n, K). The experts' M-step is closed-form and the
    gate's one damped Newton step (a generalised EM), which is what makes it cheap
    enough to restart many times.

    Returns the final responsibilities and log-likelihood.

    Examples
    --------
    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> Z = rng.normal(size=(400, 2))
    >>> side = Z[:, 0] + Z[:, 1] > 0
    >>> y = np.where(side, 3 * Z[:, 0], -3 * Z[:, 1])[:, None]
    >>> r, _ = regression_mixture(Z, y, rng.dirichlet([1, 1], 400), 1e-3, 1e-6, 100)
    >>> agree = np.mean((r[:, 1] > 0.5) == side)
    >>> bool(max(agree, 1 - agree) > 0.95)
    True
    """
    n, k = resp.shape
    j = Y.shape[1]
    D = np.hstack([np.ones((n, 1)), Z])  # intercept first, unpenalised
    m = D.shape[1]
    pen = alpha * np.eye(m)
    pen[0, 0] = 0.0
    gate = np.zeros((m, k))  # class 0's column stays zero (identifiability)
    previous = -np.inf
    value = previous
    for _ in range(max_iter):
        mass = np.maximum(resp.sum(axis=0), 1e-12)
        mu = np.empty((k, n, j))
        cov = np.empty((k, j, j))
        for e in range(k):
            Dw = D * resp[:, e : e + 1]
            coef = np.linalg.solve(Dw.T @ D + pen + 1e-12 * np.eye(m), Dw.T @ Y)
            mu[e] = D @ coef
            r = Y - mu[e]
            cov[e] = (r * resp[:, e : e + 1]).T @ r / mass[e] + floor * np.eye(j)
        gate = _gate_newton_step(D, resp, gate, pen)
        log_joint = log_softmax(D @ gate, axis=1) + log_gaussians(Y, mu, cov)
        norm = logsumexp(log_joint, axis=1)
        resp = np.exp(log_joint - norm[:, None])
        value = float(norm.sum())
        if value - previous <= tol * abs(value):
            break
        previous = value
    return resp, value


def _gate_newton_step(
    D: NDArray, resp: NDArray, gate: NDArray, pen: NDArray
) -> NDArray:
    """One Newton step on the penalised soft-target softmax objective of the gate,
    halved until the objective does not decrease (so EM stays monotone)."""
    k = resp.shape[1]
    m = D.shape[1]

    def objective(w: NDArray) -> float:
        logp = log_softmax(D @ w, axis=1)
        return float(np.sum(resp * logp) - 0.5 * np.sum(w * (pen @ w)))

    prob = softmax(D @ gate, axis=1)
    grad = (D.T @ (resp - prob) - pen @ gate)[:, 1:]  # (m, K - 1)
    hess = np.empty((m * (k - 1), m * (k - 1)))
    for a in range(1, k):
        for b in range(1, k):
            w = prob[:, a] * ((a == b) - prob[:, b])
            block = (D * w[:, None]).T @ D + (pen if a == b else 0.0)
            hess[(a - 1) * m : a * m, (b - 1) * m : b * m] = block
    step = np.linalg.solve(hess + 1e-10 * np.eye(len(hess)), grad.T.ravel())
    step = step.reshape(k - 1, m).T
    base = objective(gate)
    for _ in range(20):
        trial = gate.copy()
        trial[:, 1:] += step
        if objective(trial) >= base:
            return trial
        step = step / 2
    return gate
