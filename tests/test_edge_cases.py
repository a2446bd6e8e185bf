"""Edge cases of the estimators and the control classes (issue 9, section 3).

1. zero samples: fit says so, every prediction method returns 0 rows;
2. data whose squares overflow float64 are fitted rescaled, exactly;
3. a prediction of finite inputs is never silently NaN or infinite, and NaN or
   infinite inputs are refused, both with the tme.InputError of tme.Predictor;
4. an out-of-range integer argument of a control class is a tme.ConfigError.
"""

from __future__ import annotations

import re
import warnings
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
import tme
from _control_configs import base_config
from sklearn.exceptions import ConvergenceWarning
from tme.control import MAX_CHANNELS, ControlConfig, LowPassFilter

EPS = np.finfo(np.float64).eps
KINDS = ("trr", "tlr", "tme")
#: order 1: 2-D X without input_shape; order 2: (n, 3, 4) tensors
ORDERS = (1, 2)
#: The prediction methods of each estimator (score-like ones aside).
METHODS = {
    "trr": ("predict",),
    "tlr": ("predict", "predict_proba", "predict_log_proba", "decision_function"),
    "tme": ("predict", "predict_experts", "gate_probabilities", "predict_covariance"),
}
CASES = [(k, o, m) for k in KINDS for o in ORDERS for m in METHODS[k]]


def sample_shape(order: int) -> tuple[int, ...]:
    return (5,) if order == 1 else (3, 4)


def make_data(kind: str, order: int, n: int = 80, seed: int = 0) -> tuple[Any, Any]:
    """X of shape (n, *sample_shape(order)) and a target with a strong linear
    signal (so that the fitted weights are large enough to overflow below)."""
    rng = np.random.default_rng(seed)
    shape = sample_shape(order)
    X = rng.normal(size=(n, *shape))
    flat = X.reshape(n, -1)
    w = 2.0 * rng.normal(size=(flat.shape[1], 2))
    signal = flat @ w
    if kind == "tlr":
        # noisy labels: never separable, so an unpenalised fit has a finite optimum
        return X, (signal[:, 0] + rng.normal(size=n) > 0).astype(int)
    return X, signal + 0.1 * rng.normal(size=(n, 2))


def make_estimator(kind: str, **params: Any) -> Any:
    if kind == "trr":
        return tme.TensorRidge(random_state=0, **params)
    if kind == "tlr":
        return tme.TensorLogisticRegression(random_state=0, **params)
    return tme.TensorMixtureOfExperts(n_experts=2, random_state=0, **params)


def fit(kind: str, X: Any, y: Any, **params: Any) -> Any:
    with warnings.catch_warnings():
        # short EM runs; the convergence of the fit is not what is tested here
        warnings.simplefilter("ignore", ConvergenceWarning)
        return make_estimator(kind, **params).fit(X, y)


_FITTED: dict[tuple[str, int], tuple[Any, Any]] = {}


def fitted(kind: str, order: int) -> tuple[Any, Any]:
    """A fitted estimator and its training X, fitted once per module run."""
    if (kind, order) not in _FITTED:
        X, y = make_data(kind, order)
        params = {"max_iter": 20} if kind == "tme" else {}
        _FITTED[kind, order] = fit(kind, X, y, **params), X
    return _FITTED[kind, order]


def rust_method(predictor: Any, kind: str, method: str) -> Callable | None:
    """The tme.Predictor method computing the same values, if there is one."""
    same = {
        ("trr", "predict"),
        ("tlr", "predict_proba"),
        ("tme", "predict"),
        ("tme", "gate_probabilities"),
        ("tme", "predict_covariance"),
    }
    return getattr(predictor, method) if (kind, method) in same else None


# --------------------------------------------------------------- 1. zero samples


@pytest.mark.parametrize("order", ORDERS)
@pytest.mark.parametrize("kind", KINDS)
def test_fit_on_zero_samples_says_so(kind, order):
    X = np.empty((0, *sample_shape(order)))
    y = np.empty(0, dtype=int if kind == "tlr" else float)
    name = type(make_estimator(kind)).__name__
    with pytest.raises(ValueError, match=rf"{name}\.fit .*found 0 samples") as info:
        make_estimator(kind).fit(X, y)
    assert str(X.shape) in str(info.value)


