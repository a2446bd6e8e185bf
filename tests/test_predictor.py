"""tme.Predictor (the Rust core through tme._core): parity with the estimators and
the NumPy reference, input handling, errors, threads, properties."""

from __future__ import annotations

import ast
import doctest
import errno
import re
from concurrent.futures import ThreadPoolExecutor
from functools import cache
from pathlib import Path

import numpy as np
import pytest
import tme
from _tolerance import U32, forward_bounds
from conftest import low_rank
from tme.exceptions import (
    InputError,
    ModelFileNotFoundError,
    ModelFormatError,
    TmeError,
)

SHAPES = {1: (6,), 2: (3, 4), 3: (2, 3, 2)}
ORDERS = sorted(SHAPES)


def data(order: int, n: int = 160):
    """Samples with a non-zero mean (exercises the centering), two regimes told apart
    by a rank-1 gate, rank-1 experts with three outputs, and three noisy classes."""
    rng = np.random.default_rng(100 + order)
    shape = SHAPES[order]
    X = rng.normal(size=(n, *shape)) + 0.5
    flat = X.reshape(n, -1)
    gate = low_rank(rng, shape, 1)[0].reshape(-1)
    regime = (flat @ gate > np.median(flat @ gate)).astype(int)
    W = np.stack(
        [np.stack([low_rank(rng, shape, 1)[0].reshape(-1) for _ in range(3)])] * 2
    )
    W[1] = -W[1]
    Y = np.einsum("np,kjp->nkj", flat, W)[np.arange(n), regime]
    Y = Y + 0.1 * rng.normal(size=Y.shape)
    V = np.stack([low_rank(rng, shape, 1)[0].reshape(-1) for _ in range(3)])
    scores = flat @ V.T
    classes = np.argmax(scores + 2.0 * rng.normal(size=scores.shape), axis=1)
    return X, Y, regime, classes


@cache
def fitted(kind: str, order: int, multi: bool = True):
    """A small fitted estimator (cached: fitting dominates the suite's time) and X."""
    X, Y, regime, classes = data(order)
    rank = 1 if order == 1 else 2
    y = Y if multi else Y[:, 0]
    if kind == "trr":
        est = tme.TensorRidge(rank=rank, random_state=0).fit(X, y)
    elif kind == "tlr":
        est = tme.TensorLogisticRegression(rank=rank, alpha=1.0, random_state=0)
        est = est.fit(X, classes)
    else:
        est = tme.TensorMixtureOfExperts(
            n_experts=2, gate_rank=1, expert_rank=rank, random_state=0
        ).fit(X, y, init_labels=regime)
    return est, X


def close(actual, expected, bound):
    """Elementwise within ``bound``: _tolerance.forward_bounds, the rounding of two
    evaluations of the forward pass from the sizes and the absolute values of the
    terms they sum (the Rust core folds the mean into the bias and runs its own
    GEMV/GEMM, NumPy another order, so a prediction near 0 agrees only to that)."""
    err = np.abs(np.asarray(actual) - expected)
    assert np.all(err <= bound), f"max |error| / bound = {np.max(err / bound):.3g}"


CASES = [
    (kind, order, multi)
    for kind in ("tme", "trr", "tlr")
    for order in ORDERS
    for multi in ((True, False) if kind != "tlr" else (True,))
]


def case_id(case):
    kind, order, multi = case
    return f"{kind}-order{order}-{'multi' if multi else '1d'}"


@pytest.fixture(params=["to_predictor", "load"])
def source(request, tmp_path):
    """How the Predictor is made: from the bytes, or from a file written by save()."""

    def make(est):
        if request.param == "to_predictor":
            return est.to_predictor()
        path = tmp_path / "model.tme"
        est.save(path)
        return tme.Predictor.load(path)

    return make


# ------------------------------------------------------------------------- parity


