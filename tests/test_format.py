"""Model file format v1 (docs/format.md): writing, reading, validating and the
NumPy reference forward pass of ``tme.io``.

Every expected value here is computed independently of the code under test (own
folding of the CP factors, own forward pass), never copied from a previous run.
"""

from __future__ import annotations

import json
import os
import re
import struct
import time
import tracemalloc
from functools import cache

import numpy as np
import pytest
import tme
from _tolerance import fold_bounds, forward_bounds
from safetensors.numpy import save as st_save
from sklearn.base import clone
from tme.io import model_bytes, read_model
from tme.reference import reference_forward, reference_predict

SHAPES = {1: (6,), 2: (3, 4), 3: (2, 3, 2)}
N_SAMPLES = 100
TLR_CLASSES = ("a", "b", "c")
TME_EXPERT_RANKS = (1, 2)
GATE_RANK = 2
RIDGE_RANK = 2


# --------------------------------------------------------------------------- helpers


def cp_tensor(
    rng: np.random.Generator, shape: tuple[int, ...], rank: int
) -> np.ndarray:
    """A random dense tensor of CP rank ``rank``, flattened in C order."""
    total = np.zeros(shape)
    for _ in range(rank):
        t = rng.normal(size=shape[0])
        for i_d in shape[1:]:
            t = np.multiply.outer(t, rng.normal(size=i_d))
        total += t
    return total.reshape(-1)


def fold(factors: list[np.ndarray], group: int) -> np.ndarray:
    """Dense weight tensor of one group from (G, R, I_d) factors: the sum over r of
    the outer products factor_0[g, r] o factor_1[g, r] o ... (own loop)."""
    shape = tuple(f.shape[2] for f in factors)
    total = np.zeros(shape)
    for r in range(factors[0].shape[1]):
        t = factors[0][group, r]
        for f in factors[1:]:
            t = np.multiply.outer(t, f[group, r])
        total = total + t
    return total


def dense_rows(factors: list[np.ndarray]) -> np.ndarray:
    """(G, P) matrix of flattened (C order) dense weights of every group."""
    return np.stack(
        [fold(factors, g).reshape(-1, order="C") for g in range(len(factors[0]))]
    )


def file_factors(
    tensors: dict[str, np.ndarray], prefix: str, order: int
) -> list[np.ndarray]:
    return [tensors[f"{prefix}.factor.{d}"] for d in range(order)]


def softmax_rows(z: np.ndarray) -> np.ndarray:
    z = z - z.max(axis=1, keepdims=True)
    e = np.exp(z)
    return e / e.sum(axis=1, keepdims=True)


def assert_close(actual, desired, bound):
    """Elementwise within ``bound``, derived in tests/_tolerance.py from the sizes
    and the absolute values of the terms both computations sum (fold_bounds,
    forward_bounds): two orders of the same sums differ by that, not by 1e-12."""
    actual = np.asarray(actual)
    desired = np.asarray(desired)
    assert actual.shape == desired.shape
    err = np.abs(actual - desired)
    assert np.all(err <= bound), f"max |error| / bound = {np.max(err / bound):.3g}"


def own_forward(
    tensors: dict[str, np.ndarray], meta: dict[str, str], X: np.ndarray
) -> dict:
    """Forward pass of a model file from its tensors, written independently of
    tme.io (own folding, own softmax, own mixture moments)."""
    shape = tuple(json.loads(meta["input_shape"]))
    order = len(shape)
    kind = meta["model"]
    k = int(meta["n_experts"])
    x = np.asarray(X, dtype=float).reshape(len(X), -1)
    mean = tensors.get("input.mean", np.zeros(shape)).reshape(-1)
    xc = x - mean
    out = {}
    if kind in ("tme", "tlr"):
        v = dense_rows(file_factors(tensors, "gate", order))
        out["gate"] = softmax_rows(xc @ v.T + tensors["gate.bias"])
    if kind in ("tme", "trr"):
        mus = []
        for e in range(k):
            w = dense_rows(file_factors(tensors, f"expert.{e}", order))
            mus.append(xc @ w.T + tensors[f"expert.{e}.bias"])
        out["experts"] = np.stack(mus, axis=1)  # (n, K, J)
    if kind == "tme":
        g, mu = out["gate"], out["experts"]
        n, _, j = mu.shape
        y = np.zeros((n, j))
        for e in range(k):
            y += g[:, e : e + 1] * mu[:, e]
        cov = np.zeros((n, j, j))
        for i in range(n):
            second = np.zeros((j, j))
            for e in range(k):
                m = mu[i, e]
                second += g[i, e] * (tensors[f"expert.{e}.covariance"] + np.outer(m, m))
            cov[i] = second - np.outer(y[i], y[i])
        out["prediction"], out["covariance"] = y, cov
    elif kind == "trr":
        out["prediction"] = out["experts"][:, 0]
    else:
        out["prediction"] = out["gate"]
    return out


# ------------------------------------------------------------------------ fixtures


@cache
def dataset(order: int, target_ndim: int, seed: int = 7):
    """Inputs, ridge targets, class labels, mixture targets and expert labels."""
    shape = SHAPES[order]
    rng = np.random.default_rng(seed + 10 * order + target_ndim)
    X = rng.normal(size=(N_SAMPLES, *shape))
    xf = X.reshape(N_SAMPLES, -1)
    j = 1 if target_ndim == 1 else 2
    w_ridge = np.stack([cp_tensor(rng, shape, RIDGE_RANK) for _ in range(j)])
    y_ridge = xf @ w_ridge.T + 0.5 + 0.05 * rng.normal(size=(N_SAMPLES, j))
    # Three classes from two class tensors plus a reference class.
    logits = np.c_[
        xf @ cp_tensor(rng, shape, 1),
        xf @ cp_tensor(rng, shape, 1),
        np.zeros(N_SAMPLES),
    ]
    labels = np.asarray(TLR_CLASSES)[
        np.argmax(2.0 * logits + rng.normal(size=logits.shape), axis=1)
    ]
    # Two experts with ranks 1 and 2, chosen by the sign of a rank-1 contraction.
    side = (xf @ cp_tensor(rng, shape, 1) > 0).astype(np.int64)
    mu0 = xf @ np.stack([cp_tensor(rng, shape, 1) for _ in range(j)]).T + 1.0
    mu1 = xf @ np.stack([cp_tensor(rng, shape, 2) for _ in range(j)]).T - 1.0
    y_tme = np.where(side[:, None] == 0, mu0, mu1) + 0.05 * rng.normal(
        size=(N_SAMPLES, j)
    )
    if target_ndim == 1:
        y_ridge, y_tme = y_ridge[:, 0], y_tme[:, 0]
    return X, y_ridge, labels, y_tme, side


