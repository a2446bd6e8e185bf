"""Batched building blocks of the CP fits: block features, ridge and softmax blocks.

A "group" is one CP weight tensor (an output of a ridge model, a class of the gate,
an expert for one output); factors are stored as in the model file, one array of
shape (G, R, I_d) per mode d. With the other modes fixed, a CP tensor is linear in
its mode-d factor (docs/equations.md, eq. (A)), which turns every block into a ridge
or multinomial-logistic problem on the features computed here.
"""

from __future__ import annotations

import warnings

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import LinAlgWarning
from scipy.optimize import minimize
from scipy.special import log_softmax

Array = NDArray[np.float64]


def other_modes_khatri_rao(factors: list[Array], mode: int) -> Array:
    """Khatri-Rao product of every mode but ``mode``, per group: (G, P / I_d, R).

    Rows run over the other modes in increasing order, C order, matching the
    columns of the mode-``mode`` unfolding.
    """
    g, r = factors[0].shape[:2]
    kr = np.ones((g, 1, r))
    for d, f in enumerate(factors):
        if d != mode:
            kr = (kr[:, :, None, :] * np.swapaxes(f, 1, 2)[:, None, :, :]).reshape(
                g, -1, r
            )
    return kr


def block_features(unfolded: Array, factors: list[Array], mode: int) -> Array:
    """Design rows ``vec(X_n,(d) B^(d))`` for every group: (G, n, I_d * R).

    ``unfolded`` is the (n, I_d, P / I_d) mode-d unfolding of the centred samples.
    Column ``i * R + r`` multiplies ``factors[mode][g, r, i]``.
    """
    n, i_d, q = unfolded.shape
    kr = other_modes_khatri_rao(factors, mode)  # (G, q, R)
    z = np.matmul(unfolded.reshape(n * i_d, q), kr)  # (G, n * I_d, R)
    return z.reshape(kr.shape[0], n, i_d * kr.shape[2])


def dense_weights(factors: list[Array]) -> Array:
    """Fold CP factors into dense flattened weights, one row per group: (G, P)."""
    g, r = factors[0].shape[:2]
    out = np.swapaxes(factors[0], 1, 2)  # (G, I_0, R)
    for f in factors[1:]:
        out = (out[:, :, None, :] * np.swapaxes(f, 1, 2)[:, None, :, :]).reshape(
            g, -1, r
        )
    return out.sum(axis=2)


def relative_change(current: Array, previous: Array) -> float:
    """``||current - previous|| / ||current||`` (0 when both are zero)."""
    scale = float(np.linalg.norm(current))
    diff = float(np.linalg.norm(current - previous))
    return diff / scale if scale > 0 else diff


def factor_norms_sq(factors: list[Array]) -> Array:
    """Ridge penalty ``sum_d ||W^(d)||_F^2`` of each group: (G,)."""
    return sum(np.sum(np.square(f), axis=(1, 2)) for f in factors)


def ridge_block(
    z: Array, weights: Array, target: Array, alpha: float
) -> tuple[Array, Array]:
    """Weighted ridge with an unpenalised intercept, for every group at once.

    Minimises ``sum_n w_gn (t_gn - b_g - z_gn . c_g)^2 + alpha ||c_g||^2`` exactly
    (docs/equations.md, eq. (B)). Centring with the weights removes the intercept;
    the primal system is used when there are fewer features than samples, the
    dual (kernel) system otherwise.

    Parameters
    ----------
    z : (G, n, F) features
    weights : (G, n) or (n,) non-negative sample weights
    target : (G, n) targets
    alpha : penalty

    Returns
    -------
    coef : (G, F), intercept : (G,)
    """
    g, n, f = z.shape
    w = np.broadcast_to(weights, (g, n))
    sw = w.sum(axis=1)
    omega = w / np.where(sw > 0, sw, 1.0)[:, None]
    z_mean = np.einsum("gn,gnf->gf", omega, z)
    t_mean = np.einsum("gn,gn->g", omega, target)
    zc = z - z_mean[:, None, :]
    tc = target - t_mean[:, None]
    if f <= n:
        zw = zc * w[:, :, None]
        lhs = np.matmul(np.swapaxes(zw, 1, 2), zc)
        lhs[:, np.arange(f), np.arange(f)] += alpha
        rhs = np.einsum("gnf,gn->gf", zw, tc)
        coef = _solve_spd(lhs, rhs)
    else:
        root = np.sqrt(w)
        zs = zc * root[:, :, None]
        lhs = np.matmul(zs, np.swapaxes(zs, 1, 2))
        lhs[:, np.arange(n), np.arange(n)] += alpha
        dual = _solve_spd(lhs, root * tc)
        coef = np.einsum("gnf,gn->gf", zs, dual)
    return coef, t_mean - np.einsum("gf,gf->g", z_mean, coef)


def _solve_spd(lhs: Array, rhs: Array) -> Array:
    """Batched solve of symmetric positive (semi)definite systems; least squares
    where a system is singular (alpha = 0 with collinear features)."""
    try:
        return np.linalg.solve(lhs, rhs[..., None])[..., 0]
    except np.linalg.LinAlgError:
        out = np.empty_like(rhs)
        for i in range(lhs.shape[0]):
            out[i] = np.linalg.lstsq(lhs[i], rhs[i], rcond=None)[0]
        return out


