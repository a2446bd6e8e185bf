"""TensorLogisticRegression: gradients, separable data, soft targets, vector case."""

import numpy as np
import pytest
import tme
from sklearn.linear_model import LogisticRegression
from tme import _base
from tme.logistic import softmax_objective


def random_model(rng, shape, k, rank):
    factors = [rng.normal(size=(k, rank, i)) for i in shape]
    return factors, rng.normal(size=k)


@pytest.mark.parametrize("shape", [(5,), (3, 4), (2, 3, 4)])
def test_analytic_gradient_matches_finite_differences(rng, shape):
    n, k, rank, alpha = 30, 3, 2, 0.7
    X = rng.normal(size=(n, *shape))
    unfolded = _base.unfoldings(X.reshape(n, -1), shape)
    targets = rng.dirichlet(np.ones(k), size=n)  # soft targets
    weights = rng.uniform(0.1, 2.0, size=n)
    factors, bias = random_model(rng, shape, k, rank)
    loss, grads, grad_bias = softmax_objective(
        factors, bias, unfolded, targets, weights, alpha
    )
    h = 1e-6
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
        np.testing.assert_allclose(grads[d], numeric, rtol=1e-5, atol=1e-6)
    numeric_b = np.zeros(k)
    for i in range(k):
        e = np.zeros(k)
        e[i] = h
        numeric_b[i] = (
            softmax_objective(factors, bias + e, unfolded, targets, weights, alpha)[0]
            - softmax_objective(factors, bias - e, unfolded, targets, weights, alpha)[0]
        ) / (2 * h)
    np.testing.assert_allclose(grad_bias, numeric_b, rtol=1e-5, atol=1e-6)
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
        assert loss == pytest.approx(expected, rel=1e-12)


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
    np.testing.assert_allclose(proba.sum(axis=1), 1.0, rtol=1e-12)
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
    np.testing.assert_allclose(
        ours.predict_proba(X), ref.predict_proba(X), rtol=1e-5, atol=1e-7
    )


def test_soft_one_hot_targets_equal_labels(rng):
    X = rng.normal(size=(120, 3, 4))
    y = np.argmax(X[:, 0, :3], axis=1)
    labels = tme.TensorLogisticRegression(rank=2, random_state=0).fit(X, y)
    soft = tme.TensorLogisticRegression(rank=2, random_state=0).fit(X, np.eye(3)[y])
    np.testing.assert_array_equal(soft.classes_, [0, 1, 2])
    np.testing.assert_allclose(
        soft.predict_proba(X), labels.predict_proba(X), rtol=1e-10
    )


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
