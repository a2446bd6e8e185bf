"""Tolerances derived from the problem, not from what one machine printed.

Two floating-point computations of the same quantity (two algorithms, two BLAS
kernels, the Rust core against NumPy) agree to a bound made of: how many terms each
result sums (:func:`gamma`), how much the result amplifies those rounding errors (a
condition number, computed in the test from the system actually solved) and how many
times the error is made again (block solves, sweeps, iterations). The bounds are the
standard ones of N. J. Higham, *Accuracy and Stability of Numerical Algorithms*, 2nd
ed., SIAM 2002: a sum or dot product of m terms errs by at most ``gamma(m)`` times the
sum of the absolute values of its terms (eq. 3.5, whatever order or blocking a BLAS
kernel uses), ``gamma(a) + gamma(b) + gamma(a) gamma(b) <= gamma(a + b)`` (Lemma
3.3), and a linear system solved by a backward-stable method has the normwise forward
error of :func:`solve_bound` (Theorem 7.2).
"""

from __future__ import annotations

import numpy as np
from tme import algebra, blocks

EPS = float(np.finfo(np.float64).eps)
#: Unit roundoff of float64 (round to nearest).
U = EPS / 2
#: Unit roundoff of float32.
U32 = float(np.finfo(np.float32).eps) / 2


def gamma(m: int, u: float = U) -> float:
    """Higham's gamma_m = m u / (1 - m u): relative error bound of m roundings."""
    if m * u >= 0.5:
        raise ValueError(f"gamma({m}) is meaningless at unit roundoff {u}")
    return m * u / (1 - m * u)


def solve_bound(cond: float, m: int) -> float:
    """Normwise relative forward error of x solving A x = b, when A and b carry
    relative errors of at most gamma(m) (formed from sums of m terms, then solved
    backward-stably): 2 cond e / (1 - cond e), e = gamma(m) (Higham Thm 7.2)."""
    e = cond * gamma(m)
    if e >= 0.5:
        raise ValueError(f"cond {cond:.3g} x gamma({m}) = {e:.3g}: no accuracy left")
    return 2 * e / (1 - e)


def ridge_cond(unfolded: list, factors: list, weights, alpha: float) -> float:
    """Largest 2-norm condition number of the ridge blocks of an ALS sweep at
    ``factors``: the weighted, centred normal matrices ``Z^T W Z + alpha I`` that
    :func:`tme.blocks.ridge_block` solves, for every group (G) and mode.

    ``weights`` is (n,) or (G, n); ``factors`` one (G, R, I_d) array per mode.
    """
    worst = 1.0
    for d in range(len(factors)):
        z = blocks.block_features(unfolded[d], factors, d)  # (G, n, F)
        w = np.broadcast_to(weights, z.shape[:2])
        omega = w / w.sum(axis=1, keepdims=True)
        zc = z - np.einsum("gn,gnf->gf", omega, z)[:, None, :]
        lhs = np.einsum("gnf,gn,gnh->gfh", zc, w, zc)
        lhs = lhs + alpha * np.eye(z.shape[2])
        worst = max(worst, float(np.max(np.linalg.cond(lhs))))
    return worst


def assert_normwise(actual, desired, bound: float, what: str = "") -> None:
    """``||actual - desired||_F <= bound ||desired||_F``: the form every normwise
    bound takes (a normwise bound says nothing about an entry much smaller than the
    others, so elementwise rtol would be a stronger claim than was derived)."""
    actual, desired = np.asarray(actual), np.asarray(desired)
    assert actual.shape == desired.shape, (what, actual.shape, desired.shape)
    err = float(np.linalg.norm(actual - desired))
    scale = float(np.linalg.norm(desired))
    assert err <= bound * scale, (
        f"{what}: ||actual - desired|| / ||desired|| = {err / scale:.3g} exceeds the "
        f"derived bound {bound:.3g}"
    )


def abs_dense(factors: list) -> np.ndarray:
    """``sum_r prod_d |a_r^(d)|`` folded like the dense weights (G, P): the sum of
    the absolute values of the terms of every dense weight, which bounds its
    folding error and, with |x|, that of every inner product taken with it."""
    return algebra.dense_weights([np.abs(f) for f in factors])