@pytest.mark.parametrize("case", CASES, ids=case_id)
def test_parity_with_estimator_and_reference(case, source):
    kind, _, multi = case
    est, X = fitted(*case)
    predictor = source(est)
    ref = tme.reference_forward(est.to_bytes(), X)
    bound = forward_bounds(est.to_bytes(), X)

    y = predictor.predict(X)
    n_cols = 3 if kind == "tlr" else (3 if multi else 1)
    assert y.shape == (len(X), n_cols)
    assert y.dtype == np.float64
    close(y, ref["prediction"], bound["prediction"])
    if kind == "tlr":
        close(y, est.predict_proba(X), bound["prediction"])
        close(predictor.predict_proba(X), est.predict_proba(X), bound["prediction"])
        close(predictor.gate_probabilities(X), est.predict_proba(X), bound["gate"])
    else:
        close(y, est.predict(X).reshape(len(X), -1), bound["prediction"])
    if kind == "tme":
        close(predictor.gate_probabilities(X), est.gate_probabilities(X), bound["gate"])
        close(predictor.gate_probabilities(X), ref["gate"], bound["gate"])
        cov = predictor.predict_covariance(X)
        # The core computes sum_k g_k (Sigma_k + (mu_k - y)(mu_k - y)^T); the estimator
        # and the reference subtract y y^T from the second moment, which loses digits
        # relative to |y|^2: the bound covers the rounding of either form.
        g, mu = est.gate_probabilities(X), est.predict_experts(X)
        d = mu - est.predict(X).reshape(len(X), 1, -1)
        stable = np.einsum("nk,kij->nij", g, est.covariances_) + np.einsum(
            "nk,nki,nkj->nij", g, d, d
        )
        close(cov, stable, bound["covariance"])
        close(cov, est.predict_covariance(X), bound["covariance"])
        close(cov, ref["covariance"], bound["covariance"])
        for i in (0, 7):
            close(predictor.predict_covariance(X[i]), stable[i], bound["covariance"][i])
    if kind == "trr":
        np.testing.assert_array_equal(predictor.gate_probabilities(X), 1.0)

    buf = np.empty(predictor.prediction_len)
    for i in range(0, len(X), 9):
        x = np.ascontiguousarray(X[i])
        want, tol = ref["prediction"][i], bound["prediction"][i]
        close(predictor.predict_one(x), want, tol)
        assert predictor.predict_one(x, out=buf) is buf
        close(buf, want, tol)
        close(predictor.predict(x), want, tol)
        close(predictor.predict_one(x.reshape(-1)), want, tol)


def test_reference_itself_matches_the_estimator():
    # the two oracles of the parity test agree with each other
    est, X = fitted("tme", 2)
    bound = forward_bounds(est.to_bytes(), X)["prediction"]
    close(tme.reference_predict(est.to_bytes(), X), est.predict(X), bound)


# ----------------------------------------------------------------- input handling


@pytest.fixture(scope="module")
def tme2():
    est, X = fitted("tme", 2)
    return est.to_predictor(), X


def test_accepted_shapes(tme2):
    predictor, X = tme2
    n = len(X)
    batch = predictor.predict(X)
    flat = predictor.predict(X.reshape(n, -1))
    np.testing.assert_array_equal(flat, batch)
    assert batch.shape == (n, 3)
    one = predictor.predict(X[4])
    assert one.shape == (3,)
    np.testing.assert_array_equal(predictor.predict(X[4].reshape(-1)), one)
    tol = forward_bounds(fitted("tme", 2)[0].to_bytes(), X[4:5])["prediction"][0]
    close(one, batch[4], tol)
    assert predictor.gate_probabilities(X[4]).shape == (2,)
    assert predictor.gate_probabilities(X.reshape(n, -1)).shape == (n, 2)
    assert predictor.predict_covariance(X[4].reshape(-1)).shape == (3, 3)
    assert predictor.predict_covariance(X[:5]).shape == (5, 3, 3)
    assert predictor.predict(X[:0]).shape == (0, 3)
    assert predictor.predict(X[:1]).shape == (1, 3)