@cache
def fitted(kind: str, order: int, target_ndim: int = 2):
    """A fitted estimator (cached; tests must not modify it) and its inputs."""
    X, y_ridge, labels, y_tme, side = dataset(order, target_ndim)
    if kind == "trr":
        est = tme.TensorRidge(rank=RIDGE_RANK, alpha=1e-2, random_state=0).fit(
            X, y_ridge
        )
    elif kind == "tlr":
        est = tme.TensorLogisticRegression(rank=GATE_RANK, alpha=0.1, random_state=0)
        est.fit(X, labels)
    else:
        est = tme.TensorMixtureOfExperts(
            n_experts=2,
            gate_rank=GATE_RANK,
            expert_rank=TME_EXPERT_RANKS,
            max_iter=300,
            tol=1e-4,
            random_state=0,
        ).fit(X, y_tme, init_labels=side)
    return est, X


@cache
def valid_tme_bytes() -> bytes:
    """A valid 2-expert, order-2, 2-output mixture model file."""
    est, _ = fitted("tme", 2, 2)
    return est.to_bytes()


def parts(data: bytes | None = None) -> tuple[dict[str, np.ndarray], dict[str, str]]:
    """Editable copies of a valid file's tensors and metadata, without its digest
    (which an edit would break): the files built from them test the checks behind
    the digest (tests/test_digest.py tests the digest)."""
    m = read_model(valid_tme_bytes() if data is None else data)
    meta = {k: v for k, v in m.metadata.items() if k != "digest"}
    return {k: np.array(v, copy=True) for k, v in m.tensors.items()}, meta


def rebuild(tensors: dict[str, np.ndarray], meta: dict[str, str]) -> bytes:
    return st_save(
        {k: np.ascontiguousarray(v) for k, v in tensors.items()}, metadata=meta
    )


def raw_file(header: bytes, body: bytes = b"") -> bytes:
    """Hand-made file: 8-byte little-endian header length, header, data."""
    return struct.pack("<Q", len(header)) + header + body


def assert_format_error(
    data: bytes, pattern: str, expect: tuple[str, str | None] | None = None
) -> tme.ModelFormatError:
    """The error reading `data` gives; `expect`, when given, is its (kind, subject)."""
    with pytest.raises(tme.ModelFormatError, match=pattern) as info:
        read_model(data)
    assert isinstance(info.value, ValueError)
    assert isinstance(info.value, tme.TmeError)
    if expect is not None:
        assert (info.value.kind, info.value.subject) == expect
    return info.value


ROUND_TRIP_CASES = [
    *[("trr", o, t) for o in (1, 2, 3) for t in (1, 2)],
    *[("tlr", o, 1) for o in (1, 2, 3)],
    *[("tme", o, t) for o in (1, 2, 3) for t in (1, 2)],
]
CASE_IDS = [f"{k}-order{o}-y{t}d" for k, o, t in ROUND_TRIP_CASES]


def expected_tensors(kind: str, est) -> dict[str, tuple[int, ...]]:
    """Tensor names and shapes from the table of docs/format.md (Tensors), from the
    estimator's attributes."""
    shape = tuple(est.input_shape_)
    out = {"input.mean": shape}
    if kind == "tlr":
        k = len(est.classes_)
        out["gate.bias"] = (k,)
        for d, i_d in enumerate(shape):
            out[f"gate.factor.{d}"] = (k, est.rank, i_d)
    elif kind == "trr":
        j = len(est.bias_)
        out["expert.0.bias"] = (j,)
        for d, i_d in enumerate(shape):
            out[f"expert.0.factor.{d}"] = (j, est.rank, i_d)
    else:
        k = est.n_experts
        j = est.covariances_.shape[1]
        out["gate.bias"] = (k,)
        for d, i_d in enumerate(shape):
            out[f"gate.factor.{d}"] = (k, est.gate_rank, i_d)
        for e in range(k):
            out[f"expert.{e}.bias"] = (j,)
            for d, i_d in enumerate(shape):
                out[f"expert.{e}.factor.{d}"] = (j, TME_EXPERT_RANKS[e], i_d)
            out[f"expert.{e}.covariance"] = (j, j)
    return out


# ----------------------------------------------------------------------- round trip


@pytest.mark.parametrize(
    ("kind", "order", "target_ndim"), ROUND_TRIP_CASES, ids=CASE_IDS
)
def test_round_trip_predictions_identical(tmp_path, kind, order, target_ndim):
    est, X = fitted(kind, order, target_ndim)
    path = tmp_path / f"{kind}.tme"
    returned = est.save(path)
    assert os.fspath(returned) == os.fspath(path)
    loaded = tme.load(path)
    assert type(loaded) is type(est)
    assert loaded.input_shape_ == tuple(SHAPES[order])
    assert loaded.n_features_in_ == est.n_features_in_
    X_new = np.random.default_rng(99).normal(size=(17, *SHAPES[order]))
    for data in (X, X_new, X_new.reshape(len(X_new), -1)):
        assert np.array_equal(loaded.predict(data), est.predict(data))
        if kind == "tlr":
            assert np.array_equal(loaded.predict_proba(data), est.predict_proba(data))
        if kind == "tme":
            assert np.array_equal(
                loaded.gate_probabilities(data), est.gate_probabilities(data)
            )
            assert np.array_equal(
                loaded.predict_covariance(data), est.predict_covariance(data)
            )
    if kind in ("trr", "tme"):
        assert loaded.predict(X).ndim == target_ndim