def _linear_error(factors: list, bias, x, mean, x_err: float = 0.0) -> np.ndarray:
    """Absolute error bound of one evaluation of ``<W_g, x_n - mean> + b_g`` (n, G),
    W folded from CP factors: every evaluation in the project computes it as either
    ``W (x - mean) + b`` or ``W x + (b - W mean)`` from weights folded in any order,
    so each errs by at most gamma(P + D + R + 2) (|W| (|x| + |mean|) + |b|)."""
    p = x.shape[1]
    d, r = len(factors), factors[0].shape[1]
    wabs = abs_dense(factors).T
    terms = (np.abs(x) + np.abs(mean)) @ wabs + np.abs(bias)
    return gamma(p + d + r + 2) * terms + x_err * (np.abs(x) @ wabs)


def _softmax_error(logits, logit_err, k: int):
    """Probabilities g (n, K) and the absolute error bound of one evaluation of
    softmax(a) from logits with absolute errors ``logit_err`` (first order):
    dg_k = g_k ((1 - g_k) da_k - sum_{l != k} g_l da_l), plus the roundings of
    a_k - max (u |a_k - max| in the exponent), of exp, of the sum and division."""
    shifted = logits - logits.max(axis=1, keepdims=True)
    g = np.exp(shifted)
    g /= g.sum(axis=1, keepdims=True)
    weighted = np.sum(g * logit_err, axis=1, keepdims=True)
    spread = (1 - g) * logit_err + (weighted - g * logit_err)
    own = U * (np.abs(shifted) + np.sum(g * np.abs(shifted), axis=1, keepdims=True))
    return g, g * (spread + own + gamma(k + 3))


def forward_bounds(model, X, x_err: float = 0.0) -> dict[str, np.ndarray]:
    """Elementwise bounds on the difference of any two evaluations of the forward
    pass of a model file (the Rust core, the estimator, :func:`tme.reference_forward`).

    Each evaluation errs by at most the first-order bound below, from the sizes and
    the absolute values of the terms it sums; two of them differ by at most twice
    that. Keys as :func:`tme.reference_forward`: "gate", "experts", "prediction",
    "covariance" (those the model's kind has). ``x_err``: a relative error of the
    samples themselves in either evaluation (e.g. U32 when one gets them rounded
    to float32).
    """
    from tme.io import read_model

    m = read_model(model)
    p = int(np.prod(m.input_shape))
    x = np.asarray(X, dtype=np.float64).reshape(-1, p)
    mean = m.input_mean.reshape(-1)
    xc = x - mean
    out: dict[str, np.ndarray] = {}
    k = m.n_experts
    if m.kind in ("tme", "tlr"):
        gf, gb = m.factors("gate"), m.tensors["gate.bias"]
        logits = xc @ algebra.dense_weights(gf).T + gb
        g, g_err = _softmax_error(logits, _linear_error(gf, gb, x, mean, x_err), k)
        out["gate"] = g_err
    if m.kind in ("tme", "trr"):
        mus, mu_err = [], []
        for e in range(k):
            ef, eb = m.factors(f"expert.{e}"), m.tensors[f"expert.{e}.bias"]
            mus.append(xc @ algebra.dense_weights(ef).T + eb)
            mu_err.append(_linear_error(ef, eb, x, mean, x_err))
        mu, mu_e = np.stack(mus, axis=1), np.stack(mu_err, axis=1)  # (n, K, J)
        out["experts"] = mu_e
    if m.kind == "tlr":
        out["prediction"] = out["gate"]
    elif m.kind == "trr":
        out["prediction"] = out["experts"][:, 0]
    else:
        y = np.einsum("nk,nkj->nj", g, mu)
        out["prediction"] = (
            np.einsum("nk,nkj->nj", g_err, np.abs(mu))
            + np.einsum("nk,nkj->nj", g, mu_e)
            + gamma(k + 1) * np.einsum("nk,nkj->nj", g, np.abs(mu))
        )
        cov = np.stack([m.tensors[f"expert.{e}.covariance"] for e in range(k)])
        dev = np.abs(mu - y[:, None, :])  # |mu_k - y|
        spread = np.abs(cov)[None] + dev[:, :, :, None] * dev[:, :, None, :]
        # first order: dC = sum_k dg_k (S_k + d_k d_k^T) + g_k (dmu_k d_k^T + d_k
        # dmu_k^T) (the terms in dy cancel as sum_k g_k d_k = 0), plus the rounding
        # of either form, sum_k g_k (S_k + mu_k mu_k^T) - y y^T or the stable one
        big = np.abs(mu)
        second = np.abs(cov)[None] + big[:, :, :, None] * big[:, :, None, :]
        out["covariance"] = (
            np.einsum("nk,nkij->nij", g_err, spread)
            + np.einsum("nk,nki,nkj->nij", g, mu_e, dev)
            + np.einsum("nk,nki,nkj->nij", g, dev, mu_e)
            + gamma(k + 4)
            * (
                np.einsum("nk,nkij->nij", g, second)
                + np.abs(y)[:, :, None] * np.abs(y)[:, None, :]
                + np.einsum("nk,nkij->nij", g, spread)
            )
        )
    return {key: 2 * value for key, value in out.items()}


