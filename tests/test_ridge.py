"""TensorRidge: recovery, monotone ALS, closed-form order-1 case, weights, errors."""

import warnings

import numpy as np
import pytest
import tme
from _tolerance import (
    abs_dense,
    als_stop_bound,
    assert_normwise,
    gamma,
    linear_cond,
    ridge_cond,
    ridge_objective,
    solve_bound,
    unfold,
)
from conftest import low_rank
from sklearn.exceptions import ConvergenceWarning, NotFittedError
from sklearn.model_selection import GridSearchCV
from sklearn.pipeline import make_pipeline
from sklearn.preprocessing import StandardScaler
from tme import algebra, blocks
from tme.ridge import fit_ridge_factors


def make_problem(rng, n=400, shape=(6, 7), rank=2, noise=0.05, outputs=None):
    X = rng.normal(size=(n, *shape))
    if outputs is None:
        W, _ = low_rank(rng, shape, rank)
        y = X.reshape(n, -1) @ W.reshape(-1) + 0.7
        return X, y + noise * y.std() * rng.normal(size=n), W
    Ws = np.stack([low_rank(rng, shape, rank)[0] for _ in range(outputs)])
    Y = X.reshape(n, -1) @ Ws.reshape(outputs, -1).T + np.arange(outputs)
    return X, Y + noise * Y.std() * rng.normal(size=Y.shape), Ws


@pytest.mark.parametrize("shape", [(6, 7), (4, 5, 3)])
def test_recovers_known_low_rank_weight(rng, shape):
    X, y, W = make_problem(rng, shape=shape)
    model = tme.TensorRidge(rank=2, alpha=1e-3, random_state=0).fit(X, y)
    rel = np.linalg.norm(model.coef_ - W) / np.linalg.norm(W)
    assert rel < 0.02
    assert model.coef_.shape == shape
    assert model.intercept_ == pytest.approx(0.7, abs=0.05)
    # rank 1 cannot represent a rank-2 weight: the error must be much larger
    rank1 = tme.TensorRidge(rank=1, alpha=1e-3, random_state=0).fit(X, y)
    assert np.linalg.norm(rank1.coef_ - W) / np.linalg.norm(W) > 5 * rel


def test_als_objective_never_increases(rng):
    X, Y, _ = make_problem(rng, n=150, shape=(5, 4, 3), rank=3, outputs=2, noise=0.5)
    n, alpha = len(X), 0.3
    Xc = X.reshape(n, -1) - X.reshape(n, -1).mean(axis=0)
    unfolded = algebra.unfoldings(Xc, (5, 4, 3))
    w = rng.uniform(0.5, 2.0, size=n)
    targets = Y.T.copy()
    factors = blocks.init_factors(rng.normal(size=(2, 5, 4, 3)), 2, rng)
    values, errs = [], []
    for _ in range(25):
        factors, bias, _, _ = fit_ridge_factors(
            unfolded, targets, w, factors, alpha, 1, 0.0
        )
        fitted = algebra.dense_weights(factors) @ Xc.T + bias[:, None]
        values.append(
            np.sum(w * (targets - fitted) ** 2)
            + alpha * algebra.factor_norms_sq(factors).sum()
        )
        # rounding of this evaluation: fitted values off by e (P products of
        # D + 1 numbers, R terms, the bias), so r^2 by 2 |r| e; then 2n + 3 sums
        # and products, and the penalty's 2 * 2 * 12 squares
        terms = abs_dense(factors) @ np.abs(Xc).T + np.abs(bias)[:, None]
        e = gamma(Xc.shape[1] + 3 + 2 + 1) * terms
        r = np.abs(targets - fitted)
        rounding = np.sum(w * (2 * r * e + gamma(2 * n + 3) * r**2))
        errs.append(
            rounding + gamma(48) * alpha * algebra.factor_norms_sq(factors).sum()
        )
        # and the sweep's rebalance moves the tensor by its scales' rounding (as in
        # test_tensor.py::test_rebalance_keeps_tensor_and_lowers_penalty)
        logs = np.abs(np.log([np.linalg.norm(f, axis=2) for f in factors])).max()
        errs[-1] += np.sum(w * 2 * r * gamma(4 * 3 + 4) * (1 + logs) * terms)
    # exact ALS never increases the objective; a computed block solve misses its
    # minimum by (dc^T A dc, second order in rounding): the steps rise by at most
    # the rounding of the two evaluations
    steps = np.diff(values)
    assert np.all(steps <= np.add(errs[1:], errs[:-1])), steps.max()
    assert values[-1] < values[0]