@pytest.mark.parametrize(
    ("kind", "order", "target_ndim"), ROUND_TRIP_CASES, ids=CASE_IDS
)
def test_metadata_and_tensor_layout(kind, order, target_ndim):
    est, _ = fitted(kind, order, target_ndim)
    m = read_model(est.to_bytes())
    meta = m.metadata
    assert meta["format"] == "tme"
    assert meta["format_version"] == "1"
    assert meta["model"] == kind
    assert json.loads(meta["input_shape"]) == list(SHAPES[order])
    if kind == "trr":
        k_expected = 1
        j_expected = 1 if target_ndim == 1 else 2
    elif kind == "tlr":
        k_expected, j_expected = len(TLR_CLASSES), 0
    else:
        k_expected = 2
        j_expected = 1 if target_ndim == 1 else 2
    assert meta["n_experts"] == str(k_expected)
    assert meta["n_outputs"] == str(j_expected)
    assert meta["producer"].startswith("tme ")
    assert (m.kind, m.input_shape, m.n_experts, m.n_outputs) == (
        kind,
        SHAPES[order],
        k_expected,
        j_expected,
    )

    expected = expected_tensors(kind, est)
    assert set(m.tensors) == set(expected)
    for name, shape in expected.items():
        assert m.tensors[name].shape == shape, name
        assert m.tensors[name].dtype == np.float64, name


def test_tensor_names_of_two_expert_order2_mixture():
    """The names of the docs/format.md tensor table for K = 2, D = 2."""
    est, _ = fitted("tme", 2, 2)
    names = set(read_model(est.to_bytes()).tensors)
    assert names == {
        "input.mean",
        "gate.bias",
        "gate.factor.0",
        "gate.factor.1",
        "expert.0.bias",
        "expert.0.factor.0",
        "expert.0.factor.1",
        "expert.0.covariance",
        "expert.1.bias",
        "expert.1.factor.0",
        "expert.1.factor.1",
        "expert.1.covariance",
    }


@pytest.mark.parametrize("kind", ["trr", "tlr", "tme"])
def test_file_tensors_equal_estimator_attributes(kind):
    est, _ = fitted(kind, 3)
    t = read_model(est.to_bytes()).tensors
    assert np.array_equal(t["input.mean"], est.input_mean_)
    if kind == "trr":
        assert np.array_equal(t["expert.0.bias"], est.bias_)
        for d, f in enumerate(est.factors_):
            assert np.array_equal(t[f"expert.0.factor.{d}"], f)
    elif kind == "tlr":
        assert np.array_equal(t["gate.bias"], est.bias_)
        for d, f in enumerate(est.factors_):
            assert np.array_equal(t[f"gate.factor.{d}"], f)
    else:
        assert np.array_equal(t["gate.bias"], est.gate_bias_)
        for d, f in enumerate(est.gate_factors_):
            assert np.array_equal(t[f"gate.factor.{d}"], f)
        for e in range(est.n_experts):
            assert np.array_equal(t[f"expert.{e}.bias"], est.expert_bias_[e])
            assert np.array_equal(t[f"expert.{e}.covariance"], est.covariances_[e])
            for d, f in enumerate(est.expert_factors_[e]):
                assert np.array_equal(t[f"expert.{e}.factor.{d}"], f)


# ------------------------------------------------------------ independent dense check


@pytest.mark.parametrize("order", [1, 2, 3])
@pytest.mark.parametrize("target_ndim", [1, 2])
def test_dense_weight_from_file_equals_ridge_coef(order, target_ndim):
    est, X = fitted("trr", order, target_ndim)
    t = read_model(est.to_bytes()).tensors
    factors = file_factors(t, "expert.0", order)
    j = t["expert.0.bias"].shape[0]
    dense = np.stack([fold(factors, g) for g in range(j)])  # (J, *shape)
    coef = est.coef_ if target_ndim == 2 else est.coef_[None]
    w_tol, b_tol = fold_bounds(factors, t["expert.0.bias"], t["input.mean"].ravel())
    assert_close(coef, dense, w_tol.reshape(dense.shape))
    # intercept for raw inputs: bias - <W, mean>
    intercept = t["expert.0.bias"] - dense.reshape(j, -1) @ t["input.mean"].reshape(-1)
    assert_close(np.atleast_1d(est.intercept_), intercept, b_tol)
    # and the prediction from the independent fold
    pred = X.reshape(len(X), -1) @ dense.reshape(j, -1).T + intercept
    tol = forward_bounds(est.to_bytes(), X)["prediction"]
    assert_close(est.predict(X).reshape(len(X), -1), pred, tol)


@pytest.mark.parametrize("order", [1, 2, 3])
def test_dense_weight_from_file_equals_logistic_coef(order):
    est, _ = fitted("tlr", order)
    t = read_model(est.to_bytes()).tensors
    factors = file_factors(t, "gate", order)
    k = t["gate.bias"].shape[0]
    dense = np.stack([fold(factors, g) for g in range(k)])
    assert dense.shape == (k, *SHAPES[order])
    w_tol, b_tol = fold_bounds(factors, t["gate.bias"], t["input.mean"].ravel())
    assert_close(est.coef_, dense, w_tol.reshape(dense.shape))
    intercept = t["gate.bias"] - dense.reshape(k, -1) @ t["input.mean"].reshape(-1)
    assert_close(est.intercept_, intercept, b_tol)


@pytest.mark.parametrize(
    ("kind", "order", "target_ndim"), ROUND_TRIP_CASES, ids=CASE_IDS
)
def test_reference_predict_matches_estimator(kind, order, target_ndim):
    est, X = fitted(kind, order, target_ndim)
    data = est.to_bytes()
    ref = reference_predict(data, X)
    tol = forward_bounds(data, X)["prediction"]
    if kind == "tlr":
        assert_close(ref, est.predict_proba(X), tol)
    else:
        assert ref.shape == (len(X), int(read_model(data).n_outputs))
        assert_close(ref, est.predict(X).reshape(len(X), -1), tol)
    # a flattened X gives the same
    assert_close(reference_predict(data, X.reshape(len(X), -1)), ref, tol)


@pytest.mark.parametrize(
    ("kind", "order", "target_ndim"), ROUND_TRIP_CASES, ids=CASE_IDS
)
def test_reference_forward_matches_own_forward(kind, order, target_ndim):
    est, X = fitted(kind, order, target_ndim)
    data = est.to_bytes()
    tensors, meta = parts(data)
    mine = own_forward(tensors, meta, X)
    ref = reference_forward(data, X)
    assert set(mine) == set(ref)
    tol = forward_bounds(data, X)
    for key in mine:
        assert_close(ref[key], mine[key], tol[key])