def test_order1_shapes():
    est, X = fitted("trr", 1, False)
    predictor = est.to_predictor()
    assert predictor.predict(X).shape == (len(X), 1)
    assert predictor.predict(X[0]).shape == (1,)
    assert predictor.predict_one(X[0]).shape == (1,)


def test_float32_int_and_list_are_converted(tme2):
    predictor, X = tme2
    X32 = X.astype(np.float32)
    y32 = predictor.predict(X32)
    # the conversion to float64 is exact ...
    np.testing.assert_array_equal(y32, predictor.predict(X32.astype(np.float64)))
    # ... and the float32 rounding of the input (U32 relative) is what they differ by
    bound = forward_bounds(fitted("tme", 2)[0].to_bytes(), X, x_err=U32)["prediction"]
    close(y32, predictor.predict(X), bound)
    assert not np.array_equal(y32, predictor.predict(X))

    Xi = np.round(X * 3).astype(np.int64)
    np.testing.assert_array_equal(
        predictor.predict(Xi), predictor.predict(Xi.astype(np.float64))
    )
    np.testing.assert_array_equal(
        predictor.predict(Xi.astype(np.int32)), predictor.predict(Xi)
    )
    np.testing.assert_array_equal(predictor.predict(X.tolist()), predictor.predict(X))
    np.testing.assert_array_equal(
        predictor.predict(X[0].tolist()), predictor.predict(X[0])
    )
    np.testing.assert_array_equal(
        predictor.gate_probabilities(X32), predictor.gate_probabilities(X32 * 1.0)
    )


def test_layouts_give_identical_results(tme2):
    predictor, X = tme2
    expected = predictor.predict(X)
    fortran = np.asfortranarray(X)
    assert not fortran.flags.c_contiguous
    np.testing.assert_array_equal(predictor.predict(fortran), expected)

    wide = np.zeros((len(X), 3, 8))
    wide[:, :, ::2] = X
    strided = wide[:, :, ::2]
    assert not strided.flags.c_contiguous
    np.testing.assert_array_equal(predictor.predict(strided), expected)
    np.testing.assert_array_equal(predictor.predict(X[::-1]), expected[::-1])
    np.testing.assert_array_equal(
        predictor.predict_covariance(fortran), predictor.predict_covariance(X)
    )
    big_endian = X.astype(">f8")
    np.testing.assert_array_equal(predictor.predict(big_endian), expected)


def test_fast_path_reads_the_callers_array_in_place(tme2):
    # the f64 C-contiguous input is not copied: a read-only view works and is not
    # modified, and the result does not alias the input
    predictor, X = tme2
    view = X.copy()
    view.flags.writeable = False
    y = predictor.predict(view)
    np.testing.assert_array_equal(view, X)
    assert not np.shares_memory(y, view)
    assert y.flags.writeable and y.flags.c_contiguous


@pytest.mark.parametrize(
    "shape",
    [(5, 3, 5), (5, 13), (5, 4, 3), (4, 3), (11,), (5, 1, 3, 4), (3,), ()],
    ids=str,
)
def test_wrong_shapes_raise_input_error(tme2, shape):
    predictor, _ = tme2
    bad = np.zeros(shape)
    for method in (
        predictor.predict,
        predictor.gate_probabilities,
        predictor.predict_covariance,
    ):
        with pytest.raises(InputError) as info:
            method(bad)
        assert isinstance(info.value, ValueError)
        assert isinstance(info.value, TmeError)
        message = str(info.value)
        forms = "(n, 3, 4), (n, 12), (3, 4) or (12,)"
        assert f"expected an array of shape {forms}" in message
        assert f"found shape {shape}" in message


@pytest.mark.parametrize(
    ("values", "dtype_name"),
    [
        (np.zeros((2, 3, 4), dtype=np.complex128), "complex128"),
        (np.zeros((2, 3, 4), dtype=bool), "bool"),
        (np.zeros((2, 3, 4), dtype=object), "object"),
        (np.full((2, 3, 4), "1.0"), "<U3"),
        ([[[1j] * 4] * 3] * 2, "complex128"),
    ],
    ids=["complex", "bool", "object", "str", "list-of-complex"],
)
def test_non_real_dtypes_are_rejected(tme2, values, dtype_name):
    predictor, _ = tme2
    with pytest.raises(InputError, match="expected real numbers") as info:
        predictor.predict(values)
    assert f"found dtype {dtype_name}" in str(info.value)


