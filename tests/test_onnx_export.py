"""ONNX export (est.to_onnx, tme export --onnx): the graph passes the checker and ONNX
Runtime computes what the Predictor computes, within a bound derived from the problem.

The bound (:func:`evaluation_bound`) is Higham's for each step of one evaluation of
the forward pass at unit roundoff u (tests/_tolerance.py): a dot product of m terms
errs by at most gamma(m) times the sum of the absolute values of its terms; each
rounding of a stored weight, an input or a mean to the graph's dtype is one more
relative error u. Two evaluations, ONNX Runtime at the graph's u and the Predictor at
float64's, differ by at most the sum of their bounds: in float64 with P = 320, about
2 gamma(330) = 7e-14 times sum_i |w_i| (|x_i| + |m_i|) + |b| for a linear value, which
came to at most 8e-13 of the largest output here.

The tests that need ``onnx`` skip without it (it is in the ``test`` extra); those that
run the graph skip without ``onnxruntime`` (also in ``test``).
"""

from __future__ import annotations

import sys

import numpy as np
import pytest
import tme
from _tolerance import abs_dense, gamma
from sklearn.exceptions import NotFittedError
from tme.cli import main
from tme.io import read_model

try:
    import onnx
except ImportError:  # pragma: no cover - onnx is in the test extra
    onnx = None

needs_onnx = pytest.mark.skipif(onnx is None, reason="onnx is not installed")

SHAPE = (8, 40)
N = 120
DTYPES = {"float64": np.float64, "float32": np.float32}
#: Correct rounding would be one unit roundoff: ONNX Runtime's exp (MLAS's
#: polynomial in float32) is allowed four.
EXP_ROUNDINGS = 4


def _data(shape: tuple[int, ...], seed: int):
    rng = np.random.default_rng(seed)
    X = rng.normal(size=(N, *shape)) + 0.5  # a mean away from 0: centring matters
    w = rng.normal(size=int(np.prod(shape))) / np.sqrt(np.prod(shape))
    t = X.reshape(N, -1) @ w
    Y = np.stack([t, np.sin(2 * t), t**2], axis=1) + 0.05 * rng.normal(size=(N, 3))
    labels = np.digitize(t, np.quantile(t, [1 / 3, 2 / 3]))
    return X, Y, labels


def _fit(kind: str, shape: tuple[int, ...]):
    X, Y, labels = _data(shape, seed=len(shape))
    if kind == "trr":
        y = Y if len(shape) > 1 else Y[:, 0]  # the vector case with a 1-D target
        est = tme.TensorRidge(rank=2, max_iter=30, tol=1e-4)
        return est.fit(X, y), X
    if kind == "tlr":
        est = tme.TensorLogisticRegression(rank=1, max_iter=50, tol=1e-4)
        return est.fit(X, np.array(["low", "mid", "high"])[labels]), X
    est = tme.TensorMixtureOfExperts(
        n_experts=3, gate_rank=1, expert_rank=1, max_iter=10, random_state=0
    )
    return est.fit(X, Y, init_labels=labels), X


CASES = [(k, s) for k in ("trr", "tlr", "tme") for s in (SHAPE, (12,))]


@pytest.fixture(scope="module")
def fitted():
    import warnings

    out = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a few iterations: convergence warnings
        for kind, shape in CASES:
            out[kind, shape] = _fit(kind, shape)
    return out


def case_id(case) -> str:
    return f"{case[0]}-{'x'.join(map(str, case[1]))}"


# ----------------------------------------------------------------- the derived bound


def _linear(factors, bias, x, mean, u: float):
    """Values z = W (x - m) + b (n, G) and the error bound of one evaluation in which
    W is folded in float64 (gamma(D + R) |W|), then W, b, x and m are rounded to the
    dtype (four roundings), x - m is taken (one) and the dot product of P terms plus
    the bias is summed (P + 1): gamma(P + D + R + 6) (|W| (|x| + |m|) + |b|)."""
    from tme.algebra import dense_weights

    p, d, r = x.shape[1], len(factors), factors[0].shape[1]
    z = (x - mean) @ dense_weights(factors).T + bias
    terms = (np.abs(x) + np.abs(mean)) @ abs_dense(factors).T + np.abs(bias)
    return z, gamma(p + d + r + 6, u) * terms


