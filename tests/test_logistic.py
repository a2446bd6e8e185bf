"""TensorLogisticRegression: gradients, separable data, soft targets, vector case."""

import numpy as np
import pytest
import tme
from _tolerance import (
    abs_dense,
    central_difference_bound,
    gamma,
    softmax_loss_error,
)
from scipy.special import softmax
from sklearn.linear_model import LogisticRegression
from tme import algebra, blocks
from tme.logistic import softmax_objective


def random_model(rng, shape, k, rank):
    factors = [rng.normal(size=(k, rank, i)) for i in shape]
    return factors, rng.normal(size=k)


@pytest.mark.parametrize("shape", [(5,), (3, 4), (2, 3, 4)])
def test_analytic_gradient_matches_finite_differences(rng, shape):
    n, k, rank, alpha = 30, 3, 2, 0.7
    X = rng.normal(size=(n, *shape))
    unfolded = algebra.unfoldings(X.reshape(n, -1), shape)
    targets = rng.dirichlet(np.ones(k), size=n)  # soft targets
    weights = rng.uniform(0.1, 2.0, size=n)
    factors, bias = random_model(rng, shape, k, rank)
    loss, grads, grad_bias = softmax_objective(
        factors, bias, unfolded, targets, weights, alpha
    )
    h = 1e-6
    # derived bound: truncation, rounding of the losses, of the step and of the
    # analytic gradient (_tolerance.central_difference_bound)
    err = softmax_loss_error(X, factors, bias, targets, weights, alpha)
    p = X[0].size
    m = n + p + len(shape) + rank + k + 3
    a_max = float(np.max(np.abs(X.reshape(n, -1)) @ abs_dense(factors).T + abs(bias)))
    for d in range(len(shape)):
        numeric = np.zeros_like(factors[d])
        for idx in np.ndindex(*factors[d].shape):
            plus = [f.copy() for f in factors]
            minus = [f.copy() for f in factors]
            plus[d][idx] += h
            minus[d][idx] -= h
            numeric[idx] = (
                softmax_objective(plus, bias, unfolded, targets, weights, alpha)[0]
                - softmax_objective(minus, bias, unfolded, targets, weights, alpha)[0]
            ) / (2 * h)
        v = np.abs(blocks.block_features(unfolded[d], factors, d))  # (K, n, I_d R)
        v = v.reshape(k, n, -1, rank).transpose(0, 3, 2, 1)  # (K, R, I_d, n)
        tol = central_difference_bound(
            v**3 @ weights, v @ weights, err, h, factors[d], grads[d], m, a_max
        )
        assert np.all(np.abs(grads[d] - numeric) <= tol), np.max(
            np.abs(grads[d] - numeric) / tol
        )
    numeric_b = np.zeros(k)
    for i in range(k):
        e = np.zeros(k)
        e[i] = h
        numeric_b[i] = (
            softmax_objective(factors, bias + e, unfolded, targets, weights, alpha)[0]
            - softmax_objective(factors, bias - e, unfolded, targets, weights, alpha)[0]
        ) / (2 * h)
    w = weights.sum()
    tol = central_difference_bound(w, w, err, h, bias, grad_bias, m, a_max)
    assert np.all(np.abs(grad_bias - numeric_b) <= tol)
    # the documented objective: weighted cross-entropy + alpha * squared norms
    dense = [
        np.einsum("ri,rj->ij", *(f[c] for f in factors)) if len(shape) == 2 else None
        for c in range(k)
    ]
    if len(shape) == 2:
        logits = (
            np.stack([X.reshape(n, -1) @ dense[c].reshape(-1) for c in range(k)], 1)
            + bias
        )
        logp = logits - np.logaddexp.reduce(logits, axis=1, keepdims=True)
        expected = -np.sum(weights[:, None] * targets * logp) + alpha * sum(
            np.sum(f**2) for f in factors
        )
        # two evaluations of the loss, each within softmax_loss_error
        assert loss == pytest.approx(expected, abs=2 * err)


def test_separable_tensor_classes_are_classified_correctly(rng):
    n, shape = 300, (6, 8)
    X = rng.normal(size=(n, *shape))
    pattern = np.outer(np.hanning(6), np.ones(8))
    score = X.reshape(n, -1) @ pattern.reshape(-1)
    y = np.where(score > 0.5, "high", np.where(score < -0.5, "low", "mid"))
    clf = tme.TensorLogisticRegression(rank=1, alpha=1e-3, random_state=0).fit(X, y)
    assert list(clf.classes_) == ["high", "low", "mid"]
    assert clf.score(X, y) > 0.97
    proba = clf.predict_proba(X)
    # K quotients e_k / sum e, then summed: 2K + 1 roundings
    np.testing.assert_allclose(proba.sum(axis=1), 1.0, rtol=gamma(2 * 3 + 1))
    assert clf.decision_function(X).shape == (n, 3)
    binary = (score > 0).astype(int)
    clf2 = tme.TensorLogisticRegression(alpha=1e-4, random_state=0).fit(X, binary)
    assert clf2.score(X, binary) == 1.0
    assert clf2.decision_function(X).shape == (n,)
    np.testing.assert_array_equal(clf2.decision_function(X) > 0, clf2.predict(X) == 1)


