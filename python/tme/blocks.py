"""Batched building blocks of the CP fits: block features, ridge and softmax blocks,
starts and the second moments of the N-free ridge blocks.

A "group" is one CP weight tensor (an output of a ridge model, a class of the gate,
an expert for one output); factors are stored as in the model file, one array of
shape (G, R, I_d) per mode d. With the other modes fixed, a CP tensor is linear in
its mode-d factor (docs/equations.md, eq. (A)), which turns every block into a ridge
or multinomial-logistic problem on the features computed here.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import LinAlgWarning
from scipy.linalg.blas import dsyrk
from scipy.optimize import minimize

from .algebra import other_modes_khatri_rao

Array = NDArray[np.float64]


def block_features(unfolded: Array, factors: list[Array], mode: int) -> Array:
    """Design rows ``vec(X_n,(d) B^(d))`` for every group: (G, n, I_d * R).

    ``unfolded`` is the (n, I_d, P / I_d) mode-d unfolding of the centred samples.
    Column ``i * R + r`` multiplies ``factors[mode][g, r, i]``.
    """
    return block_features_many(unfolded, [factors], mode)[0]


def block_features_many(
    unfolded: Array, factor_sets: list[list[Array]], mode: int
) -> list[Array]:
    """:func:`block_features` for several sets of groups (ranks may differ) from a
    single GEMM, so the unfolding, the large operand, is read once."""
    n, i_d, q = unfolded.shape
    krs = [other_modes_khatri_rao(f, mode) for f in factor_sets]  # (G, q, R) each
    cols = np.concatenate([np.swapaxes(k, 0, 1).reshape(q, -1) for k in krs], axis=1)
    # (sum G R, n I_d): OpenBLAS runs this product 20-40 % faster than the
    # (n I_d, sum G R) one, and either needs one reordering copy per set
    zt = cols.T @ unfolded.reshape(n * i_d, q).T
    out, start = [], 0
    for k in krs:
        g, _, r = k.shape
        part = zt[start : start + g * r].reshape(g, r, n, i_d).transpose(0, 2, 3, 1)
        out.append(np.ascontiguousarray(part).reshape(g, n, i_d * r))
        start += g * r
    return out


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
    # log-softmax by hand: scipy's version costs more than the rest of a gate step
    shifted = logits - logits.max(axis=1, keepdims=True)
    expd = np.exp(shifted)
    norm = expd.sum(axis=1, keepdims=True)
    logp = shifted - np.log(norm)
    wt = weights[:, None] * targets
    loss = -float(np.sum(wt * logp))
    grad = (expd / norm) * wt.sum(axis=1, keepdims=True) - wt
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
    zt = np.swapaxes(z, 1, 2)

    def fun(theta: Array) -> tuple[float, Array]:
        c = theta[: k * f].reshape(k, f)
        logits = np.matmul(z, c[:, :, None])[:, :, 0].T + theta[k * f :]
        loss, grad = softmax_loss(logits, targets, weights)
        out = np.empty_like(theta)
        gc = out[: k * f].reshape(k, f)
        np.matmul(zt, grad.T[:, :, None], out=gc[:, :, None])
        gc += (2.0 * alpha) * c
        out[k * f :] = grad.sum(axis=0)
        return loss + alpha * float(c.ravel() @ c.ravel()), out

    theta, loss, converged = minimize_lbfgs(
        fun, np.concatenate([coef.ravel(), bias]), maxiter, tol
    )
    return theta[: k * f].reshape(k, f), theta[k * f :].copy(), loss, converged


def minimize_lbfgs(
    fun: Callable[[Array], tuple[float, Array]],
    theta0: Array,
    maxiter: int,
    tol: float,
) -> tuple[Array, float, bool]:
    """L-BFGS from ``theta0``; the start when L-BFGS ends anywhere worse (so a
    block step never lowers its objective). Returns the point, its objective and
    whether L-BFGS stopped before ``maxiter``."""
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
        return res.x, float(res.fun), res.nit < maxiter
    return theta0, f0, res.nit < maxiter


def samples_form(unfolded: Array, groups: int, rank: int) -> bool:
    """Whether a softmax block of ``groups`` CP tensors of rank ``rank`` reads less
    memory from the samples themselves than from its features (A): the features
    hold ``groups * rank`` columns per row of the mode-d unfolding, the samples
    ``P / I_d``. Each L-BFGS evaluation is one pass over either, memory-bound."""
    return groups * rank > unfolded.shape[2]


def softmax_block_samples(
    unfolded: Array,
    factors: list[Array],
    mode: int,
    bias: Array,
    targets: Array,
    weights: Array,
    alpha: float,
    maxiter: int,
    tol: float,
) -> tuple[Array, Array, float, bool, Array]:
    """:func:`softmax_block` on the samples instead of the features: the same
    objective and gradient (eq. (C)), never the (K, n, I_d R) features.

    Logits ``a_nk = b_k + <X_n,(d), C_k B_k^T>``, one GEMM with the (n, P)
    unfolding; the gradient ``(sum_n g_nk X_n,(d)) B_k``, one more. Warm-started
    from ``factors[mode]``. Returns (coef (K, I_d R) in the column order of
    :func:`block_features`, bias, loss, converged, logits (n, K)).
    """
    n, i_d, q = unfolded.shape
    samples = unfolded.reshape(n, i_d * q)
    kr = other_modes_khatri_rao(factors, mode)  # (K, q, R)
    krt = np.swapaxes(kr, 1, 2)
    k, _, r = kr.shape
    f = i_d * r

    def dense(theta: Array) -> Array:
        # column (i, q) of the unfolding times C_k[i, :] . B_k[q, :]
        return np.matmul(theta[: k * f].reshape(k, i_d, r), krt).reshape(k, -1)

    def fun(theta: Array) -> tuple[float, Array]:
        c = theta[: k * f]
        logits = samples @ dense(theta).T + theta[k * f :]
        loss, grad = softmax_loss(logits, targets, weights)
        out = np.empty_like(theta)
        moment = (grad.T @ samples).reshape(k, i_d, q)
        out[: k * f] = np.matmul(moment, kr).ravel() + (2.0 * alpha) * c
        out[k * f :] = grad.sum(axis=0)
        return loss + alpha * float(c @ c), out

    coef0 = np.swapaxes(factors[mode], 1, 2).reshape(k, -1)
    theta, loss, converged = minimize_lbfgs(
        fun, np.concatenate([coef0.ravel(), bias]), maxiter, tol
    )
    logits = samples @ dense(theta).T + theta[k * f :]
    return theta[: k * f].reshape(k, f), theta[k * f :].copy(), loss, converged, logits


def cross_moment_start(
    Xc: Array,
    targets: Array,
    weights: Array,
    shape: tuple[int, ...],
    rank: int,
    rng: np.random.Generator,
) -> list[Array]:
    """:func:`init_factors` from the weighted, centred cross-moments of the samples
    and each group's target: ``sum_n w_gn (t_gn - tbar_g) Xc_n`` (G, *shape).

    ``targets`` is (G, n); ``weights`` is (G, n) or (n,).
    """
    w = np.broadcast_to(weights, targets.shape)
    mass = np.maximum(w.sum(axis=1), 1e-300)
    t_mean = np.sum(w * targets, axis=1) / mass
    cross = ((targets - t_mean[:, None]) * w) @ Xc
    return init_factors(cross.reshape(-1, *shape), rank, rng)


def init_factors(cross: Array, rank: int, rng: np.random.Generator) -> list[Array]:
    """Data-driven start for CP factors: per group and mode, the leading ``rank``
    left singular vectors of the unfolded cross-moment tensor (G, I_0, ..., I_D-1),
    padded with random unit vectors where the tensor has fewer directions.

    Returns one (G, rank, I_d) array per mode.
    """
    if not np.all(np.isfinite(cross)):
        raise ValueError(
            "the inputs are too large: the weighted cross-moments of X and the "
            "targets overflowed float64; rescale X, y or sample_weight"
        )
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


class Moments:
    """Weighted second moments of the centred samples and outputs, one set per
    weight vector: the N-free form of the ridge blocks (docs/equations.md, eq. (B'')).

    With ``z_n = T x_n`` (the design rows of (A) are linear in the sample), every
    quantity a block needs is a contraction of these moments with the Khatri-Rao
    product of the other modes, so a sweep costs nothing in N once the moments are
    built (``S * n * P^2`` multiply-adds).

    Parameters
    ----------
    Xc : (n, P) centred samples
    Y : (n, J) outputs
    weights : (S, n) non-negative weights, one row per moment set
    shape : the tensor shape of a sample
    """

    def __init__(self, Xc: Array, Y: Array, weights: Array, shape: tuple[int, ...]):
        self.shape = shape
        mass = weights.sum(axis=1)
        self.mass = mass
        safe = np.where(mass > 0, mass, 1.0)[:, None]
        self.xbar = weights @ Xc / safe  # (S, P)
        self.ybar = weights @ Y / safe  # (S, J)
        s, p = self.xbar.shape
        self.cxx = np.empty((s, p, p))
        self.cyx = np.empty((s, p, Y.shape[1]))
        self.cyy = np.empty((s, Y.shape[1], Y.shape[1]))
        n = Xc.shape[0]
        # Blocks of rows small enough to stay in cache between centring them and
        # their rank-update: one pass over the samples per set, linear in N.
        rows = max(1, min(n, max(256, 2**18 // max(p, 1))))
        buf = np.empty((rows, p))
        for i in range(s):
            root = np.sqrt(weights[i])[:, None]
            ys = (Y - self.ybar[i]) * root
            upper = np.zeros((p, p), order="F")
            cyx = np.zeros((p, Y.shape[1]))
            for a in range(0, n, rows):
                b = min(a + rows, n)
                xs = buf[: b - a]
                np.subtract(Xc[a:b], self.xbar[i], out=xs)
                xs *= root[a:b]
                # symmetric rank update: half the work of a GEMM (upper triangle)
                upper = dsyrk(1.0, xs.T, beta=1.0, c=upper, overwrite_c=1)
                cyx += xs.T @ ys[a:b]
            self.cxx[i] = upper + np.triu(upper, 1).T
            self.cyx[i] = cyx
            self.cyy[i] = ys.T @ ys
        flat = np.arange(p).reshape(shape)
        self._perm = [np.moveaxis(flat, d, 0).reshape(-1) for d in range(len(shape))]
        self._cxx_mode: dict[int, Array] = {}

    def _unfolded_cxx(self, mode: int) -> Array:
        """cxx with rows and columns in mode-``mode`` unfolding order (cached)."""
        if mode not in self._cxx_mode:
            perm = self._perm[mode]
            self._cxx_mode[mode] = np.ascontiguousarray(self.cxx[:, perm][:, :, perm])
        return self._cxx_mode[mode]

    def ridge_block(
        self,
        moment_set: Array,
        factors: list[Array],
        mode: int,
        *,
        output_mix: Array,
        input_offset: Array | None,
        target_offset: Array | None,
        alpha: float,
    ) -> tuple[Array, Array, Array]:
        """Exact weighted ridge block of (B) for G groups, from the moments.

        Group g uses the moments of set ``moment_set[g]`` and the target
        ``t = Y output_mix_g - Xc input_offset_g + target_offset_g``
        (``output_mix``: (G, J); ``input_offset``: (G, P) in natural order, or
        None; ``target_offset``: (G,) or None), a form that covers both a plain
        output (a one-hot ``output_mix``) and the precision-corrected target of
        the TME expert step (E). Returns (coef (G, F), intercept (G,), weighted sum
        of squared residuals (G,)).
        """
        which, u, v, c = moment_set, output_mix, input_offset, target_offset
        i_d = self.shape[mode]
        kr = other_modes_khatri_rao(factors, mode)  # (G, Q, R)
        g, q, r = kr.shape
        f = i_d * r
        p = i_d * q
        cxx = self._unfolded_cxx(mode)  # (S, P, P) in unfolding order
        perm = self._perm[mode]
        vd = None if v is None else v[:, perm]
        gram = np.empty((g, f, f))
        cv = np.zeros((g, p))
        # One GEMM per moment set over all of its groups: gram = T C T^T with
        # T x = vec(X_(d) B), i.e. both Q indices of C contracted with B.
        for s in np.unique(which):
            idx = np.flatnonzero(which == s)
            krs = kr[idx]  # (Gs, Q, R)
            t1 = cxx[s].reshape(p * i_d, q) @ np.swapaxes(krs, 0, 1).reshape(q, -1)
            t1 = t1.reshape(i_d, q, i_d, len(idx), r).transpose(3, 0, 2, 4, 1)
            t2 = np.matmul(t1.reshape(len(idx), -1, q), krs)  # (Gs, I*I*R, R)
            t2 = t2.reshape(len(idx), i_d, i_d, r, r).transpose(0, 1, 4, 2, 3)
            gram[idx] = t2.reshape(len(idx), f, f)
            if vd is not None:
                cv[idx] = vd[idx] @ cxx[s]  # C is symmetric
        # cross moment of the design with the target: T (Cyx u - C v)
        cvec = np.einsum("gpj,gj->gp", self.cyx[which], u)[:, perm]
        tbar = np.einsum("gj,gj->g", self.ybar[which], u)
        stt = np.einsum("gj,gjk,gk->g", u, self.cyy[which], u)
        if vd is not None:
            cyxu = cvec
            cvec = cvec - cv
            tbar = tbar - np.einsum("gp,gp->g", self.xbar[which], v)
            stt = stt - 2 * np.einsum("gp,gp->g", cyxu, vd)
            stt = stt + np.einsum("gp,gp->g", cv, vd)
        if c is not None:
            tbar = tbar + c
        rhs = np.matmul(cvec.reshape(g, i_d, q), kr).reshape(g, f)
        xbar = self.xbar[which][:, perm]
        zbar = np.matmul(xbar.reshape(g, i_d, q), kr).reshape(g, f)
        lhs = gram.copy()
        lhs[:, np.arange(f), np.arange(f)] += alpha
        coef = _solve_spd(lhs, rhs)
        sse = stt - 2 * np.einsum("gf,gf->g", coef, rhs)
        sse += np.einsum("gf,gfh,gh->g", coef, gram, coef)
        return coef, tbar - np.einsum("gf,gf->g", zbar, coef), np.maximum(sse, 0.0)

    def residual_scatter(self, which: int, weights: Array, bias: Array) -> Array:
        """sum_n h_n r_n r_n^T for r = y - bias - W x with dense W (J, P)."""
        cw = self.cyx[which].T @ weights.T  # (J, J): Cyx^T W^T
        wcw = weights @ self.cxx[which] @ weights.T
        mean = self.ybar[which] - bias - weights @ self.xbar[which]
        scatter = self.cyy[which] - cw - cw.T + wcw
        return scatter + self.mass[which] * np.outer(mean, mean)


def use_moments(shape: tuple[int, ...], rank: int, groups: int) -> bool:
    """Whether the N-free moment form of the ridge blocks is the cheaper one.

    Building the moments costs ``n P^2`` per weight set and makes every later
    sweep free; the direct form costs ``n sum_d (I_d R)^2`` per group and sweep.
    The moments win when P is small and there are several groups (outputs) or
    sweeps; their P x P memory caps P.
    """
    p = int(np.prod(shape))
    direct = groups * sum((i * rank) ** 2 for i in shape)
    return len(shape) >= 2 and p <= 1024 and p * p <= 10 * direct
