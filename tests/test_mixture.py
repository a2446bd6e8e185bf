"""TensorMixtureOfExperts: monotone EM, recovery vs the vector ME, robustness."""

import re
import warnings
from functools import reduce

import numpy as np
import pytest
import tme
from _tolerance import (
    assert_normwise,
    assert_within,
    forward_bounds,
    gamma,
    linear_cond,
    mixture_loglik_bound,
    residual_cond,
    responsibilities,
    ridge_cond,
    solve_bound,
    unfold,
)
from conftest import low_rank
from sklearn.exceptions import ConvergenceWarning


def two_expert_data(rng, n=600, shape=(10, 10), noise=0.05, outputs=1):
    """y from a known 2-expert tensor model; gate by a rank-1 pattern."""
    X = rng.normal(size=(n, *shape))
    flat = X.reshape(n, -1)
    gate_w = reduce(np.multiply.outer, [np.hanning(i + 2)[1:-1] for i in shape])
    gate_w = gate_w.reshape(-1)
    side = (flat @ gate_w > 0).astype(int)
    W = np.stack(
        [
            np.stack([low_rank(rng, shape, 2)[0] for _ in range(outputs)])
            for _ in range(2)
        ]
    )  # (K, J, *shape)
    mu = np.einsum("np,kjp->nkj", flat, W.reshape(2, outputs, -1))
    Y = mu[np.arange(n), side]
    Y = Y + noise * Y.std() * rng.normal(size=Y.shape)
    return X, (Y[:, 0] if outputs == 1 else Y), side, W


def test_penalised_log_likelihood_never_decreases(rng):
    X, y, side, _ = two_expert_data(rng, n=300, shape=(6, 7), noise=0.3, outputs=2)
    for init, labels in [("random", None), ("kmeans", None), ("auto", side)]:
        model = tme.TensorMixtureOfExperts(
            n_experts=3,
            gate_rank=2,
            expert_rank=(1, 2, 2),
            init=init,
            max_iter=25,
            tol=0.0,
            random_state=1,
        )
        with warnings.catch_warnings():
            # tol=0 runs all iterations; a third expert for 2-expert data may die
            warnings.simplefilter("ignore", ConvergenceWarning)
            warnings.simplefilter("ignore", tme.CollapsedExpertWarning)
            model.fit(X, y, init_labels=labels)
        ll = model.log_likelihood_
        assert len(ll) == 26
        # generalised EM: every block is a monotone step; allow rounding only
        assert np.all(np.diff(ll) >= -1e-9 * np.abs(ll[1:])), (init, np.diff(ll).min())


def test_tensor_experts_beat_vector_me_on_tensor_data(rng):
    # few samples for the vector model: 130 per expert for 144 features
    X, y, side, W = two_expert_data(rng, n=260, shape=(12, 12), noise=0.1)
    model = tme.TensorMixtureOfExperts(
        n_experts=2, gate_rank=1, expert_rank=2, random_state=0
    ).fit(X, y, init_labels=side)
    vector = tme.TensorMixtureOfExperts(n_experts=2, random_state=0).fit(
        X.reshape(len(X), -1), y, init_labels=side
    )
    assert vector.input_shape_ == (144,)

    def error(m):
        dense = m._expert_weights.reshape(2, 12, 12)  # expert k follows label k
        return np.sqrt(np.mean((dense - W[:, 0]) ** 2))

    assert error(model) < 0.5 * error(vector)
    # and nearly as good as ridge regressions told the true assignments
    oracle = [
        tme.TensorRidge(rank=2).fit(X[side == k], y[side == k]).coef_ for k in (0, 1)
    ]
    oracle_error = np.sqrt(np.mean((np.stack(oracle) - W[:, 0]) ** 2))
    assert error(model) < 1.3 * oracle_error
    # the gate separates the two regimes
    assert np.mean(model.gate_probabilities(X).argmax(axis=1) == side) > 0.95


def test_multi_output_experts_have_their_own_weights(rng):
    """Each output keeps its own factors (a defect of the authors' code)."""
    X, Y, side, W = two_expert_data(rng, n=400, shape=(6, 6), noise=0.05, outputs=2)
    model = tme.TensorMixtureOfExperts(n_experts=2, expert_rank=2, random_state=0).fit(
        X, Y, init_labels=side
    )
    dense = model._expert_weights.reshape(2, 2, 6, 6)
    np.testing.assert_allclose(dense, W, atol=0.1 * np.abs(W).max())
    assert model.predict(X).shape == (400, 2)
    assert model.score(X, Y) > 0.95


