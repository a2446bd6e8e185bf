"""scikit-learn's common estimator checks, default parameters, no expected failures."""

import tme
from sklearn.utils.estimator_checks import parametrize_with_checks


@parametrize_with_checks(
    [tme.TensorRidge(), tme.TensorLogisticRegression(), tme.TensorMixtureOfExperts()]
)
def test_sklearn_compatible(estimator, check):
    check(estimator)


def test_grid_search_over_ranks_and_pipelines():
    import numpy as np
    from sklearn.model_selection import GridSearchCV
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import StandardScaler

    rng = np.random.default_rng(0)
    X = rng.normal(size=(240, 4, 5))
    a, b = rng.normal(size=(2, 4)), rng.normal(size=(2, 5))
    side = (X[:, 0, 0] > 0).astype(int)
    signal = np.einsum("nij,ri,rj->n", X, a, b)
    y = np.where(side == 1, signal, -signal) + 0.05 * rng.normal(size=240)
    search = GridSearchCV(
        tme.TensorMixtureOfExperts(n_experts=2, random_state=0),
        {"expert_rank": [1, 2]},
        cv=3,
    ).fit(X, y, init_labels=side)  # fit parameters are split with the data
    assert search.best_params_ == {"expert_rank": 2}
    flat = X.reshape(240, -1) * 10 + 3  # badly scaled, flattened
    pipe = make_pipeline(
        StandardScaler(),
        tme.TensorLogisticRegression(input_shape=(4, 5), rank=1, random_state=0),
    ).fit(flat, side)
    assert pipe.score(flat, side) > 0.95
    assert pipe[-1].coef_.shape == (2, 4, 5)


def test_iteration_limits_raise_convergence_warning():
    import numpy as np
    import pytest
    from sklearn.exceptions import ConvergenceWarning

    rng = np.random.default_rng(1)
    X = rng.normal(size=(120, 4, 5))
    y = X[:, 0, 0] + X[:, 1, 2] + 0.3 * rng.normal(size=120)
    with pytest.warns(ConvergenceWarning, match="max_iter=1"):
        tme.TensorLogisticRegression(rank=2, max_iter=1).fit(X, y > 0)
    with pytest.warns(ConvergenceWarning, match="max_iter=1 EM"):
        tme.TensorMixtureOfExperts(n_experts=2, max_iter=1, tol=0.0).fit(X, y)