@pytest.mark.parametrize(("kind", "order", "method"), CASES)
def test_zero_rows_give_an_empty_result_of_the_rows_shape(kind, order, method):
    est, X = fitted(kind, order)
    full = getattr(est, method)(X[:3])
    empty = getattr(est, method)(X[:0])
    assert empty.shape == (0, *full.shape[1:])
    assert empty.dtype == full.dtype
    # flattened samples too
    flat = X[:0].reshape(0, X[0].size)
    assert getattr(est, method)(flat).shape == empty.shape
    # the Rust predictor's empty result, where it computes the same values
    rust = rust_method(tme.Predictor.from_bytes(est.to_bytes()), kind, method)
    if rust is not None and rust(X[:3]).shape == full.shape:
        assert rust(X[:0]).shape == empty.shape


@pytest.mark.parametrize("order", ORDERS)
def test_mixture_likelihood_of_zero_samples(order):
    est, X = fitted("tme", order)
    assert est.log_likelihood(X[:0], np.empty((0, 2))) == 0.0  # an empty sum
    with pytest.raises(ValueError, match=r"bic needs at least 1 sample; found 0"):
        est.bic(X[:0], np.empty((0, 2)))


# ------------------------------------------------------- 2. magnitude of the data


def unit_binade(A: np.ndarray) -> np.ndarray:
    """A scaled by a power of two (exactly) so that max |A| lies in [1, 2)."""
    return np.ldexp(A, 1 - int(np.frexp(np.abs(A).max())[1]))


def assert_scaled(actual: np.ndarray, expected: np.ndarray, scale: float, terms: int):
    """``actual == scale * expected`` up to the rounding of sums of ``terms``
    products (the prediction's dot products): ``terms * eps`` relative to the
    largest value. Power-of-two scaling itself is exact."""
    np.testing.assert_allclose(
        actual / scale,
        expected,
        rtol=terms * EPS,
        atol=terms * EPS * np.abs(expected).max(),
    )


def scaled_fits(
    kind: str,
    order: int,
    s_x: float,
    s_y: float,
    params: dict[str, Any],
    scale_params: dict[str, float] | None = None,
) -> tuple[np.ndarray, Any, Any, Any]:
    """Fits on (X, y) and on (X * s_x, y * s_y) of the same problem, with the
    penalties (by name) given for the first and multiplied by scale_params[name]
    for the second."""
    X, y = make_data(kind, order, n=60)
    X = unit_binade(X)
    if kind != "tlr":
        y = unit_binade(y)
    ref = fit(kind, X, y, **params)
    big_params = dict(params)
    for name, factor in (scale_params or {}).items():
        big_params[name] = params[name] * factor
    big = fit(kind, X * s_x, y * s_y if kind != "tlr" else y, **big_params)
    return X, y, ref, big


PENALTIES = {
    "trr": ("alpha",),
    "tlr": ("alpha",),
    "tme": ("gate_alpha", "expert_alpha"),
}
SCALINGS = [
    # (kind, s_x, s_y): X, y or both far beyond 1.34e154 (whose squares overflow),
    # then X near the float64 maximum; the mixture's y only to 2**500, as its
    # covariances are squares of y (see the next test)
    *[(k, 2.0**520, 1.0) for k in KINDS],
    ("trr", 1.0, 2.0**520),
    ("trr", 2.0**520, 2.0**520),
    ("tme", 1.0, 2.0**500),
    *[(k, 2.0**1000, 1.0) for k in KINDS],
]


