"""scikit-learn's common estimator checks, default parameters, no expected failures."""

import tme
from sklearn.utils.estimator_checks import parametrize_with_checks


@parametrize_with_checks(
    [tme.TensorRidge(), tme.TensorLogisticRegression(), tme.TensorMixtureOfExperts()]
)
def test_sklearn_compatible(estimator, check):
    check(estimator)