@pytest.mark.parametrize("order", [1, 2, 3])
@pytest.mark.parametrize("target_ndim", [1, 2])
def test_reference_forward_mixture_covariance_and_gate(order, target_ndim):
    est, X = fitted("tme", order, target_ndim)
    out = reference_forward(est.to_bytes(), X)
    tol = forward_bounds(est.to_bytes(), X)
    assert_close(out["covariance"], est.predict_covariance(X), tol["covariance"])
    assert_close(out["gate"], est.gate_probabilities(X), tol["gate"])
    assert_close(out["experts"], est.predict_experts(X), tol["experts"])
    # the predictive covariance is symmetric positive semi-definite, up to its
    # rounding: asymmetry within the bound, eigenvalues within its norm (Weyl)
    cov = out["covariance"]
    assert_close(cov, np.swapaxes(cov, 1, 2), tol["covariance"])
    floor = np.linalg.norm(tol["covariance"], axis=(1, 2))
    assert np.all(np.linalg.eigvalsh(cov) >= -floor[:, None])


def test_reference_forward_accepts_path_and_model_file(tmp_path):
    est, X = fitted("tme", 2, 2)
    path = est.save(tmp_path / "m.tme")
    from_bytes = reference_forward(est.to_bytes(), X)
    for source in (path, str(path), read_model(path)):
        out = reference_forward(source, X)
        for key, value in from_bytes.items():
            assert np.array_equal(out[key], value)


def test_missing_input_mean_means_zero_centering():
    """``input.mean`` is optional: absent means zeros (docs/format.md, Tensors)."""
    tensors, meta = parts()
    del tensors["input.mean"]
    data = rebuild(tensors, meta)
    m = read_model(data)
    assert "input.mean" not in m.tensors
    assert np.array_equal(m.input_mean, np.zeros(m.input_shape))
    _, X = fitted("tme", 2, 2)
    mine = own_forward(tensors, meta, X)
    tol = forward_bounds(data, X)["prediction"]
    assert_close(reference_predict(data, X), mine["prediction"], tol)
    loaded_pred = tme.loading.from_model_file(m).predict(X)
    assert_close(loaded_pred, mine["prediction"], tol)


def test_ridge_file_accepts_optional_noise_covariance():
    est, X = fitted("trr", 2, 2)
    tensors, meta = parts(est.to_bytes())
    tensors["expert.0.covariance"] = np.array([[2.0, 0.3], [0.3, 1.0]])
    m = read_model(rebuild(tensors, meta))
    assert "expert.0.covariance" in m.tensors
    tol = forward_bounds(est.to_bytes(), X)["prediction"]
    assert_close(reference_predict(m, X), est.predict(X), tol)


# --------------------------------------------------------------- bytes and sources


def split_file(data: bytes) -> tuple[dict, bytes]:
    """(parsed JSON header, data section) of a safetensors file."""
    (n,) = struct.unpack("<Q", data[:8])
    return json.loads(data[8 : 8 + n]), data[8 + n :]


@pytest.mark.parametrize("kind", ["trr", "tlr", "tme"])
def test_saved_file_has_the_content_of_to_bytes(tmp_path, kind):
    """Same header (as JSON, key order aside), same data section."""
    est, _ = fitted(kind, 2)
    path = tmp_path / "model.tme"
    est.save(path)
    saved_header, saved_data = split_file(path.read_bytes())
    header, body = split_file(est.to_bytes())
    assert saved_header == header
    assert saved_data == body
    assert len(path.read_bytes()) == len(est.to_bytes())


@pytest.mark.parametrize("kind", ["trr", "tlr", "tme"])
def test_to_bytes_equals_saved_file(tmp_path, kind):
    """Byte for byte: the writer must be deterministic."""
    est, _ = fitted(kind, 2)
    path = tmp_path / "model.tme"
    est.save(path)
    assert path.read_bytes() == est.to_bytes()
    assert est.to_bytes() == est.to_bytes()


@pytest.mark.parametrize("kind", ["trr", "tlr", "tme"])
def test_read_model_accepts_path_and_bytes(tmp_path, kind):
    est, _ = fitted(kind, 2)
    path = tmp_path / "model.tme"
    est.save(path)
    data = est.to_bytes()
    models = [
        read_model(path),
        read_model(str(path)),
        read_model(data),
        read_model(bytearray(data)),
    ]
    first = models[0]
    for m in models[1:]:
        assert (m.kind, m.input_shape, m.n_experts, m.n_outputs) == (
            first.kind,
            first.input_shape,
            first.n_experts,
            first.n_outputs,
        )
        assert m.metadata == first.metadata
        assert set(m.tensors) == set(first.tensors)
        for name, arr in first.tensors.items():
            assert np.array_equal(m.tensors[name], arr)


def test_unfitted_estimator_cannot_be_serialised():
    from sklearn.exceptions import NotFittedError

    with pytest.raises(NotFittedError):
        tme.TensorRidge().to_bytes()


# ----------------------------------------------------------------- malformed files


def test_model_format_error_is_value_error():
    assert issubclass(tme.ModelFormatError, ValueError)
    assert issubclass(tme.ModelFormatError, tme.TmeError)


def test_valid_base_file_is_accepted():
    """The starting point of the malformed cases is itself valid."""
    tensors, meta = parts()
    m = read_model(rebuild(tensors, meta))
    assert m.kind == "tme" and m.n_experts == 2 and m.n_outputs == 2


def test_truncated_data_section():
    data = valid_tme_bytes()
    assert_format_error(
        data[:-16],
        rf"^invalid model file: file is truncated: the header declares {len(data)} "
        rf"bytes in all, found {len(data) - 16}$",
        expect=("truncated", None),
    )


def test_truncated_inside_header():
    data = valid_tme_bytes()
    (n,) = struct.unpack("<Q", data[:8])
    assert_format_error(
        data[:40],
        rf"^invalid model file: header length: the file declares a {n}-byte header, "
        r"but only 32 bytes follow the length prefix$",
        expect=("header_length", None),
    )


