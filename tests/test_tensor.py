"""Tensor algebra against brute-force einsum, orders 1 to 4."""

import numpy as np
import pytest
from tme import _cp, tensor

SHAPES = [(5,), (3, 4), (2, 3, 4), (2, 3, 2, 3)]
LETTERS = "abcd"


@pytest.mark.parametrize("shape", SHAPES)
def test_unfold_matches_index_definition(shape):
    rng = np.random.default_rng(0)
    X = rng.normal(size=shape)
    for mode in range(len(shape)):
        U = tensor.unfold(X, mode)
        others = [d for d in range(len(shape)) if d != mode]
        for idx in np.ndindex(*shape):
            col = 0
            for d in others:  # C order: last remaining mode fastest
                col = col * shape[d] + idx[d]
            assert U[idx[mode], col] == X[idx]
        np.testing.assert_array_equal(tensor.fold(U, mode, shape), X)


@pytest.mark.parametrize("shape", SHAPES)
def test_cp_to_tensor_and_khatri_rao_match_einsum(shape):
    rng = np.random.default_rng(1)
    rank = 3
    factors = [rng.normal(size=(i, rank)) for i in shape]
    spec = (
        ",".join(f"{LETTERS[d]}r" for d in range(len(shape)))
        + "->"
        + LETTERS[: len(shape)]
    )
    expected = np.einsum(spec, *factors)
    np.testing.assert_allclose(tensor.cp_to_tensor(factors), expected, rtol=1e-12)
    # vec(a1 o ... o aD) = kron(a1, ..., aD) in C order
    kr = tensor.khatri_rao(factors)
    np.testing.assert_allclose(kr.sum(axis=1), expected.reshape(-1), rtol=1e-12)
    weights = rng.normal(size=rank)
    spec_w = spec.replace("->", ",r->")
    np.testing.assert_allclose(
        tensor.cp_to_tensor(factors, weights),
        np.einsum(spec_w, *factors, weights),
        rtol=1e-12,
    )


@pytest.mark.parametrize("shape", SHAPES)
def test_inner_products_and_mode_identity(shape):
    """<W, X> = <W^(d), X_(d) B^(d)>_F for every mode (docs/equations.md, eq. (A))."""
    rng = np.random.default_rng(2)
    rank = 2
    factors = [rng.normal(size=(i, rank)) for i in shape]
    X = rng.normal(size=(7, *shape))
    W = tensor.cp_to_tensor(factors)
    brute = X.reshape(len(X), -1) @ W.reshape(-1)
    np.testing.assert_allclose(tensor.cp_inner(factors, X), brute, rtol=1e-10)
    assert tensor.inner(W, X[0]) == pytest.approx(brute[0], rel=1e-12)
    for mode in range(len(shape)):
        others = [factors[d] for d in range(len(shape)) if d != mode]
        B = tensor.khatri_rao(others) if others else np.ones((1, rank))
        via_mode = [np.sum(factors[mode] * (tensor.unfold(x, mode) @ B)) for x in X]
        np.testing.assert_allclose(via_mode, brute, rtol=1e-10)


@pytest.mark.parametrize("shape", SHAPES)
def test_batched_block_features_match_definition(shape):
    """The batched design rows of the fits equal vec(X_(d) B^(d)) per group."""
    rng = np.random.default_rng(3)
    groups, rank, n = 3, 2, 4
    file_factors = [rng.normal(size=(groups, rank, i)) for i in shape]
    X = rng.normal(size=(n, *shape))
    unfolded = [
        np.moveaxis(X, d + 1, 1).reshape(n, shape[d], -1) for d in range(len(shape))
    ]
    for mode in range(len(shape)):
        z = _cp.block_features(np.ascontiguousarray(unfolded[mode]), file_factors, mode)
        for g in range(groups):
            others = [file_factors[d][g].T for d in range(len(shape)) if d != mode]
            B = tensor.khatri_rao(others) if others else np.ones((1, rank))
            for i in range(n):
                expected = (tensor.unfold(X[i], mode) @ B).reshape(-1)
                np.testing.assert_allclose(z[g, i], expected, rtol=1e-12, atol=1e-14)
    dense = _cp.dense_weights(file_factors)
    for g in range(groups):
        W = tensor.cp_to_tensor([f[g].T for f in file_factors])
        np.testing.assert_allclose(dense[g], W.reshape(-1), rtol=1e-12)


def test_rebalance_keeps_tensor_and_lowers_penalty():
    rng = np.random.default_rng(4)
    factors = [
        rng.normal(size=(2, 3, i)) * s for i, s in [(4, 10.0), (5, 0.1), (3, 1.0)]
    ]
    before = _cp.dense_weights(factors)
    penalty = _cp.factor_norms_sq(factors).sum()
    _cp.rebalance(factors)
    np.testing.assert_allclose(_cp.dense_weights(factors), before, rtol=1e-12)
    assert _cp.factor_norms_sq(factors).sum() < penalty
    norms = np.stack([np.linalg.norm(f, axis=2) for f in factors])
    np.testing.assert_allclose(norms, norms[:1].repeat(3, axis=0), rtol=1e-12)


def test_errors_name_what_was_expected():
    with pytest.raises(ValueError, match="mode in"):
        tensor.unfold(np.zeros((2, 3)), 2)
    with pytest.raises(ValueError, match="3 columns"):
        tensor.khatri_rao([np.zeros((2, 3)), np.zeros((2, 2))])
    with pytest.raises(ValueError, match="one shape"):
        tensor.inner(np.zeros(3), np.zeros(4))
    with pytest.raises(ValueError, match="fold"):
        tensor.fold(np.zeros((2, 5)), 0, (2, 3))