def _softmax(logits, err, k: int, u: float, tiny: float):
    """g = softmax(a) and its error bound (first order in the logits' errors
    ``err``): dg_k = g_k ((1 - g_k) da_k - sum_{l != k} g_l da_l), plus the
    rounding of a_k - max (u |a_k - max|, in the exponent), of exp
    (EXP_ROUNDINGS), of the sum of K terms and of the division. exp and the
    division may underflow: each adds an absolute error of at most ``tiny``, the
    smallest normal number (Higham's model with underflow, flushed to zero)."""
    shifted = logits - logits.max(axis=1, keepdims=True)
    g = np.exp(shifted)
    g /= g.sum(axis=1, keepdims=True)
    weighted = np.sum(g * err, axis=1, keepdims=True)
    spread = (1 - g) * err + (weighted - g * err)
    own = u * (np.abs(shifted) + np.sum(g * np.abs(shifted), axis=1, keepdims=True))
    rounding = g * (spread + own + gamma(k + 2 + EXP_ROUNDINGS, u))
    return g, rounding + 2 * tiny


def evaluation_bound(model_bytes: bytes, X, dtype) -> dict[str, np.ndarray]:
    """Elementwise error bounds of one evaluation of the exported graph's outputs in
    ``dtype`` (its weights and inputs rounded to it): "y" and "gate" (tme), "y"
    (trr), "probabilities" (tlr)."""
    info = np.finfo(dtype)
    u, tiny = float(info.eps) / 2, float(info.tiny)
    m = read_model(model_bytes)
    x = np.asarray(X, dtype=np.float64).reshape(len(X), -1)
    mean = m.input_mean.reshape(-1)
    k = m.n_experts
    if m.kind in ("tme", "tlr"):
        logits, logit_err = _linear(
            m.factors("gate"), m.tensors["gate.bias"], x, mean, u
        )
        g, g_err = _softmax(logits, logit_err, k, u, tiny)
        if m.kind == "tlr":
            return {"probabilities": g_err}
    mus = [
        _linear(m.factors(f"expert.{e}"), m.tensors[f"expert.{e}.bias"], x, mean, u)
        for e in range(k)
    ]
    mu = np.stack([v for v, _ in mus], axis=1)  # (n, K, D_out)
    mu_err = np.stack([e for _, e in mus], axis=1)
    if m.kind == "trr":
        return {"y": mu_err[:, 0]}
    # y_j = sum_k g_k mu_kj: a dot product of K terms with perturbed factors.
    y_err = (
        np.einsum("nk,nkj->nj", g_err, np.abs(mu))
        + np.einsum("nk,nkj->nj", g, mu_err)
        + gamma(k, u) * np.einsum("nk,nkj->nj", g, np.abs(mu))
    )
    return {"y": y_err, "gate": g_err}


def predictor_outputs(est, X) -> dict[str, np.ndarray]:
    p = est.to_predictor()
    if est.model_kind == "tlr":
        return {"probabilities": p.predict_proba(X)}
    out = {"y": p.predict(X)}
    if est.model_kind == "tme":
        out["gate"] = p.gate_probabilities(X)
    return out


def run_onnx(graph, X, dtype):
    ort = pytest.importorskip("onnxruntime")
    session = ort.InferenceSession(
        graph.SerializeToString(), providers=["CPUExecutionProvider"]
    )
    X = np.asarray(X)
    p = int(np.prod(X.shape[1:]))
    x = np.ascontiguousarray(X.reshape(len(X), p), dtype=dtype)
    names = [o.name for o in session.get_outputs()]
    return dict(zip(names, session.run(None, {"X": x}), strict=True))