@pytest.mark.parametrize("n", [0, 1, 7])
def test_fewer_than_eight_bytes(n):
    assert_format_error(
        b"\x01" * n,
        r"^invalid model file: file is truncated: expected at least 8 bytes "
        rf"\(the header length\), found {n}$",
        expect=("truncated", None),
    )


def test_header_length_larger_than_file():
    header = b'{"__metadata__": {}}'
    data = struct.pack("<Q", len(header) + 100) + header
    assert_format_error(
        data,
        rf"^invalid model file: header length: the file declares a "
        rf"{len(header) + 100}-byte header, but only {len(header)} bytes follow",
        expect=("header_length", None),
    )


def test_header_length_beyond_cap():
    data = struct.pack("<Q", 2**63) + b"{}"
    cap = tme.io.limits()["max_header_bytes"]
    assert_format_error(
        data,
        rf"^invalid model file: header length: expected at most {cap} bytes, "
        rf"found {2**63}$",
        expect=("header_too_large", None),
    )


def test_header_not_json():
    assert_format_error(
        raw_file(b"this is not json"),
        r"^invalid model file: header: expected a safetensors JSON header, found ",
        expect=("invalid_header", None),
    )


def test_header_not_utf8():
    assert_format_error(
        raw_file(b"\xff\xfe{\x00}"),
        r"^invalid model file: header: expected UTF-8 JSON, found invalid UTF-8",
        expect=("invalid_header", None),
    )


def test_header_json_but_not_object():
    assert_format_error(
        raw_file(b"[1, 2, 3]"),
        r"^invalid model file: header: expected a safetensors JSON header, "
        r"found invalid type: sequence",
        expect=("invalid_header", None),
    )


def test_metadata_values_must_be_strings():
    header = json.dumps({"__metadata__": {"format": "tme", "n_experts": 2}}).encode()
    # the safetensors header parser refuses it, so the message names the value and
    # the expected type but not the key
    assert_format_error(
        raw_file(header),
        r"^invalid model file: header: expected a safetensors JSON header, "
        r"found invalid type: integer `2`, expected a string",
        expect=("invalid_header", None),
    )


def test_not_a_model_file_without_metadata():
    data = st_save({"x": np.zeros(3)})
    assert_format_error(data, r"metadata `format`")


def _edit_meta(**changes) -> bytes:
    tensors, meta = parts()
    for key, value in changes.items():
        if value is None:
            del meta[key]
        else:
            meta[key] = value
    return rebuild(tensors, meta)


def test_wrong_format():
    assert_format_error(
        _edit_meta(format="onnx"),
        r'metadata `format`: expected "tme", found "onnx"$',
        expect=("unknown_format", "format"),
    )


def test_unknown_format_version():
    assert_format_error(
        _edit_meta(format_version="2"),
        r'metadata `format_version`: expected "1" \(the only version this reader '
        r'knows\), found "2"$',
        expect=("unsupported_version", "format_version"),
    )


def test_missing_format_version():
    assert_format_error(_edit_meta(format_version=None), r"metadata `format_version`")


def test_unknown_model_kind():
    err = assert_format_error(_edit_meta(model="gmm"), r"metadata `model`")
    assert "gmm" in str(err)


def test_missing_n_outputs():
    assert_format_error(
        _edit_meta(n_outputs=None),
        r"metadata `n_outputs`: expected a string value, found none$",
        expect=("missing_metadata", "n_outputs"),
    )


@pytest.mark.parametrize("value", ["two", "2.5", "", "0x2"])
def test_non_integer_n_experts(value):
    assert_format_error(
        _edit_meta(n_experts=value),
        r"metadata `n_experts`: expected a non-negative decimal integer, "
        rf'found "{re.escape(value)}"$',
        expect=("invalid_metadata", "n_experts"),
    )


def test_zero_n_experts():
    assert_format_error(_edit_meta(n_experts="0"), r"metadata `n_experts`")


@pytest.mark.parametrize(
    "value",
    ['"3x4"', "12", '{"a": 3}', "[]", "not json", '[3, "4"]', "[3.0, 4]", "[true, 4]"],
)
def test_input_shape_not_a_list_of_ints(value):
    assert_format_error(_edit_meta(input_shape=value), r"metadata `input_shape`")


@pytest.mark.parametrize("value", ["[3, 0]", "[0, 4]", "[3, -4]"])
def test_input_shape_with_zero_or_negative(value):
    assert_format_error(_edit_meta(input_shape=value), r"metadata `input_shape`")


def test_missing_input_shape():
    assert_format_error(_edit_meta(input_shape=None), r"metadata `input_shape`")


@pytest.mark.parametrize(
    "name",
    [
        "gate.bias",
        "gate.factor.0",
        "gate.factor.1",
        "expert.0.bias",
        "expert.1.factor.0",
        "expert.1.factor.1",
        "expert.0.covariance",
    ],
)
def test_missing_required_tensor(name):
    tensors, meta = parts()
    del tensors[name]
    assert_format_error(rebuild(tensors, meta), rf"tensor `{re.escape(name)}`")


@pytest.mark.parametrize(
    ("name", "shape", "kind", "message"),
    [
        # an expert index >= n_experts is reported against the expert count
        (
            "expert.5.bias",
            (2,),
            "expert_count",
            "expected experts numbered 0..=1 (metadata `n_experts` = 2), "
            "found expert 5",
        ),
        (
            "gate.factor.2",
            (2, 2, 3),
            "unexpected_tensor",
            "not part of this model file (input_shape [3, 4] has 2 mode(s), "
            "so factors are numbered 0..=1)",
        ),
        (
            "extra",
            (1,),
            "unexpected_tensor",
            "not part of this model file (format v1 defines `input.mean`",
        ),
    ],
    ids=["expert.5.bias", "gate.factor.2", "extra"],
)
def test_unexpected_extra_tensor(name, shape, kind, message):
    tensors, meta = parts()
    tensors[name] = np.ones(shape)
    assert_format_error(
        rebuild(tensors, meta),
        rf"tensor `{re.escape(name)}`: {re.escape(message)}",
        expect=(kind, name),
    )