def unfold(X, shape):
    """Centred mode-d unfoldings of samples X (n, *shape), as the fits build them."""
    flat = np.asarray(X, dtype=np.float64).reshape(len(X), -1)
    return algebra.unfoldings(flat - flat.mean(axis=0), shape)


def _log_gate(model, X) -> np.ndarray:
    """log g_k(x_n) (n, K) of a fitted mixture, from its logits (no log of 0)."""
    from scipy.special import log_softmax
    from tme.io import read_model

    m = read_model(model.to_bytes())
    x = np.asarray(X, dtype=np.float64).reshape(len(X), -1)
    xc = x - m.input_mean.reshape(-1)
    gf, gb = m.factors("gate"), m.tensors["gate.bias"]
    return log_softmax(xc @ algebra.dense_weights(gf).T + gb, axis=1)


def responsibilities(model, X, Y) -> np.ndarray:
    """E-step responsibilities (n, K) of a fitted TensorMixtureOfExperts, from its
    public attributes: the weights of its experts' ridge blocks."""
    from scipy.special import softmax

    Y = np.asarray(Y, dtype=np.float64).reshape(len(X), -1)
    mu = model.predict_experts(X)
    log_joint = _log_gate(model, X)
    for k, cov in enumerate(model.covariances_):
        chol = np.linalg.cholesky(cov)
        r = np.linalg.solve(chol, (Y - mu[:, k]).T)
        log_joint[:, k] -= 0.5 * np.sum(r * r, axis=0) + np.log(np.diag(chol)).sum()
    return softmax(log_joint, axis=1)


def residual_cond(Y, mu, resp) -> float:
    """Worst amplification of relative errors in the expert means by the residuals
    ``y - mu_k`` that the E-step and the covariances are built from:
    max_k ||sqrt(resp_k) (|Y| + |mu_k|)||_F / ||sqrt(resp_k) (Y - mu_k)||_F."""
    Y = np.asarray(Y, dtype=np.float64).reshape(len(mu), -1)
    root = np.sqrt(resp)[:, :, None]  # (n, K, 1)
    parts = np.linalg.norm(root * (np.abs(Y)[:, None] + np.abs(mu)), axis=(0, 2))
    resid = np.linalg.norm(root * (Y[:, None] - mu), axis=(0, 2))
    return float(np.max(parts / resid))


def linear_cond(X, factors: list, bias, mean=None) -> float:
    """Normwise condition of the predictions ``(X - mean) W^T + b`` (n, G) of CP
    weights with respect to relative errors in (W, b): the ratio of the norm of the
    absolute values of their terms to that of the predictions (1 without
    cancellation). ``mean`` defaults to the samples' mean."""
    flat = np.asarray(X, dtype=np.float64).reshape(len(X), -1)
    xc = flat - (flat.mean(axis=0) if mean is None else np.ravel(mean))
    terms = np.abs(xc) @ abs_dense(factors).T + np.abs(bias)
    pred = xc @ algebra.dense_weights(factors).T + bias
    return float(np.linalg.norm(terms) / np.linalg.norm(pred))


def fold_bounds(factors: list, bias, mean) -> tuple[np.ndarray, np.ndarray]:
    """Bounds on the difference of two foldings of CP factors into dense weights
    (G, P), each with D - 1 products and R - 1 sums per entry (any order), and of two
    evaluations of the raw-input intercepts ``b - W mean`` (G,) from them."""
    d, r = len(factors), factors[0].shape[1]
    wabs = abs_dense(factors)
    p = wabs.shape[1]
    dense = 2 * gamma(d + r) * wabs
    intercept = 2 * gamma(p + d + r + 1) * (np.abs(bias) + wabs @ np.abs(mean))
    return dense, intercept