@pytest.mark.parametrize("order", ORDERS)
@pytest.mark.parametrize(("kind", "s_x", "s_y"), SCALINGS)
def test_huge_data_predict_the_scaled_predictions(kind, order, s_x, s_y):
    """Unpenalised, the problems on (X, y) and (X s_x, y s_y) are the same, so the
    predictions must scale with s_y (and class and gate probabilities not at all).

    The EM stopping rule is relative to the log-likelihood, which shifts by
    n J log(s_y): a fixed number of EM iterations keeps the two fits comparable.
    """
    params = {name: 0.0 for name in PENALTIES[kind]}
    if kind == "tme":
        params.update(max_iter=4, tol=0.0)
    X, _, ref, big = scaled_fits(kind, order, s_x, s_y, params)
    terms = X[0].size
    Xs = X * s_x
    if kind == "tlr":
        assert_scaled(big.predict_proba(Xs), ref.predict_proba(X), 1.0, terms)
        np.testing.assert_array_equal(big.predict(Xs), ref.predict(X))
        assert big.objective_ == pytest.approx(ref.objective_, rel=terms * EPS)
        return
    assert_scaled(big.predict(Xs), ref.predict(X), s_y, terms)
    if kind == "tme":
        assert_scaled(big.gate_probabilities(Xs), ref.gate_probabilities(X), 1.0, terms)
        assert_scaled(
            big.predict_covariance(Xs), ref.predict_covariance(X), s_y**2, terms
        )
        n, j = len(X), ref.expert_bias_.shape[1]
        shift = n * j * np.log(s_y)  # the densities of y s_y are s_y**-J times
        np.testing.assert_allclose(
            big.log_likelihood_ + shift,
            ref.log_likelihood_,
            rtol=0,
            atol=terms * EPS * np.abs(big.log_likelihood_).max(),
        )


@pytest.mark.parametrize("order", ORDERS)
@pytest.mark.parametrize("kind", KINDS)
def test_huge_data_keep_the_meaning_of_the_penalty(kind, order):
    """With X (and y) scaled by s, penalties scaled to keep the problem the same
    give the same fit: ``alpha`` weighs ``sum_d ||W^(d)||^2``, whose factors scale
    as s_y / s_x per mode (1 / D of the tensor's scale), against a data term
    that scales as s_y**2 (squared errors) or not at all (log-likelihood)."""
    s = 2.0**500  # the scaled penalties below stay finite
    d = len(sample_shape(order))
    params: dict[str, Any] = {name: 0.1 for name in PENALTIES[kind]}
    if kind == "trr":  # X and y by s: factors unchanged, data term s**2
        s_x, s_y, factors = s, s, {"alpha": s**2}
    elif kind == "tlr":  # X by s: factors s**(-1/D), data term unchanged
        s_x, s_y, factors = s, 1.0, {"alpha": s ** (2 / d)}
    else:  # X by s: gate and expert factors s**(-1/D), data terms unchanged
        s_x, s_y = s, 1.0
        factors = {"gate_alpha": s ** (2 / d), "expert_alpha": s ** (2 / d)}
        # k-means keeps both experts alive in the unpenalised fit below on these
        # 60 samples; a start that lets one collapse would warn and prove nothing
        params.update(max_iter=4, tol=0.0, init="kmeans")
    X, y, ref, big = scaled_fits(kind, order, s_x, s_y, params, factors)
    method = "predict_proba" if kind == "tlr" else "predict"
    expected = getattr(ref, method)(X)
    assert_scaled(getattr(big, method)(X * s_x), expected, s_y, X[0].size)
    # and the penalty matters here: unpenalised, the fit is another one
    free = fit(kind, X, y, **{**params, **dict.fromkeys(factors, 0.0)})
    assert np.abs(getattr(free, method)(X) - expected).max() > 1e3 * X[0].size * EPS


@pytest.mark.parametrize("order", ORDERS)
def test_mixture_outputs_whose_squares_overflow_say_so(order):
    """The mixture stores output covariances, squares of y: for y beyond
    sqrt(float64 max) they have no float64 value, and fit names both numbers."""
    X, y = make_data("tme", order, n=60)
    y = y * 1e160
    with pytest.raises(ValueError, match=r"covariances_ overflow float64") as info:
        make_estimator("tme", max_iter=3, tol=0.0).fit(X, y)
    message = str(info.value)
    assert f"magnitude up to {np.abs(y).max():.3g}" in message
    assert f"{np.sqrt(np.finfo(np.float64).max):.3g}" in message