def test_reproducible_with_random_state(rng):
    X, y, _, _ = two_expert_data(rng, n=200, shape=(5, 5))
    kw = dict(n_experts=2, expert_rank=2, n_init=2, max_iter=20, random_state=7)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        a = tme.TensorMixtureOfExperts(**kw).fit(X, y)
        b = tme.TensorMixtureOfExperts(**kw).fit(X, y)
        c = tme.TensorMixtureOfExperts(
            **{**kw, "random_state": 8, "init": "random"}
        ).fit(X, y)
    np.testing.assert_array_equal(a.predict(X), b.predict(X))
    np.testing.assert_array_equal(a.log_likelihood_, b.log_likelihood_)
    # "auto" takes the subspace start, then k-means; the held-out score chooses
    assert re.match(
        r"(subspace|kmeans) \(start [12] of 2\), chosen on held-out samples",
        a.init_used_,
    ), a.init_used_
    assert not np.array_equal(a.log_likelihood_, c.log_likelihood_)


def test_predictive_covariance_is_the_mixture_moment(rng):
    X, Y, side, _ = two_expert_data(rng, n=200, shape=(4, 5), outputs=3, noise=0.3)
    model = tme.TensorMixtureOfExperts(n_experts=2, random_state=0).fit(
        X, Y, init_labels=side
    )
    g = model.gate_probabilities(X[:5])
    mu = model.predict_experts(X[:5])
    y = model.predict(X[:5])
    # two evaluations of sum_k g_k mu_k (K products and sums), and of the moment
    # form against the stable one below (forward_bounds)
    y_tol = 2 * gamma(2 + 1) * np.einsum("nk,nkj->nj", g, np.abs(mu))
    assert_within(y, np.einsum("nk,nkj->nj", g, mu), y_tol)
    cov_tol = forward_bounds(model.to_bytes(), X[:5])["covariance"]
    cov = model.predict_covariance(X[:5])
    for i in range(5):
        expected = sum(
            g[i, k]
            * (model.covariances_[k] + np.outer(mu[i, k] - y[i], mu[i, k] - y[i]))
            for k in range(2)
        )
        assert_within(cov[i], expected, cov_tol[i])
        assert np.linalg.eigvalsh(cov[i]).min() > 0


def test_bic_formula_and_likelihood(rng):
    X, y, side, _ = two_expert_data(rng, n=300, shape=(5, 6))
    model = tme.TensorMixtureOfExperts(
        n_experts=2, gate_rank=1, expert_rank=(2, 1), random_state=0
    )
    model.fit(X, y, init_labels=side)
    # gate: (K-1) * (R_g * (5 + 6 - 1) + 1); experts: R_k * 10 + 1 each; 1 variance each
    assert model.n_parameters() == (1 * 10 + 1) + (2 * 10 + 1) + (1 * 10 + 1) + 2
    # log-likelihood from the attributes, independently
    g = model.gate_probabilities(X)
    mu = model.predict_experts(X)[:, :, 0]
    var = model.covariances_[:, 0, 0]
    dens = g * np.exp(-0.5 * (y[:, None] - mu) ** 2 / var) / np.sqrt(2 * np.pi * var)
    ll = np.sum(np.log(dens.sum(axis=1)))
    # two evaluations of one log-likelihood (mixture_loglik_bound); the BIC adds
    # the rounding of -2 ll + k log n
    tol = mixture_loglik_bound(model, X, y)
    assert model.log_likelihood(X, y) == pytest.approx(ll, rel=0, abs=tol)
    bic = -2 * ll + model.n_parameters() * np.log(300)
    assert model.bic(X, y) == pytest.approx(
        bic, rel=0, abs=2 * tol + gamma(3) * abs(bic)
    )