# ---------------------------------------------------------------------------- tests


@needs_onnx
@pytest.mark.parametrize("dtype_name", sorted(DTYPES))
@pytest.mark.parametrize("case", CASES, ids=case_id)
def test_graph_passes_the_checker_and_declares_its_interface(fitted, case, dtype_name):
    est, _ = fitted[case]
    dtype = DTYPES[dtype_name]
    graph = est.to_onnx(dtype=dtype)
    onnx.checker.check_model(graph, full_check=True)
    assert isinstance(graph, onnx.ModelProto)
    assert [(o.domain, o.version) for o in graph.opset_import] == [("", 13)]
    assert graph.ir_version == 7
    elem = onnx.helper.np_dtype_to_tensor_dtype(np.dtype(dtype))
    p = int(np.prod(case[1]))
    (x,) = graph.graph.input
    dims = [d.dim_param or d.dim_value for d in x.type.tensor_type.shape.dim]
    assert (x.name, x.type.tensor_type.elem_type, dims) == ("X", elem, ["N", p])
    names = {"tme": ["y", "gate"], "trr": ["y"], "tlr": ["probabilities"]}[case[0]]
    assert [o.name for o in graph.graph.output] == names
    assert {o.type.tensor_type.elem_type for o in graph.graph.output} == {elem}
    weights = [
        i for i in graph.graph.initializer if i.data_type != onnx.TensorProto.INT64
    ]
    assert weights and {i.data_type for i in weights} == {elem}
    ops = {n.op_type for n in graph.graph.node}
    assert "Sub" in ops  # the centring, which the core applies
    props = {p.key: p.value for p in graph.metadata_props}
    assert props["tme.kind"] == case[0]
    assert props["tme.input_shape"] == str(list(case[1]))
    if case[0] == "tlr":
        assert props["tme.classes"] == '["high", "low", "mid"]'


@needs_onnx
@pytest.mark.parametrize("dtype_name", sorted(DTYPES))
@pytest.mark.parametrize("case", CASES, ids=case_id)
def test_onnx_runtime_agrees_with_the_predictor(fitted, case, dtype_name):
    est, X = fitted[case]
    dtype = DTYPES[dtype_name]
    got = run_onnx(est.to_onnx(dtype=dtype), X, dtype)
    want = predictor_outputs(est, X)
    data = est.to_bytes()
    # ONNX Runtime at the graph's precision, the Predictor in float64.
    onnx_bound, core_bound = (
        evaluation_bound(data, X, dtype),
        evaluation_bound(data, X, np.float64),
    )
    assert sorted(got) == sorted(want)
    for name, expected in want.items():
        actual = got[name].astype(np.float64)
        assert actual.dtype == np.float64 and got[name].dtype == dtype
        assert actual.shape == expected.shape, name
        bound = onnx_bound[name] + core_bound[name]
        err = np.abs(actual - expected)
        worst = np.unravel_index(np.argmax(err / bound), err.shape)
        assert np.all(err <= bound), (
            f"{name}: |onnx - predictor| = {err[worst]:.3g} at {worst} exceeds the "
            f"derived bound {bound[worst]:.3g}"
        )
        if dtype == np.float64:  # the bound says something: ~1e-13 of the scale
            assert np.max(bound) <= 1e-10 * max(1.0, np.max(np.abs(expected)))


@needs_onnx
def test_a_sample_of_shape_8_x_40_is_flattened_in_c_order(fitted):
    est, X = fitted["tme", SHAPE]
    graph = est.to_onnx()
    x = np.ascontiguousarray(X[3])
    one = run_onnx(graph, x.reshape(1, 320), np.float64)
    by_hand = np.array([[x[i, j] for i in range(8) for j in range(40)]])
    assert np.array_equal(by_hand, x.reshape(1, -1))
    predictor = est.to_predictor()
    np.testing.assert_allclose(one["y"][0], predictor.predict(x), rtol=1e-12)
    # N is dynamic: 1 (above), 7 and 0 samples
    for n in (7, 0):
        out = run_onnx(graph, X[:n], np.float64)
        assert out["y"].shape == (n, 3) and out["gate"].shape == (n, 3)