def test_ragged_list_is_an_input_error(tme2):
    predictor, _ = tme2
    with pytest.raises(InputError, match="cannot read as an array") as info:
        predictor.predict([[1.0, 2.0], [3.0]])
    assert isinstance(info.value.__cause__, ValueError)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_input_names_the_index(tme2, bad):
    predictor, X = tme2
    Xb = X[:6].copy()
    Xb[2, 1, 3] = bad
    text = {"nan": "NaN", "inf": "inf", "-inf": "-inf"}[str(bad)]
    with pytest.raises(InputError, match=re.escape(f"found {text} at X[2, 1, 3]")):
        predictor.predict(Xb)
    with pytest.raises(InputError, match=re.escape("at X[2, 1, 3] (flat index 31)")):
        predictor.gate_probabilities(Xb)
    with pytest.raises(InputError, match=re.escape("at X[2, 1, 3]")):
        predictor.predict_covariance(Xb)
    with pytest.raises(InputError, match=re.escape("at X[1, 3]")):
        predictor.predict(Xb[2])
    with pytest.raises(InputError, match=re.escape("at X[2, 7]")):
        predictor.predict(Xb.reshape(6, -1))
    buf = np.full(3, 7.0)
    with pytest.raises(InputError, match=re.escape(f"found {text} at x[1, 3]")):
        predictor.predict_one(Xb[2], out=buf)
    np.testing.assert_array_equal(buf, 7.0)  # untouched on error


def test_overflow_is_an_input_error(tme2):
    predictor, X = tme2
    est = fitted("tme", 2)[0]
    w = est._expert_weights[0, 0]
    assert np.abs(w).sum() > 1.1  # so that <w, x> leaves the float64 range
    x = np.ascontiguousarray((1.7e308 * np.sign(w)).reshape(3, 4))
    assert np.isfinite(x).all()
    with pytest.raises(InputError, match="predict: an intermediate result overflowed"):
        predictor.predict(np.stack([X[0], x]))
    buf = np.full(3, 7.0)
    with pytest.raises(InputError, match="predict_one: an intermediate result"):
        predictor.predict_one(x, out=buf)
    np.testing.assert_array_equal(buf, 7.0)


def test_predict_one_writes_in_place_and_returns_out(tme2):
    predictor, X = tme2
    x = np.ascontiguousarray(X[3])
    buf = np.zeros(3)
    result = predictor.predict_one(x, out=buf)
    assert result is buf
    tol = forward_bounds(fitted("tme", 2)[0].to_bytes(), X)["prediction"][3]
    close(buf, predictor.predict(x), tol)
    # a view into a larger buffer works too, and only its part is written
    big = np.zeros(5)
    assert predictor.predict_one(x, out=big[1:4]).base is big
    close(big[1:4], buf, tol)
    assert big[0] == 0.0 and big[4] == 0.0
    fresh = predictor.predict_one(x)
    assert fresh is not buf
    np.testing.assert_array_equal(fresh, buf)


def test_predict_one_with_out_allocates_nothing(tme2):
    """The control-loop path: no Python or NumPy allocation per call with out=."""
    import itertools
    import tracemalloc

    predictor, X = tme2
    x = np.ascontiguousarray(X[0])
    buf = np.zeros(3)

    def peak_excess(out: np.ndarray | None) -> int:
        for _ in range(100):  # warm up caches and free lists
            predictor.predict_one(x, out=out)
        tracemalloc.start()
        try:
            tracemalloc.reset_peak()
            start, _ = tracemalloc.get_traced_memory()
            calls = itertools.repeat(None, 5_000)  # no int objects per iteration
            for _ in calls:
                predictor.predict_one(x, out=out)
            return tracemalloc.get_traced_memory()[1] - start
        finally:
            tracemalloc.stop()

    # the only block that may appear is the 48-byte iterator of the loop itself;
    # a call that allocated its result would keep one array (>= 100 bytes) alive
    assert peak_excess(buf) <= 64
    assert peak_excess(None) >= 100  # the measurement does see an allocation