def test_order_one_equals_multinomial_logistic_regression(rng):
    n, p, alpha = 200, 5, 0.05
    X = rng.normal(size=(n, p))
    y = np.argmax(X[:, :3] + 0.5 * rng.normal(size=(n, 3)), axis=1)
    ours = tme.TensorLogisticRegression(alpha=alpha, tol=1e-10).fit(X, y)
    # sklearn minimises C * sum(logloss) + 0.5 * sum_k ||w_k||^2, so C = 1 / (2 alpha)
    ref = LogisticRegression(C=1 / (2 * alpha), tol=1e-12, max_iter=10_000).fit(X, y)
    # Two optimisers stopped near one strictly convex minimum: |theta_a - theta_b|
    # <= (|grad_a| + |grad_b|) / mu, mu the least Hessian eigenvalue off the
    # softmax's shift direction (first order: the points are close), the gradients
    # computed here (plus their rounding); then |dp_nk| <= |x~_n| |dtheta| / 2.
    xt = np.c_[X, np.ones(n)]
    t = np.eye(3)[y]

    def gradient(coef, intercept):
        prob = softmax(X @ coef.T + intercept, axis=1)
        g = np.c_[(prob - t).T @ X + 2 * alpha * coef, (prob - t).sum(axis=0)]
        terms = np.abs(prob - t).T @ np.abs(xt)
        terms[:, :p] += 2 * alpha * np.abs(coef)
        return float(np.linalg.norm(g) + gamma(n + p + 6) * np.linalg.norm(terms))

    prob = ours.predict_proba(X)
    hess = np.zeros((3 * (p + 1), 3 * (p + 1)))
    for i in range(n):
        curvature = np.diag(prob[i]) - np.outer(prob[i], prob[i])
        hess += np.kron(curvature, np.outer(xt[i], xt[i]))
    hess += np.kron(np.eye(3), np.diag(np.r_[np.full(p, 2 * alpha), 0.0]))
    shift = np.kron(np.ones(3), np.r_[np.zeros(p), 1.0]) / np.sqrt(3)
    mu = np.linalg.eigvalsh(hess + np.trace(hess) * np.outer(shift, shift))[0]
    dist = (
        gradient(ours.coef_, ours.intercept_) + gradient(ref.coef_, ref.intercept_)
    ) / mu
    bound = 0.5 * np.linalg.norm(xt, axis=1)[:, None] * dist + 2 * gamma(p + 8)
    assert np.all(np.abs(prob - ref.predict_proba(X)) <= bound)


def test_soft_one_hot_targets_equal_labels(rng):
    X = rng.normal(size=(120, 3, 4))
    y = np.argmax(X[:, 0, :3], axis=1)
    labels = tme.TensorLogisticRegression(rank=2, random_state=0).fit(X, y)
    soft = tme.TensorLogisticRegression(rank=2, random_state=0).fit(X, np.eye(3)[y])
    np.testing.assert_array_equal(soft.classes_, [0, 1, 2])
    # labels are made one-hot before the fit: the same computation, the same bits
    np.testing.assert_array_equal(soft.predict_proba(X), labels.predict_proba(X))


def test_soft_targets_are_matched_in_the_limit(rng):
    """With little penalty, fitted probabilities approach smooth soft targets."""
    X = rng.normal(size=(400, 2, 3))
    logits = np.stack([X[:, 0, 0] + X[:, 1, 2], -X[:, 0, 1], np.zeros(400)], axis=1)
    targets = np.exp(logits) / np.exp(logits).sum(axis=1, keepdims=True)
    clf = tme.TensorLogisticRegression(
        rank=2, alpha=1e-6, tol=1e-8, random_state=0
    ).fit(X, targets)
    np.testing.assert_allclose(clf.predict_proba(X), targets, atol=2e-3)


def test_bad_targets(rng):
    X = rng.normal(size=(20, 3, 4))
    with pytest.raises(ValueError, match="rows summing to 1"):
        tme.TensorLogisticRegression().fit(X, np.full((20, 3), 0.5))
    with pytest.raises(ValueError, match="found 1 class"):
        tme.TensorLogisticRegression().fit(X, np.zeros(20))
    with pytest.raises(ValueError, match="Unknown label type"):
        tme.TensorLogisticRegression().fit(X, rng.normal(size=20))
    with pytest.raises(ValueError, match=r"tol must be a finite number > 0\.0"):
        tme.TensorLogisticRegression(tol=0).fit(X, np.arange(20) % 2)