@pytest.mark.parametrize(
    ("name", "new_shape", "kind"),
    [
        ("expert.0.factor.1", lambda s: (s[0], s[1], s[2] + 1), "shape"),
        # a gate's leading dimension is the number of experts
        ("gate.factor.0", lambda s: (s[0] + 1, s[1], s[2]), "expert_count"),
        ("expert.1.bias", lambda s: (s[0] + 1,), "shape"),
        ("input.mean", lambda s: (s[1], s[0]), "shape"),
        ("expert.0.covariance", lambda s: (s[0], s[1] + 1), "shape"),
    ],
)
def test_wrong_tensor_shape(name, new_shape, kind):
    tensors, meta = parts()
    shape = tensors[name].shape
    tensors[name] = np.ones(new_shape(shape))
    err = assert_format_error(rebuild(tensors, meta), rf"tensor `{re.escape(name)}`")
    assert (err.kind, err.subject) == (kind, name)
    message = str(err)
    # mode 0 defines the rank, so its expected shape reads [K, R, I_0]
    dims = [
        "R" if name.endswith(".factor.0") and i == 1 else d for i, d in enumerate(shape)
    ]
    assert f"expected shape [{', '.join(map(str, dims))}]" in message
    assert message.endswith(f"found {list(new_shape(shape))}")


def test_factor_with_wrong_number_of_dimensions():
    tensors, meta = parts()
    tensors["gate.factor.0"] = tensors["gate.factor.0"][:, 0, :].copy()  # 2-D
    assert_format_error(rebuild(tensors, meta), r"tensor `gate\.factor\.0`")


def test_rank_mismatch_across_modes():
    tensors, meta = parts()
    k, _, i1 = tensors["gate.factor.1"].shape
    assert tensors["gate.factor.0"].shape[1] == 2
    tensors["gate.factor.1"] = np.ones((k, 3, i1))
    err = assert_format_error(rebuild(tensors, meta), r"tensor `gate\.factor\.1`")
    assert str([k, 2, i1]) in str(err) and str([k, 3, i1]) in str(err)


def test_expert_rank_mismatch_across_modes():
    tensors, meta = parts()
    j, rank, i1 = tensors["expert.1.factor.1"].shape
    tensors["expert.1.factor.1"] = np.ones((j, rank + 1, i1))
    assert_format_error(rebuild(tensors, meta), r"tensor `expert\.1\.factor\.1`")


def test_experts_may_have_different_ranks():
    tensors, _ = parts()
    assert (
        tensors["expert.0.factor.0"].shape[1] != tensors["expert.1.factor.0"].shape[1]
    )


def test_n_experts_larger_than_tensors():
    # metadata says 3 experts, file holds 2 experts' tensors (and a 2-class gate)
    assert_format_error(
        _edit_meta(n_experts="3"),
        r"tensor `(gate\.(bias|factor\.\d)|expert\.2\.[a-z.0-9]+)`",
    )


def test_n_experts_smaller_than_tensors():
    assert_format_error(
        _edit_meta(n_experts="1"),
        r"tensor `(gate\.(bias|factor\.\d)|expert\.1\.[a-z.0-9]+)`",
    )


def test_n_outputs_mismatch():
    assert_format_error(_edit_meta(n_outputs="3"), r"tensor `(expert\.\d\.[a-z.0-9]+)`")


@pytest.mark.parametrize(
    ("name", "index", "value"),
    [
        ("expert.0.factor.0", (1, 0, 2), np.nan),
        ("gate.bias", (1,), np.inf),
        ("input.mean", (2, 3), -np.inf),
        ("expert.1.covariance", (0, 1), np.nan),
    ],
)
def test_non_finite_value(name, index, value):
    tensors, meta = parts()
    tensors[name][index] = value
    flat = int(np.ravel_multi_index(index, tensors[name].shape))
    err = assert_format_error(
        rebuild(tensors, meta), rf"tensor `{re.escape(name)}`: expected finite values"
    )
    assert (err.kind, err.subject) == ("non_finite", name)
    found = "NaN" if np.isnan(value) else str(value)  # as Rust prints an f64
    assert str(err).endswith(f"found {found} at element {flat} (index {list(index)})")


@pytest.mark.parametrize("dtype", [np.float32, np.int64, np.float16])
def test_non_f64_tensor(dtype):
    tensors, meta = parts()
    tensors["gate.bias"] = tensors["gate.bias"].astype(dtype)
    assert_format_error(
        rebuild(tensors, meta), r"tensor `gate\.bias`: expected dtype F64"
    )


def test_non_symmetric_covariance():
    tensors, meta = parts()
    cov = tensors["expert.1.covariance"]
    cov[0, 1] += 0.5 * abs(cov[0, 0])
    assert_format_error(
        rebuild(tensors, meta), r"tensor `expert\.1\.covariance`: .*symmetric"
    )


def test_non_positive_definite_covariance():
    tensors, meta = parts()
    tensors["expert.0.covariance"] = np.array([[1.0, 2.0], [2.0, 1.0]])  # eigenvalue -1
    assert_format_error(
        rebuild(tensors, meta), r"tensor `expert\.0\.covariance`: .*positive definite"
    )


def test_zero_covariance_is_not_positive_definite():
    tensors, meta = parts()
    tensors["expert.0.covariance"] = np.zeros((2, 2))
    with pytest.raises(tme.ModelFormatError, match=r"tensor `expert\.0\.covariance`"):
        read_model(rebuild(tensors, meta))


def test_absurd_dimensions_fail_fast_without_allocating():
    data = _edit_meta(input_shape="[100000, 100000]")
    tracemalloc.start()
    start = time.perf_counter()
    try:
        with pytest.raises(tme.ModelFormatError) as info:
            read_model(data)
        elapsed = time.perf_counter() - start
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert (info.value.kind, info.value.subject) == ("too_large", "input_shape")
    cap = tme.io.limits()["max_inputs"]
    assert str(info.value).endswith(
        "metadata `input_shape`: number of inputs (product of the dimensions): "
        f'expected at most {cap}, found "[100000, 100000]"'
    )
    assert elapsed < 2.0
    assert peak < 50 * 2**20  # far below the 10**10 values declared


def test_absurd_dimensions_many_modes():
    # 12 modes (within the mode cap), each within the dimension cap: the product
    # is over the input cap; the message quotes the value shortened
    data = _edit_meta(input_shape=json.dumps([1000] * 12))
    cap = tme.io.limits()["max_inputs"]
    assert_format_error(
        data,
        r"metadata `input_shape`: number of inputs \(product of the dimensions\): "
        rf'expected at most {cap}, found "\[1000, 1000, [0-9, ]*"\.\.\.$',
        expect=("too_large", "input_shape"),
    )