def test_extreme_scales_stay_finite(rng):
    """Log-space E-step: huge outputs and tiny noise give no NaN."""
    X, y, side, _ = two_expert_data(rng, n=200, shape=(4, 4), noise=1e-9)
    for scale in (1e-8, 1e8):
        model = tme.TensorMixtureOfExperts(
            n_experts=2, expert_rank=2, random_state=0, max_iter=30
        )
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConvergenceWarning)
            model.fit(X, scale * y, init_labels=side)
        assert np.all(np.isfinite(model.log_likelihood_))
        assert np.all(np.isfinite(model.predict(X)))
        floor = model.reg_covar * np.var(scale * y)
        # Sigma = (scatter + diag(penalty + eps)) / mass >= eps / mass with mass <= n
        # (a sum of n responsibilities <= 1, off by gamma(n)), eps = reg n var(y)
        # (var: 2n + 4 roundings, here and in the fit), the sum and quotient: 4
        tol = gamma(3 * len(y) + 8)
        assert np.all(np.linalg.eigvalsh(model.covariances_) >= floor * (1 - tol))


def test_collapsed_expert_is_kept_with_a_warning(rng):
    X, y, _, _ = two_expert_data(rng, n=200, shape=(4, 4))
    labels = np.zeros(200, dtype=int)  # expert 2 is never used
    model = tme.TensorMixtureOfExperts(n_experts=3, random_state=0, max_iter=10)
    with pytest.warns(tme.CollapsedExpertWarning, match=r"expert\(s\) \[1, 2\]"):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConvergenceWarning)
            model.fit(X, y, init_labels=labels)
    for arr in (
        model.predict(X),
        model.covariances_,
        model.expert_bias_,
        model.gate_bias_,
    ):
        assert np.all(np.isfinite(arr))


def test_constant_and_duplicated_inputs(rng):
    y = rng.normal(size=60)
    with warnings.catch_warnings():
        # No structure to find: experts may collapse and EM may creep; no crash.
        warnings.simplefilter("ignore", ConvergenceWarning)
        warnings.simplefilter("ignore", tme.CollapsedExpertWarning)
        model = tme.TensorMixtureOfExperts(n_experts=2, random_state=0).fit(
            np.ones((60, 3, 4)), y
        )
        assert np.all(np.isfinite(model.predict(np.ones((2, 3, 4)))))
        Xd = np.repeat(rng.normal(size=(6, 3, 4)), 10, axis=0)
        model.fit(Xd, np.repeat(rng.normal(size=6), 10))
        assert np.all(np.isfinite(model.predict(Xd)))
        model.fit(rng.normal(size=(60, 3, 4)), np.zeros(60))
        assert np.all(np.isfinite(model.predict(Xd)))


@pytest.mark.parametrize(
    ("kwargs", "labels", "match"),
    [
        ({"init": "labels"}, None, "needs init_labels"),
        (
            {},
            np.arange(40) % 3,
            r"init_labels must lie in \[0, 2\); found values in \[0, 2\]",
        ),
        ({}, np.zeros(39, dtype=int), "must be 40 integers"),
        ({}, np.zeros(40), "dtype float64"),
        ({"init": "spectral"}, None, "init must be one of"),
        ({"expert_rank": (1, 2, 3)}, None, "sequence of 2 ints"),
        ({"n_experts": 0}, None, "n_experts must be an integer >= 1; found 0"),
        ({"reg_covar": 0.0}, None, "reg_covar must be a finite number > 0.0"),
    ],
)
def test_bad_arguments(rng, kwargs, labels, match):
    X, y = rng.normal(size=(40, 3, 4)), rng.normal(size=40)
    with pytest.raises(ValueError, match=match):
        tme.TensorMixtureOfExperts(**kwargs).fit(X, y, init_labels=labels)


def test_too_few_samples():
    with pytest.raises(ValueError, match="n_samples=1"):
        tme.TensorMixtureOfExperts(n_experts=2).fit(np.ones((1, 3)), np.ones(1))