def softmax_loss(logits: Array, targets: Array, weights: Array) -> tuple[float, Array]:
    """Weighted cross-entropy ``-sum_n w_n sum_k t_nk log softmax(a_n)_k`` and its
    gradient with respect to the logits (n, K)."""
    logp = log_softmax(logits, axis=1)
    loss = -float(np.sum(weights[:, None] * targets * logp))
    grad = weights[:, None] * (
        np.exp(logp) * targets.sum(axis=1, keepdims=True) - targets
    )
    return loss, grad


def softmax_block(
    z: Array,
    coef: Array,
    bias: Array,
    targets: Array,
    weights: Array,
    alpha: float,
    maxiter: int,
    tol: float,
) -> tuple[Array, Array, float, bool]:
    """One block of the tensor logistic regression, by L-BFGS (docs/equations.md,
    eq. (C)).

    Logits ``a_nk = b_k + z_kn . c_k``; minimises the weighted cross-entropy plus
    ``alpha sum_k ||c_k||^2``, warm-started from ``coef`` (K, F) and ``bias`` (K,).
    Never returns a point worse than the start. Returns (coef, bias, loss,
    converged), ``converged`` False when L-BFGS stopped on ``maxiter``.
    """
    k, _, f = z.shape

    def fun(theta: Array) -> tuple[float, Array]:
        c = theta[: k * f].reshape(k, f)
        b = theta[k * f :]
        logits = np.matmul(z, c[:, :, None])[:, :, 0].T + b
        loss, grad = softmax_loss(logits, targets, weights)
        gc = np.matmul(np.swapaxes(z, 1, 2), grad.T[:, :, None])[:, :, 0]
        loss += alpha * float(np.sum(c * c))
        gc += 2.0 * alpha * c
        return loss, np.concatenate([gc.ravel(), grad.sum(axis=0)])

    theta0 = np.concatenate([coef.ravel(), bias])
    f0 = fun(theta0)[0]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", LinAlgWarning)
        res = minimize(
            fun,
            theta0,
            jac=True,
            method="L-BFGS-B",
            options={"maxiter": maxiter, "gtol": tol, "ftol": tol * 1e-3},
        )
    if np.isfinite(res.fun) and res.fun <= f0:
        theta, loss = res.x, float(res.fun)
    else:
        theta, loss = theta0, f0
    converged = res.nit < maxiter
    return theta[: k * f].reshape(k, f), theta[k * f :].copy(), loss, converged


def init_factors(cross: Array, rank: int, rng: np.random.Generator) -> list[Array]:
    """Data-driven start for CP factors: per group and mode, the leading ``rank``
    left singular vectors of the unfolded cross-moment tensor (G, I_0, ..., I_D-1),
    padded with random unit vectors where the tensor has fewer directions.

    Returns one (G, rank, I_d) array per mode.
    """
    g = cross.shape[0]
    shape = cross.shape[1:]
    out = []
    for d, i_d in enumerate(shape):
        f = rng.standard_normal((g, rank, i_d))
        f /= np.linalg.norm(f, axis=2, keepdims=True)
        for j in range(g):
            mat = np.moveaxis(cross[j], d, 0).reshape(i_d, -1)
            u, s, _ = np.linalg.svd(mat, full_matrices=False)
            keep = int(min(rank, np.sum(s > s[:1].max(initial=0.0) * 1e-10)))
            if s.size and s[0] > 0:
                f[j, :keep] = u[:, :keep].T
        out.append(f)
    return out


def rebalance(factors: list[Array]) -> list[Array]:
    """Equalise the norms of each rank-one term across the modes.

    The tensor is unchanged and, by the AM-GM inequality, ``sum_d ||W^(d)||^2``
    can only fall, so it is a free descent step on every penalised objective.
    Without it ALS creeps along the scaling indeterminacy for hundreds of sweeps.
    """
    if len(factors) < 2:
        return factors
    if len(factors) == 2:
        return _balance_matrix(factors)
    norms = np.stack([np.linalg.norm(f, axis=2) for f in factors])  # (D, G, R)
    alive = np.all(norms > 0, axis=0)
    safe = np.where(norms > 0, norms, 1.0)
    target = np.exp(np.mean(np.log(safe), axis=0))
    for d, f in enumerate(factors):
        scale = np.where(alive, target / safe[d], 0.0)
        factors[d] = f * scale[:, :, None]
    return factors


def _balance_matrix(factors: list[Array]) -> list[Array]:
    """Order 2: the factorisation W = A B^T with the least ``||A||^2 + ||B||^2``
    (which is 2 ||W||_*), from the SVD of W computed through QR of A and B."""
    a = np.swapaxes(factors[0], 1, 2)  # (G, I_0, R)
    b = np.swapaxes(factors[1], 1, 2)
    qa, ra = np.linalg.qr(a)
    qb, rb = np.linalg.qr(b)
    u, s, vt = np.linalg.svd(np.matmul(ra, np.swapaxes(rb, 1, 2)))
    root = np.sqrt(s)[:, None, :]
    new_a = np.matmul(qa, u) * root
    new_b = np.matmul(qb, np.swapaxes(vt, 1, 2)) * root
    rank = a.shape[2]
    for d, new in enumerate((new_a, new_b)):
        out = np.zeros_like(factors[d])
        out[:, : new.shape[2], :] = np.swapaxes(new, 1, 2)[:, :rank]
        factors[d] = out
    return factors