def test_trr_with_several_experts_rejected():
    est, _ = fitted("trr", 2, 2)
    tensors, meta = parts(est.to_bytes())
    meta["n_experts"] = "2"
    assert_format_error(rebuild(tensors, meta), r"metadata `n_experts`")


def test_tlr_with_outputs_rejected():
    est, _ = fitted("tlr", 2)
    tensors, meta = parts(est.to_bytes())
    meta["n_outputs"] = "1"
    assert_format_error(rebuild(tensors, meta), r"n_outputs")


def test_load_rejects_malformed_file(tmp_path):
    path = tmp_path / "bad.tme"
    path.write_bytes(_edit_meta(format_version="2"))
    with pytest.raises(tme.ModelFormatError, match=r"metadata `format_version`"):
        tme.load(path)


def test_random_bytes_rejected():
    data = np.random.default_rng(3).integers(0, 256, size=300, dtype=np.uint8).tobytes()
    with pytest.raises(tme.ModelFormatError):
        read_model(data)


# --------------------------------------------------------------------- missing path


def test_missing_path(tmp_path):
    path = tmp_path / "does-not-exist.tme"
    with pytest.raises(FileNotFoundError):
        tme.load(path)
    with pytest.raises(FileNotFoundError):
        read_model(path)
    with pytest.raises(FileNotFoundError):
        read_model(str(path))


# ---------------------------------------------------------------------- atomic save


def _fresh_ridge(seed: int) -> tuple[tme.TensorRidge, np.ndarray]:
    rng = np.random.default_rng(seed)
    X = rng.normal(size=(60, 3, 4))
    y = X.reshape(60, -1) @ cp_tensor(rng, (3, 4), 1) + 0.01 * rng.normal(size=60)
    return tme.TensorRidge(rank=1, random_state=0).fit(X, y), X


def _replaced_file(
    path, seed: int
) -> tuple[tme.TensorRidge, tme.TensorRidge, np.ndarray, bytes]:
    """A ridge (``seed``) saved at ``path`` and another (``seed + 1``) to save over
    it: ``(old, new, X of old, the file's bytes)``."""
    old, X = _fresh_ridge(seed)
    new, _ = _fresh_ridge(seed + 1)
    old.save(path)
    return old, new, X, path.read_bytes()


def test_failed_serialisation_keeps_old_file(tmp_path, monkeypatch):
    path = tmp_path / "model.tme"
    _, new, _, before = _replaced_file(path, seed=1)

    def boom(self):
        raise RuntimeError("serialisation failed")

    monkeypatch.setattr(tme.TensorRidge, "to_bytes", boom)
    with pytest.raises(RuntimeError, match="serialisation failed"):
        new.save(path)
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["model.tme"]

    monkeypatch.undo()
    new.save(path)
    after = path.read_bytes()
    assert split_file(after) == split_file(new.to_bytes())
    assert split_file(after) != split_file(before)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["model.tme"]


def test_failed_instance_serialisation_keeps_old_file(tmp_path, monkeypatch):
    path = tmp_path / "m.tme"
    old, new, X, before = _replaced_file(path, seed=3)

    def boom():
        raise MemoryError("no memory")

    monkeypatch.setattr(new, "to_bytes", boom)
    with pytest.raises(MemoryError):
        new.save(path)
    assert path.read_bytes() == before
    assert os.listdir(tmp_path) == ["m.tme"]
    assert np.array_equal(tme.load(path).predict(X), old.predict(X))


@pytest.mark.parametrize("failing", ["fsync", "replace"])
def test_failed_write_keeps_old_file_and_removes_temp(tmp_path, monkeypatch, failing):
    path = tmp_path / "model.tme"
    _, new, _, before = _replaced_file(path, seed=5)

    def broken(*args, **kwargs):
        raise OSError(f"{failing} failed")

    monkeypatch.setattr(tme.files.os, failing, broken)
    with pytest.raises(OSError, match=f"{failing} failed"):
        new.save(path)
    monkeypatch.undo()
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["model.tme"]


def test_save_to_new_file_in_fresh_directory(tmp_path):
    est, X = _fresh_ridge(7)
    path = tmp_path / "sub" / "model.tme"
    path.parent.mkdir()
    est.save(str(path))
    assert np.array_equal(tme.load(str(path)).predict(X), est.predict(X))
    assert os.listdir(path.parent) == ["model.tme"]


# ------------------------------------------------------------ sklearn compatibility


@pytest.mark.parametrize("kind", ["trr", "tlr", "tme"])
def test_clone_of_loaded_model_has_same_params(tmp_path, kind):
    est, _ = fitted(kind, 2)
    path = est.save(tmp_path / "m.tme")
    loaded = tme.load(path)
    assert loaded.get_params() == est.get_params()
    cloned = clone(loaded)
    assert type(cloned) is type(est)
    assert cloned.get_params() == est.get_params()
    for key, value in est.get_params().items():
        assert type(cloned.get_params()[key]) is type(value), key


@pytest.mark.parametrize("kind", ["trr", "tlr"])
def test_clone_of_loaded_model_refits_like_original(tmp_path, kind):
    est, X = fitted(kind, 2)
    _, y_ridge, labels, _, _ = dataset(2, 2)
    loaded = tme.load(est.save(tmp_path / "m.tme"))
    refit = clone(loaded).fit(X, y_ridge if kind == "trr" else labels)
    # the same code on the same inputs with one BLAS thread (fit pins it): the
    # same bits. Any tolerance would be what the fit's stopping rule allows two
    # diverging runs, not a rounding bound (cf. test_reproducible_with_random_state)
    if kind == "trr":
        np.testing.assert_array_equal(refit.predict(X), est.predict(X))
    else:
        np.testing.assert_array_equal(refit.predict_proba(X), est.predict_proba(X))


