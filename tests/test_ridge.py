"""TensorRidge: recovery, monotone ALS, closed-form order-1 case, weights, errors."""

import warnings

import numpy as np
import pytest
import tme
from conftest import low_rank
from sklearn.exceptions import ConvergenceWarning, NotFittedError
from sklearn.model_selection import GridSearchCV
from sklearn.pipeline import make_pipeline
from sklearn.preprocessing import StandardScaler
from tme import _base, _cp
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
    unfolded = _base.unfoldings(Xc, (5, 4, 3))
    w = rng.uniform(0.5, 2.0, size=n)
    targets = Y.T.copy()
    factors = _cp.init_factors(rng.normal(size=(2, 5, 4, 3)), 2, rng)
    values = []
    for _ in range(25):
        factors, bias, _, _ = fit_ridge_factors(
            unfolded, targets, w, factors, alpha, 1, 0.0
        )
        fitted = _cp.dense_weights(factors) @ Xc.T + bias[:, None]
        values.append(
            np.sum(w * (targets - fitted) ** 2)
            + alpha * _cp.factor_norms_sq(factors).sum()
        )
    steps = np.diff(values)
    assert np.all(steps <= 1e-9 * np.abs(values[1:])), steps.max()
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
    sol = np.linalg.solve(A.T @ (sw[:, None] * A) + P, A.T @ (sw * y))
    np.testing.assert_allclose(model.coef_, sol[:p], rtol=1e-9)
    assert model.intercept_ == pytest.approx(sol[p], rel=1e-9)
    assert model.n_iter_ == 1
    np.testing.assert_allclose(model.predict(X), A @ sol, rtol=1e-9)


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
    np.testing.assert_allclose(weighted.coef_, repeated.coef_, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(weighted.predict(X), repeated.predict(X), rtol=1e-6)


def test_multi_output_equals_separate_fits(rng):
    X, Y, _ = make_problem(rng, n=200, shape=(5, 6), outputs=3)
    joint = tme.TensorRidge(rank=2, tol=1e-10, random_state=0).fit(X, Y)
    assert joint.coef_.shape == (3, 5, 6)
    assert joint.predict(X).shape == (3 * 0 + 200, 3)
    for j in range(3):
        single = tme.TensorRidge(rank=2, tol=1e-10, random_state=0).fit(X, Y[:, j])
        np.testing.assert_allclose(joint.coef_[j], single.coef_, rtol=1e-6, atol=1e-8)
        np.testing.assert_allclose(joint.intercept_[j], single.intercept_, rtol=1e-6)


def test_flat_input_with_input_shape_equals_tensor_input(rng):
    X, y, _ = make_problem(rng, n=120, shape=(4, 5))
    a = tme.TensorRidge(rank=2, random_state=0).fit(X, y)
    b = tme.TensorRidge(rank=2, input_shape=(4, 5), random_state=0).fit(
        X.reshape(120, -1), y
    )
    np.testing.assert_allclose(a.coef_, b.coef_, rtol=1e-12)
    np.testing.assert_allclose(a.predict(X), b.predict(X.reshape(120, -1)), rtol=1e-12)
    np.testing.assert_allclose(a.predict(X), a.predict(X.reshape(120, -1)), rtol=1e-12)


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
    np.testing.assert_allclose(model.predict(X), y.mean(), rtol=1e-12)
    Xd = np.repeat(rng.normal(size=(5, 3, 4)), 8, axis=0)
    with warnings.catch_warnings():
        # 5 distinct samples for 14 parameters: ALS may creep; it must not fail.
        warnings.simplefilter("ignore", ConvergenceWarning)
        model.fit(Xd, rng.normal(size=40))
    assert np.all(np.isfinite(model.predict(Xd)))