@pytest.mark.parametrize(
    ("make_out", "found"),
    [
        (lambda: np.empty(4), "found shape (4,)"),
        (lambda: np.empty(2), "found shape (2,)"),
        (lambda: np.empty((1, 3)), "found shape (1, 3)"),
        (lambda: np.empty(3, dtype=np.float32), "found dtype float32"),
        (lambda: np.empty(3, dtype=np.int64), "found dtype int64"),
        (lambda: np.empty(6)[::2], "found a strided or unaligned view"),
        (lambda: [0.0, 0.0, 0.0], "found a list"),
    ],
    ids=["long", "short", "2d", "float32", "int", "strided", "list"],
)
def test_predict_one_rejects_bad_out(tme2, make_out, found):
    predictor, X = tme2
    with pytest.raises(InputError) as info:
        predictor.predict_one(np.ascontiguousarray(X[0]), out=make_out())
    message = str(info.value)
    assert "`out`: expected a writeable float64 C-contiguous array of shape (3,)" in (
        message
    )
    assert found in message


def test_predict_one_rejects_read_only_and_overlapping_out(tme2):
    predictor, X = tme2
    frozen = np.zeros(3)
    frozen.flags.writeable = False
    with pytest.raises(InputError, match="read-only"):
        predictor.predict_one(np.ascontiguousarray(X[0]), out=frozen)
    shared = np.ascontiguousarray(X[0]).reshape(-1).copy()
    with pytest.raises(InputError, match="sharing memory"):
        predictor.predict_one(shared, out=shared[:3])


@pytest.mark.parametrize(
    ("make_x", "found"),
    [
        (lambda X: X[0].astype(np.float32), "found an ndarray of dtype float32"),
        (lambda X: X[0].tolist(), "found a list"),
        (lambda X: np.asfortranarray(X[0]), "C-contiguous"),
        (lambda X: X[:2], "found shape (2, 3, 4)"),
        (lambda X: X[0].T.copy(), "found shape (4, 3)"),
    ],
    ids=["float32", "list", "fortran", "batch", "transposed"],
)
def test_predict_one_does_not_convert(tme2, make_x, found):
    predictor, X = tme2
    with pytest.raises(InputError) as info:
        predictor.predict_one(make_x(X))
    assert found in str(info.value)


def test_predict_one_message_says_what_to_pass(tme2):
    predictor, X = tme2
    with pytest.raises(InputError, match=r"numpy\.ascontiguousarray\(x, dtype="):
        predictor.predict_one(X[0].astype(np.float32))


# ------------------------------------------------------------------------- errors


def test_missing_path(tmp_path):
    path = tmp_path / "missing.tme"
    with pytest.raises(FileNotFoundError) as info:
        tme.Predictor.load(path)
    err = info.value
    assert isinstance(err, ModelFileNotFoundError)
    assert isinstance(err, TmeError)
    assert err.errno == errno.ENOENT
    assert err.filename == str(path)
    with pytest.raises(ModelFileNotFoundError):
        tme.Predictor.load(str(path))


def test_directory_is_a_path_error(tmp_path):
    # Refused by its type before it is opened: a tme.PathError, which is an OSError.
    with pytest.raises(tme.PathError, match="regular file, found a directory"):
        tme.Predictor.load(tmp_path)
    with pytest.raises(OSError):
        tme.Predictor.load(tmp_path)