@pytest.mark.parametrize("shape", [(4, 5), (3, 2, 4)])
def test_moment_and_direct_paths_agree(rng, monkeypatch, shape):
    """The N-free moment form of the expert blocks equals the direct form."""
    X, Y, side, _ = two_expert_data(rng, n=150, shape=shape, outputs=2, noise=0.2)
    fits = {}
    # the same number of start sweeps on both paths (the direct path saves them)
    monkeypatch.setattr(tme.em, "_START_SWEEPS_DIRECT", 50)
    for flag in (True, False):
        monkeypatch.setattr(tme.blocks, "use_moments", lambda *a, flag=flag: flag)
        kw = dict(n_experts=2, expert_rank=2, gate_rank=1, tol=0.0, random_state=0)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConvergenceWarning)
            fits[flag, 1] = tme.TensorMixtureOfExperts(**kw, max_iter=1).fit(
                X, Y, init_labels=side
            )
        ridge = tme.TensorRidge(rank=2, random_state=0).fit(X, Y)
        fits[flag, "trr"] = ridge
    # Compared: what the expert blocks produce after the start and one M-step. The
    # gate starts bitwise equal on both paths (its start does not see the experts),
    # so the expert means and covariances differ only by the two forms' rounding.
    # Not compared: the gate after the M-step, and so predict and
    # log_likelihood_[1]. It is the same code on both paths, but 10 unconverged
    # L-BFGS iterations per block on separable gate data: here they turn a 1e-16
    # change of the responsibilities into 3e-9 in the gate weights (issue 9), a
    # sensitivity no condition number of the problem bounds.
    direct, moment = fits[False, 1], fits[True, 1]
    n, p, d, j = len(X), X[0].size, len(shape), Y.shape[1]
    unfolded = unfold(X, shape)
    resp = responsibilities(direct, X, Y)
    cond = max(
        ridge_cond(unfolded, f, resp[:, e], direct.expert_alpha)
        for e, f in enumerate(direct.expert_factors_)
    )
    # Each block solve errs by solve_bound(cond, m): its Gram matrix and right side
    # sum at most n + 2P terms (the moments: n samples, then two P-index
    # contractions) and LU adds 3F, F = I_d R. The start runs 50 sweeps of d
    # solves; an ALS step does not amplify the error it is handed (a descent step
    # near a strict minimum), so errors add, on both paths (2x). The E-step sees
    # the start's means through the residuals y - mu (amplification amp), which
    # perturbs the M-step's systems (cond times that), whose j * d solves add
    # their own rounding; the means evaluate the weights with mean_cond.
    m = n + 2 * p + 3 * max(shape) * 2
    amp = residual_cond(Y, direct.predict_experts(X), resp)
    delta = 2 * 50 * d * solve_bound(cond, m)
    delta = 2 * cond * amp * delta + 2 * j * d * solve_bound(cond, m)
    mean_cond = max(
        linear_cond(X, f, b)
        for f, b in zip(direct.expert_factors_, direct.expert_bias_, strict=True)
    )
    mean_bound = mean_cond * delta + gamma(p + d + 4)
    assert_normwise(
        moment.predict_experts(X), direct.predict_experts(X), mean_bound, "means"
    )
    # scatter of the residuals: 2 |dmu| |r| from the means, and the rounding of the
    # moment form (|y| + |mu|)^2 - 2 |y| |mu| ... relative to |r|^2
    cov_bound = amp * (2 * mean_bound + gamma(m) * amp)
    assert_normwise(moment.covariances_, direct.covariances_, cov_bound, "covariances")
    # TensorRidge: n_iter_ equal sweeps of d block solves on each path (the stopping
    # test sees objectives that differ by ~eps, far from its 1e-6 threshold); the
    # dense coef_ is free of the CP scaling indeterminacy the factors have.
    ridge = fits[False, "trr"]
    assert fits[True, "trr"].n_iter_ == ridge.n_iter_
    cond = ridge_cond(unfolded, ridge.factors_, np.ones(n), ridge.alpha)
    assert_normwise(
        fits[True, "trr"].coef_,
        ridge.coef_,
        2 * ridge.n_iter_ * d * solve_bound(cond, m),
        "TensorRidge coef_",
    )