def test_ridge_weights_beyond_float64_say_so():
    """y / X beyond the float64 maximum: the weights themselves overflow."""
    X, y = make_data("trr", 1, n=60)
    with pytest.raises(ValueError, match=r"TensorRidge: the fitted .*overflow float64"):
        make_estimator("trr", alpha=0.0).fit(X * 1e-20, y * 1e300)


# --------------------------------------------------- 3. finite inputs and results


def overflowing_sample(kind: str, method: str, est: Any) -> np.ndarray:
    """A finite sample whose logits (tlr, tme gate) or means (trr, tme experts)
    leave the float64 range: the largest float64 along the signs of a weight."""
    if kind == "tme":
        gate_only = method == "gate_probabilities"
        w = est._gate_weights[0] if gate_only else est._expert_weights[0, 0]
    else:
        w = est._weights[0]
    top = np.finfo(np.float64).max
    # <w, x> = top * sum|w| overflows when sum|w| > 1 (the mean is near 0)
    assert np.abs(w).sum() > 1.1
    return (top * np.sign(w)).reshape(est.input_shape_)


@pytest.mark.parametrize(("kind", "order", "method"), CASES)
def test_overflowing_predictions_raise_the_predictors_input_error(kind, order, method):
    est, X = fitted(kind, order)
    x = overflowing_sample(kind, method, est)
    batch = np.stack([X[0], x, X[1]]).reshape(3, *X.shape[1:])
    with pytest.raises(tme.InputError) as info:
        getattr(est, method)(batch)
    message = str(info.value)
    assert message.startswith(f"{method}: an intermediate result overflowed")
    assert "sample 1 " in message
    assert "not finite" in message
    rust = rust_method(tme.Predictor.from_bytes(est.to_bytes()), kind, method)
    if rust is not None:
        with pytest.raises(tme.InputError) as rust_info:
            rust(batch)
        # the predictor's words, then which sample
        assert message.startswith(str(rust_info.value).split(" (")[0])


@pytest.mark.parametrize("order", ORDERS)
@pytest.mark.parametrize("kind", KINDS)
def test_overflowing_scores_raise_input_error(kind, order):
    est, X = fitted(kind, order)
    x = overflowing_sample(kind, "predict", est)
    batch = np.stack([X[0], x])
    y = est.predict(np.stack([X[0], X[0]]))
    with pytest.raises(tme.InputError, match="predict: an intermediate result"):
        est.score(batch, y)
    if kind == "tme":
        with pytest.raises(tme.InputError, match="log_likelihood: an intermediate"):
            est.log_likelihood(batch, y)


@pytest.mark.parametrize("order", ORDERS)
def test_mixture_likelihood_of_outputs_too_far_raises_input_error(order):
    est, X = fitted("tme", order)
    y = est.predict(X[:3])
    y[2] = np.finfo(np.float64).max  # finite, but its density is 0
    with pytest.raises(tme.InputError, match=r"every value of `X` and `y`.*sample 2"):
        est.log_likelihood(X[:3], y)


@pytest.mark.parametrize("order", ORDERS)
@pytest.mark.parametrize(
    ("kind", "method"), [("tlr", "predict_proba"), ("tme", "gate_probabilities")]
)
def test_huge_finite_logits_give_valid_probabilities(kind, order, method):
    est = fitted(kind, order)[0]
    w = est._weights[0] if kind == "tlr" else est._gate_weights[0]
    # logits near +-1e300: finite, and exp of them overflows without the shift
    x = (1e300 / np.abs(w).sum() * np.sign(w)).reshape(est.input_shape_)
    batch = np.stack([x, -x])
    probs = getattr(est, method)(batch)
    assert np.isfinite(probs).all()
    assert ((probs >= 0) & (probs <= 1)).all()
    np.testing.assert_allclose(probs.sum(axis=1), 1.0, rtol=probs.shape[1] * EPS)
    rust = getattr(tme.Predictor.from_bytes(est.to_bytes()), method)
    np.testing.assert_allclose(probs, rust(batch), rtol=0, atol=probs.shape[1] * EPS)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf], ids=["nan", "inf", "-inf"])