def ridge_objective(model, X, Y, sample_weight=None) -> float:
    """Penalised objective of a fitted TensorRidge on its training data:
    sum_n s_n ||y_n - f(X_n)||^2 + alpha sum_d ||W^(d)||_F^2 (over outputs)."""
    n = len(X)
    resid = np.asarray(Y, dtype=np.float64).reshape(n, -1) - model.predict(X).reshape(
        n, -1
    )
    s = np.ones(n) if sample_weight is None else np.asarray(sample_weight)
    penalty = model.alpha * float(np.sum(algebra.factor_norms_sq(model.factors_)))
    return float(np.sum(s[:, None] * resid**2)) + penalty


def als_stop_bound(n_a: int, n_b: int, d: int, tol: float, objective: float) -> float:
    """Bound on ||f_a - f_b|| (training predictions, weighted norm) of two ALS fits of
    the same problem that stopped after n_a and n_b sweeps (rounding aside).

    Each block solve exactly minimises a quadratic whose Hessian dominates the
    weighted Gram matrix of the fitted values, so it lowers the objective by at
    least ||delta f||_W^2; a sweep of d blocks moves f by at most sqrt(d times its
    decrease). The stopping rule bounds the decrease of the sweeps run by one fit
    and not the other by tol * objective each (the final sweeps of ALS decrease
    geometrically)."""
    return abs(n_a - n_b) * float(np.sqrt(d * tol * objective))


def softmax_loss_error(X, factors: list, bias, targets, weights, alpha: float):
    """Absolute error bound of one evaluation of the penalised weighted
    cross-entropy of a CP softmax model at samples X (n, P), taken as they are:
    the logits err by gamma(P + D + R + 2) times their terms' absolute sum, which
    moves the loss by at most 2 w_n max_k |da_nk| (its gradient in a_n is p - t);
    the log-softmax and the sums add gamma(K + n + 3) times the loss's terms."""
    x = np.asarray(X, dtype=np.float64).reshape(len(X), -1)
    k, r = factors[0].shape[:2]
    d, p, n = len(factors), x.shape[1], len(x)
    logits = x @ algebra.dense_weights(factors).T + bias
    da = gamma(p + d + r + 2) * (np.abs(x) @ abs_dense(factors).T + np.abs(bias))
    shifted = logits - logits.max(axis=1, keepdims=True)
    logp = shifted - np.log(np.exp(shifted).sum(axis=1, keepdims=True))
    terms = np.abs(targets) * (np.abs(logp) + np.abs(shifted))
    penalty = alpha * float(np.sum(algebra.factor_norms_sq(factors)))
    return float(
        np.sum(weights * (2 * da.max(axis=1) + gamma(k + n + 3) * terms.sum(axis=1)))
        + gamma(d * k * r * max(f.shape[2] for f in factors)) * penalty
    )


#: max |p (1 - p) (1 - 2 p)| over p in [0, 1]: the third derivative of the
#: log-sum-exp along one logit, per unit of that logit cubed.
LSE_THIRD = 1 / (6 * np.sqrt(3))


def central_difference_bound(sum_v3, sum_v, loss_err, h, theta, grad, m, a_max):
    """|(f(t + h) - f(t - h)) / 2h - f'(t)| plus the rounding of f' itself, for a
    softmax loss whose logits move linearly in t (a CP model is linear in each
    factor entry; |v_n| is the move of sample n's logit per unit of t):
    truncation h^2 / 6 * LSE_THIRD * sum_n w_n |v_n|^3, rounding of the two losses
    loss_err / h, the step actually taken (t + h rounds) |f'| u (|t| + h) / h, and
    the analytic gradient sum_n w_n (p_n - t_n) v_n + 2 alpha t, whose m roundings
    and probabilities (off by 2 gamma(m) a_max, a_max the largest absolute sum of
    a logit's terms) cost gamma(m) (sum_n w_n |v_n| (1 + 2 a_max) + |f'|)."""
    return (
        h**2 / 6 * LSE_THIRD * sum_v3
        + loss_err / h
        + np.abs(grad) * U * (np.abs(theta) + h) / h
        + gamma(m) * (sum_v * (1 + 2 * a_max) + np.abs(grad))
    )