def test_log_likelihood_checks_y_and_survives_a_saturated_gate(rng):
    X, Y, side, _ = two_expert_data(rng, n=120, shape=(4, 5), outputs=2)
    model = tme.TensorMixtureOfExperts(n_experts=2, random_state=0)
    model.fit(X, Y, init_labels=side)
    with pytest.raises(ValueError, match=r"y must have shape \(120, 2\)"):
        model.log_likelihood(X, Y.reshape(-1))
    with pytest.raises(ValueError, match="NaN"):
        model.log_likelihood(
            X, np.where(np.arange(240).reshape(120, 2) == 7, np.nan, Y)
        )
    with pytest.raises(ValueError, match=r"y must have shape"):
        model.bic(X, Y[:10])
    # a gate pushed far into saturation: the log-probabilities stay exact
    model.gate_bias_ = model.gate_bias_ + np.array([0.0, 2000.0])
    model._set_fitted(
        model.gate_factors_,
        model.gate_bias_,
        model.expert_factors_,
        model.expert_bias_,
        model.covariances_,
        model.input_mean_,
        model.n_iter_,
    )
    mu = model.predict_experts(X)
    comp = [
        -0.5 * np.einsum("nj,jk,nk->n", Y - mu[:, k], np.linalg.inv(c), Y - mu[:, k])
        - 0.5 * np.log(np.linalg.det(2 * np.pi * c))
        for k, c in enumerate(model.covariances_)
    ]
    logits = X.reshape(120, -1) @ model._gate_weights.T
    logits += model.gate_bias_ - model._gate_weights @ model.input_mean_.reshape(-1)
    log_gate = logits - np.logaddexp.reduce(logits, axis=1, keepdims=True)
    expected = np.sum(np.logaddexp(log_gate[:, 0] + comp[0], log_gate[:, 1] + comp[1]))
    # two evaluations (mixture_loglik_bound; the logits' rounding grows with 2000)
    tol = mixture_loglik_bound(model, X, Y)
    assert model.log_likelihood(X, Y) == pytest.approx(expected, rel=0, abs=tol)


def test_failed_fit_leaves_the_estimator_as_it_was(rng):
    X, y, side, _ = two_expert_data(rng, n=100, shape=(3, 4))
    model = tme.TensorMixtureOfExperts(n_experts=2, random_state=0)
    with pytest.raises(ValueError, match="init_labels"):
        model.fit(X, y, init_labels=np.full(100, 5))
    assert not hasattr(model, "input_shape_") and not hasattr(model, "n_features_in_")
    model.fit(X, y, init_labels=side)
    before = model.predict(X)
    with pytest.raises(ValueError, match="init_labels"):
        model.fit(X.reshape(100, 12)[:, :6], y, init_labels=np.full(100, 5))
    assert model.input_shape_ == (3, 4)
    np.testing.assert_array_equal(model.predict(X), before)


@pytest.mark.parametrize("shape", [(2, 5), (1, 6), (5, 2)])
def test_rank_above_a_mode_size(rng, shape):
    """Ranks beyond min(I_d) are allowed (the SVD balancing pads with zeros)."""
    n = 80
    X = rng.normal(size=(n, *shape))
    y = X.reshape(n, -1) @ rng.normal(size=int(np.prod(shape)))
    for est in (
        tme.TensorRidge(rank=3, random_state=0),
        tme.TensorLogisticRegression(rank=3, random_state=0),
        tme.TensorMixtureOfExperts(
            n_experts=2, expert_rank=3, gate_rank=3, random_state=0
        ),
    ):
        target = (
            (y > 0).astype(int) if isinstance(est, tme.TensorLogisticRegression) else y
        )
        with warnings.catch_warnings():
            # one regime only: the second expert may die; this is about shapes
            warnings.simplefilter("ignore", ConvergenceWarning)
            warnings.simplefilter("ignore", tme.CollapsedExpertWarning)
            est.fit(X, target)
        assert np.all(np.isfinite(est.predict(X)))
    assert tme.TensorRidge(rank=3, random_state=0).fit(X, y).score(X, y) > 0.99


def test_nested_lists_are_tensor_input(rng):
    X = rng.normal(size=(30, 2, 3))
    y = X[:, 0, 1] - X[:, 1, 2]
    a = tme.TensorRidge(random_state=0).fit(X, y)
    b = tme.TensorRidge(random_state=0).fit(X.tolist(), y.tolist())
    assert b.input_shape_ == (2, 3)
    # the lists convert to the same float64 array: the same computation, same bits
    np.testing.assert_array_equal(b.predict(X.tolist()), a.predict(X))


def test_overflowing_inputs_say_so(rng):
    # TensorRidge now fits such data, rescaled (tests/test_edge_cases.py); the
    # mixture's covariances, squares of y, have no float64 value
    X = rng.normal(size=(30, 2, 3)) * 1e160
    with pytest.raises(ValueError, match=r"covariances_ overflow float64"):
        tme.TensorMixtureOfExperts(random_state=0).fit(X, rng.normal(size=30) * 1e160)