@pytest.mark.parametrize(("kind", "order", "method"), CASES)
def test_non_finite_inputs_raise_the_predictors_input_error(kind, order, method, bad):
    est, X = fitted(kind, order)
    Xb = X[:4].copy()
    index = (2, 3) if order == 1 else (2, 1, 3)
    Xb[index] = bad
    text = {"nan": "NaN", "inf": "inf", "-inf": "-inf"}[str(bad)]
    at = ", ".join(map(str, index))
    flat = int(np.ravel_multi_index(index, Xb.shape))
    with pytest.raises(tme.InputError) as info:
        getattr(est, method)(Xb)
    expected = (
        f"`X`: expected finite values, found {text} at X[{at}] (flat index {flat})"
    )
    assert str(info.value) == expected
    rust = rust_method(tme.Predictor.from_bytes(est.to_bytes()), kind, method)
    if rust is not None:
        with pytest.raises(tme.InputError) as rust_info:
            rust(Xb)
        assert str(rust_info.value) == expected
    if order == 2:  # flattened samples: the index in the caller's array
        with pytest.raises(tme.InputError, match=re.escape(f"at X[2, {1 * 4 + 3}]")):
            getattr(est, method)(Xb.reshape(4, -1))


@pytest.mark.parametrize("kind", KINDS)
def test_non_finite_scores_raise_input_error(kind):
    est, X = fitted(kind, 2)
    Xb = X[:3].copy()
    Xb[1, 0, 0] = np.nan
    y = est.predict(X[:3])
    with pytest.raises(tme.InputError, match=re.escape("found NaN at X[1, 0, 0]")):
        est.score(Xb, y)


# ------------------------------------------------------ 4. control integer arguments


@pytest.mark.parametrize(
    "n_channels",
    [-1, -(2**63), 2**64, 2**70, np.int64(-1), MAX_CHANNELS + 1],
    ids=["-1", "-2**63", "2**64", "2**70", "np.int64(-1)", "max+1"],
)
def test_filter_channel_counts_out_of_range_are_config_errors(n_channels):
    # the Rust constructor's own error for 0, to word every other one alike
    with pytest.raises(tme.ConfigError) as rust_info:
        tme._core.LowPassFilter(0, 1.0, 100.0)
    with pytest.raises(tme.ConfigError) as info:
        LowPassFilter(n_channels, 1.0, 100.0)
    expected = str(rust_info.value).replace("found 0", f"found {int(n_channels)}")
    assert str(info.value) == expected
    assert "`n_channels`" in str(info.value)


def test_filter_channel_cap_is_the_rust_one():
    with pytest.raises(tme.ConfigError) as rust_info:
        tme._core.LowPassFilter(MAX_CHANNELS + 1, 1.0, 100.0)
    with pytest.raises(tme.ConfigError) as info:
        LowPassFilter(MAX_CHANNELS + 1, 1.0, 100.0)
    assert str(info.value) == str(rust_info.value)
    assert LowPassFilter(np.int64(2), 1.0, 100.0).n_channels == 2


@pytest.mark.parametrize("n_channels", [1.5, "3", None])
def test_filter_channel_counts_of_the_wrong_type_stay_type_errors(n_channels):
    with pytest.raises(TypeError, match="cannot be interpreted as an integer"):
        LowPassFilter(n_channels, 1.0, 100.0)


@pytest.mark.parametrize("output", [-1, 2**64, 2**70, np.int64(-1)])
def test_config_output_indices_out_of_range_are_config_errors(output):
    # the other integers of the control classes: the channels' outputs
    d = base_config(filter=None)
    d["arm"]["forward"]["output"] = output
    with pytest.raises(tme.ConfigError, match=r"`arm\.forward\.output`: expected"):
        ControlConfig.from_dict(d)