def test_order_one_equals_closed_form_ridge(rng):
    n, p, alpha = 80, 6, 0.5
    X = rng.normal(size=(n, p)) + 3.0
    y = X @ rng.normal(size=p) + rng.normal(size=n)
    sw = rng.uniform(0.2, 3.0, size=n)
    model = tme.TensorRidge(rank=1, alpha=alpha).fit(X, y, sample_weight=sw)
    # weighted ridge with an unpenalised intercept, solved on the augmented system
    A = np.hstack([X, np.ones((n, 1))])
    P = np.diag(np.r_[np.full(p, alpha), 0.0])
    lhs = A.T @ (sw[:, None] * A) + P
    sol = np.linalg.solve(lhs, A.T @ (sw * y))
    # Two exact solves of one ridge: the augmented system here, the weighted centred
    # one in the fit, each within solve_bound of its condition number (Higham Thm
    # 7.2). Centring rounds relative to |X|, not |Xc|: (|X| / |Xc|)^2 more, and the
    # raw intercept b - <w, mean> adds |mean| times the error of w.
    mean = np.average(X, axis=0, weights=sw)
    centred = (X - mean).T @ (sw[:, None] * (X - mean)) + alpha * np.eye(p)
    grow = (np.linalg.norm(X) / np.linalg.norm(X - mean)) ** 2
    bound = solve_bound(np.linalg.cond(lhs), n + p + 1) + (
        1 + np.linalg.norm(mean)
    ) * solve_bound(grow * np.linalg.cond(centred), 2 * n + p)
    assert_normwise(np.r_[model.coef_, model.intercept_], sol, bound, "coef")
    assert model.n_iter_ == 1
    spread = np.linalg.norm(A, 2) * np.linalg.norm(sol) / np.linalg.norm(A @ sol)
    assert_normwise(model.predict(X), A @ sol, spread * bound + gamma(p + 2), "pred")


def test_weight_two_equals_repeating_the_sample(rng):
    X, y, _ = make_problem(rng, n=60, shape=(4, 5))
    sw = np.ones(len(X))
    sw[:10] = 2.0
    weighted = tme.TensorRidge(rank=2, tol=1e-10, max_iter=500, random_state=0).fit(
        X, y, sample_weight=sw
    )
    Xr = np.concatenate([X, X[:10]])
    yr = np.concatenate([y, y[:10]])
    repeated = tme.TensorRidge(rank=2, tol=1e-10, max_iter=500, random_state=0).fit(
        Xr, yr
    )
    # Two ALS paths of one problem (weights 2 or repeated rows: other rounding).
    # Rounding: each of the sweeps' 2 block solves within solve_bound (m: the n
    # samples and the P-term features, LU 3F), errors adding as in test_mixture's
    # moment/direct test; stopping: als_stop_bound if they stopped apart. Compared
    # on the training predictions, and (coef_, intercept_) through sigma_min of the
    # design, which is all that links them to the predictions.
    n, p, f = len(X), X[0].size, 5 * 2
    cond = ridge_cond(unfold(X, (4, 5)), weighted.factors_, sw, weighted.alpha)
    sweeps = max(weighted.n_iter_, repeated.n_iter_)
    pred = weighted.predict(X)
    bound = 2 * sweeps * 2 * solve_bound(cond, len(Xr) + 2 * p + 3 * f)
    bound *= linear_cond(X, weighted.factors_, weighted.bias_, weighted.input_mean_)
    objective = ridge_objective(weighted, X, y, sw)
    bound += als_stop_bound(
        weighted.n_iter_, repeated.n_iter_, 2, 1e-10, objective
    ) / np.linalg.norm(pred)
    assert_normwise(repeated.predict(X), pred, bound, "predictions")
    design = np.c_[X.reshape(n, -1), np.ones(n)]
    theta = np.r_[weighted.coef_.ravel(), weighted.intercept_]
    grow = np.linalg.norm(pred) / np.linalg.svd(design, compute_uv=False)[-1]
    theta_r = np.r_[repeated.coef_.ravel(), repeated.intercept_]
    assert_normwise(theta_r, theta, bound * grow / np.linalg.norm(theta), "coef")


def test_multi_output_equals_separate_fits(rng):
    X, Y, _ = make_problem(rng, n=200, shape=(5, 6), outputs=3)
    joint = tme.TensorRidge(rank=2, tol=1e-10, random_state=0).fit(X, Y)
    assert joint.coef_.shape == (3, 5, 6)
    assert joint.predict(X).shape == (3 * 0 + 200, 3)
    # Output j fitted in a batch (other GEMM shapes: other rounding) and alone, and
    # stopped by different rules (the joint fit tests the sum over outputs, so its
    # extra sweeps lower output j's objective by <= tol * the joint objective): as
    # in test_weight_two_equals_repeating_the_sample, rounding plus als_stop_bound.
    n, p, f = len(X), X[0].size, 6 * 2
    design = np.c_[X.reshape(n, -1), np.ones(n)]
    smin = np.linalg.svd(design, compute_uv=False)[-1]
    objective = ridge_objective(joint, X, Y)
    for j in range(3):
        single = tme.TensorRidge(rank=2, tol=1e-10, random_state=0).fit(X, Y[:, j])
        cond = ridge_cond(unfold(X, (5, 6)), single.factors_, np.ones(n), single.alpha)
        sweeps = max(joint.n_iter_, single.n_iter_)
        pred = single.predict(X)
        bound = 2 * sweeps * 2 * solve_bound(cond, n + 2 * p + 3 * f)
        bound *= linear_cond(X, single.factors_, single.bias_, single.input_mean_)
        bound += als_stop_bound(
            joint.n_iter_, single.n_iter_, 2, 1e-10, objective
        ) / np.linalg.norm(pred)
        assert_normwise(joint.predict(X)[:, j], pred, bound, f"predictions {j}")
        theta = np.r_[single.coef_.ravel(), single.intercept_]
        theta_j = np.r_[joint.coef_[j].ravel(), joint.intercept_[j]]
        grow = np.linalg.norm(pred) / smin / np.linalg.norm(theta)
        assert_normwise(theta_j, theta, bound * grow, f"coef {j}")