@needs_onnx
@pytest.mark.parametrize("dtype_name", sorted(DTYPES))
@pytest.mark.parametrize("kind", ["trr", "tlr", "tme"])
def test_cli_writes_the_graph_of_to_onnx(fitted, tmp_path, capsys, kind, dtype_name):
    est, _ = fitted[kind, SHAPE]
    model = est.save(tmp_path / "model.tme")
    out = tmp_path / "model.onnx"
    args = ["export", str(model), "--onnx", str(out), "--dtype", dtype_name]
    assert main(args) == 0
    assert f"wrote {out}" in capsys.readouterr().out
    loaded = onnx.load(out)
    onnx.checker.check_model(loaded)
    expected = est.to_onnx(dtype=DTYPES[dtype_name])
    assert loaded == expected
    assert loaded.SerializeToString() == expected.SerializeToString()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["model.onnx", "model.tme"]


@needs_onnx
def test_cli_default_dtype_is_float64(fitted, tmp_path):
    est, _ = fitted["trr", (12,)]
    model = est.save(tmp_path / "model.tme")
    out = tmp_path / "model.onnx"
    assert main(["export", str(model), "--onnx", str(out), "--quiet"]) == 0
    assert onnx.load(out) == est.to_onnx()


@pytest.mark.parametrize(
    "cls",
    [tme.TensorRidge, tme.TensorLogisticRegression, tme.TensorMixtureOfExperts],
)
def test_unfitted_estimator_raises_not_fitted(cls):
    with pytest.raises(NotFittedError):
        cls().to_onnx()


def test_a_bad_dtype_is_refused(fitted):
    est, _ = fitted["trr", (12,)]
    with pytest.raises(ValueError, match="expected float32 or float64"):
        est.to_onnx(dtype=np.float16)
    with pytest.raises(ValueError, match="expected float32 or float64"):
        est.to_onnx(dtype=np.int64)


def test_missing_onnx_gives_the_install_line(fitted, tmp_path, monkeypatch, capsys):
    est, _ = fitted["tlr", (12,)]
    model = est.save(tmp_path / "model.tme")
    monkeypatch.setitem(sys.modules, "onnx", None)  # import onnx raises ImportError
    with pytest.raises(ImportError, match=r"pip install 'tme\[onnx\]'"):
        est.to_onnx()
    out = tmp_path / "model.onnx"
    assert main(["export", str(model), "--onnx", str(out)]) == 2
    err = capsys.readouterr().err
    assert err == (
        "tme export: error: ONNX export needs the onnx package, which is not "
        "installed: pip install 'tme[onnx]'\n"
    )
    assert not out.exists()


def test_cli_refuses_a_directory_as_output(fitted, tmp_path, capsys):
    est, _ = fitted["trr", (12,)]
    model = est.save(tmp_path / "model.tme")
    folder = tmp_path / "out"
    folder.mkdir()
    assert main(["export", str(model), "--onnx", str(folder)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"tme export: error: {folder} is a directory")
    assert err.count("\n") == 1 and list(folder.iterdir()) == []


@needs_onnx
def test_cli_refuses_its_input_and_a_file_that_is_not_a_model(fitted, tmp_path, capsys):
    est, _ = fitted["trr", (12,)]
    model = est.save(tmp_path / "model.tme")
    assert main(["export", str(model), "--onnx", str(model)]) == 2
    assert "is also an input of this command" in capsys.readouterr().err
    bad = tmp_path / "bad.tme"
    bad.write_bytes(b"\x00" * 64)
    assert main(["export", str(bad), "--onnx", str(tmp_path / "x.onnx")]) == 2
    err = capsys.readouterr().err
    assert "is not a valid tme model file" in err and err.count("\n") == 1
    assert not (tmp_path / "x.onnx").exists()