def assert_within(actual, desired, bound, what: str = "") -> None:
    """Elementwise ``|actual - desired| <= bound`` (bound broadcast), the form of the
    bounds derived entry by entry from the absolute values of the summed terms."""
    err = np.abs(np.asarray(actual) - np.asarray(desired))
    ok = err <= bound
    assert np.all(ok), (
        f"{what}: {np.size(ok) - np.count_nonzero(ok)} entries exceed the derived "
        f"bound; max |error| / bound = {np.max(err / bound):.3g}"
    )


def mixture_loglik_bound(model, X, Y) -> float:
    """Bound on the difference of two evaluations of a fitted mixture's
    log-likelihood sum_n log sum_k g_k(x_n) N(y_n | mu_k(x_n), S_k), first order.

    Per sample: the log-gate is off by 2 max_k |da_k| (log-softmax of logits off by
    da, _linear_error); log N by |S^-1 r| |dmu| (means off by dmu) plus the
    roundings of r^T S^-1 r, log det S and the constants, gamma(J^2 + 8) times
    their absolute values (the exponent's absolute error is what a log-density
    carries); the log-sum-exp adds gamma(K + 3) (1 + |l_n|). Twice the sum over n.
    """
    from tme.io import read_model

    m = read_model(model.to_bytes())
    n = len(X)
    x = np.asarray(X, dtype=np.float64).reshape(n, -1)
    mean = m.input_mean.reshape(-1)
    Y = np.asarray(Y, dtype=np.float64).reshape(n, -1)
    j = Y.shape[1]
    gf, gb = m.factors("gate"), m.tensors["gate.bias"]
    da = _linear_error(gf, gb, x, mean).max(axis=1)
    mu = model.predict_experts(X)
    log_gate = _log_gate(model, X)
    terms = np.empty_like(log_gate)
    err = np.empty_like(log_gate)
    for k, cov in enumerate(model.covariances_):
        ef, eb = m.factors(f"expert.{k}"), m.tensors[f"expert.{k}.bias"]
        dmu = _linear_error(ef, eb, x, mean)  # (n, J)
        prec = np.linalg.inv(cov)
        r = Y - mu[:, k]
        quad = np.einsum("ni,ij,nj->n", r, prec, r)
        logdet = np.linalg.slogdet(cov)[1]
        terms[:, k] = log_gate[:, k] - 0.5 * (quad + logdet + j * np.log(2 * np.pi))
        size = 0.5 * (quad + abs(logdet) + j * np.log(2 * np.pi))
        err[:, k] = np.sum(np.abs(r @ prec) * dmu, axis=1) + gamma(j * j + 8) * size
    ll = np.logaddexp.reduce(terms, axis=1)
    per = 2 * da + err.max(axis=1) + gamma(log_gate.shape[1] + 3) * (1 + np.abs(ll))
    return float(2 * np.sum(per))


def butter1_cond(cutoff_hz: float, rate_hz: float) -> tuple[float, float]:
    """Relative condition numbers of b0 = K / (1 + K) and a1 = (K - 1) / (K + 1),
    K = tan(x), x = pi cutoff / rate, with respect to relative errors in x (tan
    amplifies them by 2x / sin 2x): a1 loses digits as K nears 1."""
    x = np.pi * cutoff_hz / rate_hz
    k = np.tan(x)
    tan_cond = 2 * x / np.sin(2 * x)
    return 1 + tan_cond / (1 + k), 1 + tan_cond * 2 * k / abs(1 - k * k)


def lowpass_bound(b0, a1, x, y, db: float = 0.0, da: float = 0.0) -> float:
    """Bound on the difference of two first-order filters y_n = b0 (x_n + x_n-1)
    - a1 y_n-1 (any algebraic form: lfilter's transposed direct form, the core's
    y + b0 ((x - y) + (x' - y))) from the steady state of x_0, with coefficients
    that differ by db and da: each step rounds within gamma(6) of
    |x_n| + |x_n-1| + 3 |y_n-1|, the state in gamma(4) |x_0|, and the recursion
    damps an error by |a1| per step, so errors add up to 1 / (1 - |a1|) times."""
    x, y = np.abs(np.asarray(x)), np.abs(np.asarray(y))
    step = float(np.max(x[1:] + x[:-1] + 3 * y[:-1], initial=0.0))
    coef = 2 * db * float(x.max()) + da * float(y.max())
    per_step = 2 * gamma(6) * step + 2 * gamma(4) * float(x[0].max()) + coef
    return per_step / (1 - abs(a1))