def test_corrupt_bytes_raise_model_format_error(tmp_path):
    good = fitted("trr", 2)[0].to_bytes()
    with pytest.raises(ModelFormatError, match="truncated") as info:
        tme.Predictor.from_bytes(good[:-3])
    assert isinstance(info.value, ValueError)
    assert isinstance(info.value, TmeError)
    with pytest.raises(ModelFormatError, match="truncated"):
        tme.Predictor.from_bytes(b"abc")
    assert b'"format_version":"1"' in good
    wrong_version = good.replace(b'"format_version":"1"', b'"format_version":"9"')
    with pytest.raises(ModelFormatError, match="format_version"):
        tme.Predictor.from_bytes(wrong_version)
    path = tmp_path / "corrupt.tme"
    path.write_bytes(wrong_version)
    with pytest.raises(ModelFormatError, match="format_version"):
        tme.Predictor.load(path)
    with pytest.raises(TypeError):
        tme.Predictor.from_bytes(bytearray(good))  # type: ignore[arg-type]


def test_operations_the_model_kind_lacks():
    tlr = fitted("tlr", 2)[0].to_predictor()
    assert issubclass(tme.UnsupportedOperationError, TypeError)
    with pytest.raises(
        tme.UnsupportedOperationError,
        match="predict_covariance is not available for a tlr",
    ):
        tlr.predict_covariance(fitted("tlr", 2)[1])
    trr = fitted("trr", 2)[0].to_predictor()
    assert not trr.has_predictive_covariance
    with pytest.raises(TmeError, match="it is for tlr models") as info:
        trr.predict_proba(fitted("trr", 2)[1])
    # the arguments were fine: not an InputError / ValueError
    assert not isinstance(info.value, ValueError)
    with pytest.raises(TmeError, match="no expert covariance"):
        trr.predict_covariance(fitted("trr", 2)[1])
    tme_p = fitted("tme", 2)[0].to_predictor()
    with pytest.raises(TmeError, match="predict_proba is not available for a tme"):
        tme_p.predict_proba(fitted("tme", 2)[1])


# ------------------------------------------------------------------------ threads


def test_one_predictor_shared_by_threads():
    predictor = fitted("tme", 2)[0].to_predictor()
    rng = np.random.default_rng(7)
    # large enough for the batch call to release the GIL (n * P * C >= 2**18)
    big = rng.normal(size=(6000, 3, 4))
    rows = [np.ascontiguousarray(x) for x in big[:400]]
    expected_batch = predictor.predict(big)
    expected_rows = [predictor.predict_one(x) for x in rows]
    expected_cov = predictor.predict_covariance(big[:50])

    def batch(_):
        return predictor.predict(big)

    def one(i):
        out = np.empty(3)
        return predictor.predict_one(rows[i], out=out), predictor.predict(rows[i])

    def cov(_):
        return predictor.predict_covariance(big[:50])

    with ThreadPoolExecutor(8) as pool:
        batches = [pool.submit(batch, i) for i in range(16)]
        ones = [pool.submit(one, i) for i in range(len(rows))]
        covs = [pool.submit(cov, i) for i in range(8)]
        for f in batches:
            np.testing.assert_array_equal(f.result(), expected_batch)
        for i, f in enumerate(ones):
            fast, single = f.result()
            np.testing.assert_array_equal(fast, expected_rows[i])
            np.testing.assert_array_equal(single, expected_rows[i])
        for f in covs:
            np.testing.assert_array_equal(f.result(), expected_cov)


# ------------------------------------------------------------ properties and repr