def test_flat_input_with_input_shape_equals_tensor_input(rng):
    X, y, _ = make_problem(rng, n=120, shape=(4, 5))
    a = tme.TensorRidge(rank=2, random_state=0).fit(X, y)
    b = tme.TensorRidge(rank=2, input_shape=(4, 5), random_state=0).fit(
        X.reshape(120, -1), y
    )
    # the same C-order array either way: the same computation, the same bits
    np.testing.assert_array_equal(a.coef_, b.coef_)
    np.testing.assert_array_equal(a.predict(X), b.predict(X.reshape(120, -1)))
    np.testing.assert_array_equal(a.predict(X), a.predict(X.reshape(120, -1)))


def test_pipeline_and_grid_search_over_rank(rng):
    X, y, _ = make_problem(rng, n=240, shape=(5, 6), rank=2)
    pipe = make_pipeline(
        StandardScaler(), tme.TensorRidge(input_shape=(5, 6), random_state=0)
    )
    search = GridSearchCV(pipe, {"tensorridge__rank": [1, 2, 3]}, cv=3).fit(
        X.reshape(240, -1), y
    )
    assert search.best_params_["tensorridge__rank"] >= 2
    assert search.score(X.reshape(240, -1), y) > 0.95


def test_max_iter_stop_warns(rng):
    X, y, _ = make_problem(rng, n=100, shape=(5, 6), rank=3, noise=1.0)
    with pytest.warns(ConvergenceWarning, match="max_iter=1"):
        model = tme.TensorRidge(rank=3, max_iter=1, random_state=0).fit(X, y)
    assert model.n_iter_ == 1


@pytest.mark.parametrize(
    ("params", "match"),
    [
        ({"rank": 0}, "rank must be an integer >= 1; found 0"),
        ({"rank": 1.5}, "rank must be an integer"),
        ({"alpha": -1.0}, "alpha must be a finite number >= 0.0; found -1.0"),
        ({"max_iter": 0}, "max_iter"),
        (
            {"input_shape": (4, 4)},
            r"input_shape=\(4, 4\) holds 16 values per sample, but X has 30",
        ),
        ({"input_shape": (3, 0)}, "input_shape entries"),
    ],
)
def test_bad_parameters_say_expected_and_found(rng, params, match):
    X, y, _ = make_problem(rng, n=30, shape=(5, 6))
    with pytest.raises(ValueError, match=match):
        tme.TensorRidge(**params).fit(X.reshape(30, -1), y)


def test_bad_data(rng):
    X, y, _ = make_problem(rng, n=30, shape=(5, 6))
    model = tme.TensorRidge()
    with pytest.raises(NotFittedError):
        model.predict(X)
    bad = X.copy()
    bad[3, 1, 1] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        model.fit(bad, y)
    model.fit(X, y)
    with pytest.raises(ValueError, match=r"samples of shape \(6, 5\).*shape \(5, 6\)"):
        model.predict(X.reshape(30, 6, 5))
    with pytest.raises(ValueError, match="X has 29 features"):
        model.predict(X.reshape(30, -1)[:, :29])
    with pytest.raises(ValueError, match=r"(?i)sample.weight"):
        model.fit(X, y, sample_weight=np.zeros(30))


def test_constant_and_duplicated_inputs_do_not_crash(rng):
    X = np.ones((40, 3, 4))
    y = rng.normal(size=40)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        model = tme.TensorRidge(rank=2, random_state=0).fit(X, y)
    assert np.all(np.isfinite(model.coef_))
    # Xc = 0 exactly: predictions are the intercept, a weighted mean of y (n terms),
    # against np.mean (another order): within 2 gamma(n + 1) mean |y|
    tol = 2 * gamma(len(y) + 1) * np.mean(np.abs(y))
    np.testing.assert_allclose(model.predict(X), y.mean(), rtol=0, atol=tol)
    Xd = np.repeat(rng.normal(size=(5, 3, 4)), 8, axis=0)
    with warnings.catch_warnings():
        # 5 distinct samples for 14 parameters: ALS may creep; it must not fail.
        warnings.simplefilter("ignore", ConvergenceWarning)
        model.fit(Xd, rng.normal(size=40))
    assert np.all(np.isfinite(model.predict(Xd)))