def test_input_shape_param_survives_round_trip(tmp_path):
    rng = np.random.default_rng(11)
    X = rng.normal(size=(60, 12))
    y = X @ cp_tensor(rng, (3, 4), 1)
    est = tme.TensorRidge(rank=1, input_shape=(3, 4), random_state=0).fit(X, y)
    loaded = tme.load(est.save(tmp_path / "m.tme"))
    assert loaded.input_shape == (3, 4)
    assert loaded.input_shape_ == (3, 4)
    assert clone(loaded).get_params() == est.get_params()
    assert np.array_equal(loaded.predict(X), est.predict(X))
    assert np.array_equal(loaded.predict(X.reshape(60, 3, 4)), est.predict(X))


@pytest.mark.parametrize("order", [1, 2, 3])
def test_loaded_classifier_keeps_string_labels(tmp_path, order):
    est, X = fitted("tlr", order)
    _, _, labels, _, _ = dataset(order, 1)
    loaded = tme.load(est.save(tmp_path / "m.tme"))
    assert list(loaded.classes_) == list(TLR_CLASSES)
    pred = loaded.predict(X)
    assert np.array_equal(pred, est.predict(X))
    assert set(pred.tolist()) <= set(TLR_CLASSES)
    assert all(isinstance(p, str) for p in pred.tolist())
    assert loaded.score(X, labels) == est.score(X, labels)


@pytest.mark.parametrize(
    "classes",
    [(3, 7, 10), ("low", "mid", "high"), (-1, 1)],
    ids=["ints", "strings", "signs"],
)
def test_loaded_classifier_keeps_label_values(tmp_path, classes):
    rng = np.random.default_rng(21)
    X = rng.normal(size=(90, 2, 3))
    xf = X.reshape(90, -1)
    logits = np.stack([xf @ cp_tensor(rng, (2, 3), 1) for _ in classes], axis=1)
    labels = np.asarray(classes)[
        np.argmax(2.0 * logits + rng.normal(size=logits.shape), axis=1)
    ]
    est = tme.TensorLogisticRegression(rank=1, alpha=0.1, random_state=0).fit(X, labels)
    loaded = tme.load(est.save(tmp_path / "m.tme"))
    assert np.array_equal(loaded.classes_, est.classes_)
    assert np.array_equal(loaded.predict(X), est.predict(X))
    assert loaded.predict(X).dtype.kind == est.predict(X).dtype.kind


def _rewrite_metadata(data: bytes, **changes: str) -> bytes:
    """The file with its metadata changed, written (and its digest recorded) by
    the writer: the check behind the digest is reached."""
    model = tme.read_model(data)
    meta = dict(model.metadata)
    meta.update(changes)
    return model_bytes(model.tensors, meta)


@pytest.mark.parametrize(
    ("kind", "key", "value", "match"),
    [
        (
            "tme",
            "params",
            "[1, 2]",
            'metadata `params`: expected a JSON object, found "[1, 2]"',
        ),
        (
            "tme",
            "fit_info",
            "[1]",
            'metadata `fit_info`: expected a JSON object, found "[1]"',
        ),
        ("tme", "fit_info", "{", "metadata `fit_info`"),
        (
            "tlr",
            "classes",
            "[5]",
            "metadata `classes`: expected 2 labels (metadata `n_experts`), "
            'found 1 in "[5]"',
        ),
        ("tlr", "classes", '{"a": 1}', "metadata `classes`: expected a JSON list"),
        (
            "trr",
            "n_iter",
            "abc",
            'metadata `n_iter`: expected a non-negative decimal integer, found "abc"',
        ),
        ("trr", "target_ndim", "7", "metadata `target_ndim`"),
        *[
            (
                "trr",
                "n_outputs",
                value,
                "metadata `n_outputs`: expected a non-negative decimal integer, "
                f'found "{value}"',
            )
            for value in ("+1", " 1", "01")
        ],
    ],
)
def test_malformed_optional_metadata_is_a_format_error(
    tmp_path, kind, key, value, match
):
    rng = np.random.default_rng(0)
    X = rng.normal(size=(60, 2, 3))
    y = X[:, 0, 0] + 0.1 * rng.normal(size=60)
    est = {
        "tme": tme.TensorMixtureOfExperts(n_experts=2, random_state=0),
        "trr": tme.TensorRidge(random_state=0),
        "tlr": tme.TensorLogisticRegression(random_state=0),
    }[kind]
    est.fit(X, (y > 0).astype(int) if kind == "tlr" else y)
    path = tmp_path / "m.tme"
    path.write_bytes(_rewrite_metadata(est.to_bytes(), **{key: value}))
    with pytest.raises(tme.ModelFormatError, match=re.escape(match)) as info:
        tme.load(path)
    assert (info.value.kind, info.value.subject) == ("invalid_metadata", key)


def test_reader_uses_the_symmetric_part_of_a_covariance():
    rng = np.random.default_rng(1)
    X = rng.normal(size=(80, 2, 3))
    Y = np.stack([X[:, 0, 0], X[:, 1, 2]], axis=1) + 0.1 * rng.normal(size=(80, 2))
    est = tme.TensorMixtureOfExperts(n_experts=2, random_state=0).fit(X, Y)
    model = tme.read_model(est.to_bytes())
    cov = model.tensors["expert.0.covariance"].copy()
    cov[0, 1] += 1e-9 * np.abs(cov).max()  # within the symmetry tolerance
    tensors = dict(model.tensors)
    tensors["expert.0.covariance"] = cov
    read = tme.read_model(model_bytes(tensors, model.metadata))
    stored = read.tensors["expert.0.covariance"]
    np.testing.assert_array_equal(stored, stored.T)
    np.testing.assert_allclose(stored, 0.5 * (cov + cov.T), rtol=0, atol=0)


@pytest.mark.parametrize("umask", [0o022, 0o077])
def test_saved_file_has_the_umask_permissions(tmp_path, umask):
    est, _ = _fresh_ridge(5)
    old = os.umask(umask)
    try:
        path = est.save(tmp_path / "model.tme")
    finally:
        os.umask(old)
    assert path.stat().st_mode & 0o777 == 0o666 & ~umask


def test_failed_write_leaves_no_temporary_file(tmp_path, monkeypatch):
    est, _ = _fresh_ridge(6)

    def full(fd):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "fsync", full)
    with pytest.raises(OSError, match="No space left"):
        est.save(tmp_path / "model.tme")
    assert os.listdir(tmp_path) == []