@pytest.mark.parametrize(
    ("case", "props", "text"),
    [
        (
            ("tme", 2, True),
            dict(input_shape=(3, 4), n_inputs=12, n_experts=2, n_outputs=3),
            "Predictor(kind='tme', input_shape=(3, 4), n_experts=2, n_outputs=3)",
        ),
        (
            ("trr", 1, False),
            dict(input_shape=(6,), n_inputs=6, n_experts=1, n_outputs=1),
            "Predictor(kind='trr', input_shape=(6,), n_experts=1, n_outputs=1)",
        ),
        (
            ("tlr", 3, True),
            dict(input_shape=(2, 3, 2), n_inputs=12, n_experts=3, n_outputs=0),
            "Predictor(kind='tlr', input_shape=(2, 3, 2), n_experts=3, n_outputs=0)",
        ),
    ],
    ids=["tme", "trr", "tlr"],
)
def test_properties_and_repr(case, props, text):
    predictor = fitted(*case)[0].to_predictor()
    kind = case[0]
    assert predictor.kind == kind
    for name, value in props.items():
        got = getattr(predictor, name)
        assert got == value, name
        assert type(got) is type(value), name
    assert all(type(i) is int for i in predictor.input_shape)
    assert predictor.prediction_len == (3 if kind == "tlr" else props["n_outputs"])
    assert predictor.has_predictive_covariance is (kind == "tme")
    assert repr(predictor) == text
    with pytest.raises(AttributeError):
        predictor.n_experts = 5  # type: ignore[misc]


def test_class_is_exported_and_not_constructible():
    from tme import _core

    assert tme.Predictor is _core.Predictor
    assert tme.Predictor.__module__ == "tme._core"
    assert _core.version() == _core.__version__
    with pytest.raises(TypeError):
        tme.Predictor()  # type: ignore[call-arg]


def _runtime_docs() -> dict[str, str | None]:
    """The docstrings of the compiled module (written as the Rust `///` comments), by
    qualified name: its functions, classes, and their public methods and properties."""
    from tme import _core

    docs: dict[str, str | None] = {}
    for name in _core.__all__:
        obj = getattr(_core, name)
        if not callable(obj):  # __version__
            continue
        docs[name] = obj.__doc__
        if isinstance(obj, type):
            for attr in vars(obj):
                if not attr.startswith("_"):
                    docs[f"{name}.{attr}"] = getattr(obj, attr).__doc__
    return docs


def _stub_docs() -> dict[str, str]:
    """The docstrings of ``_core.pyi``, by qualified name."""
    stub = Path(tme.__file__).parent / "_core.pyi"
    docs: dict[str, str] = {}

    def visit(body: list[ast.stmt], prefix: str) -> None:
        for node in body:
            if isinstance(node, ast.FunctionDef | ast.ClassDef):
                name = prefix + node.name
                doc = ast.get_docstring(node)
                if doc is not None and not node.name.startswith("_"):
                    docs[name] = doc
                if isinstance(node, ast.ClassDef):
                    visit(node.body, name + ".")

    visit(ast.parse(stub.read_text()).body, "")
    return docs


def test_stub_docstrings_are_the_first_lines_of_the_runtime_ones():
    # One source: the Rust doc comments; the stub repeats their first paragraph.
    assert (Path(tme.__file__).parent / "py.typed").exists()
    runtime, stub = _runtime_docs(), _stub_docs()
    assert set(stub) <= set(runtime), set(stub) - set(runtime)
    for name, doc in runtime.items():
        assert doc, f"{name} has no docstring"
        first = " ".join(doc.split("\n\n", 1)[0].split())
        assert stub.get(name) == first, name


def test_runtime_docstring_examples_run():
    parser, runner = doctest.DocTestParser(), doctest.DocTestRunner()
    for name, doc in _runtime_docs().items():
        if doc and ">>>" in doc:
            runner.run(parser.get_doctest(doc, {}, name, None, 0))
    result = runner.summarize(verbose=False)
    assert result.attempted >= 40
    assert result.failed == 0


def test_unaligned_input_is_copied_not_refused(tme2):
    predictor, X = tme2
    flat = np.ascontiguousarray(X.reshape(len(X), -1))
    raw = np.zeros(flat.nbytes + 1, dtype=np.uint8)[1:]
    unaligned = raw.view(np.float64).reshape(flat.shape)
    unaligned[...] = flat
    assert not unaligned.flags.aligned
    np.testing.assert_array_equal(predictor.predict(unaligned), predictor.predict(flat))
    np.testing.assert_array_equal(
        predictor.gate_probabilities(unaligned), predictor.gate_probabilities(flat)
    )
