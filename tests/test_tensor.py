"""Tensor algebra against brute-force einsum, orders 1 to 4."""

import numpy as np
import pytest
from _tolerance import assert_within, gamma
from tme import algebra, blocks, tensor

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
    # each entry: D - 1 products and R - 1 sums, in any order, on both sides:
    # within 2 gamma(D + R) of the sum of its terms' absolute values
    d = len(shape)
    terms = np.einsum(spec, *map(np.abs, factors))
    tol = 2 * gamma(d + rank) * terms
    assert_within(tensor.cp_to_tensor(factors), expected, tol)
    # vec(a1 o ... o aD) = kron(a1, ..., aD) in C order
    kr = tensor.khatri_rao(factors)
    assert_within(kr.sum(axis=1), expected.reshape(-1), tol.ravel())
    weights = rng.normal(size=rank)
    spec_w = spec.replace("->", ",r->")
    terms = np.einsum(spec_w, *map(np.abs, factors), np.abs(weights))
    assert_within(
        tensor.cp_to_tensor(factors, weights),
        np.einsum(spec_w, *factors, weights),
        2 * gamma(d + rank + 1) * terms,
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
    # <W, X> in any order of its P * R products of D + 1 numbers: within
    # 2 gamma(P + D + R) of sum |X| |W|abs, W|abs the CP tensor of |factors|
    p, d = X[0].size, len(shape)
    terms = np.abs(X).reshape(len(X), -1) @ tensor.cp_to_tensor(
        [np.abs(f) for f in factors]
    ).reshape(-1)
    tol = 2 * gamma(p + d + rank) * terms
    assert_within(tensor.cp_inner(factors, X), brute, tol)
    # the same W both sides: two orders of one P-term dot product
    assert tensor.inner(W, X[0]) == pytest.approx(brute[0], abs=tol[0])
    for mode in range(len(shape)):
        others = [factors[d] for d in range(len(shape)) if d != mode]
        B = tensor.khatri_rao(others) if others else np.ones((1, rank))
        via_mode = [np.sum(factors[mode] * (tensor.unfold(x, mode) @ B)) for x in X]
        assert_within(via_mode, brute, tol)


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
        z = blocks.block_features(
            np.ascontiguousarray(unfolded[mode]), file_factors, mode
        )
        for g in range(groups):
            others = [file_factors[d][g].T for d in range(len(shape)) if d != mode]
            B = tensor.khatri_rao(others) if others else np.ones((1, rank))
            for i in range(n):
                expected = (tensor.unfold(X[i], mode) @ B).reshape(-1)
                # Q-term sums of (D - 1)-fold products, two orders
                unf = np.abs(tensor.unfold(X[i], mode))
                babs = tensor.khatri_rao([np.abs(b) for b in others]) if others else B
                tol = 2 * gamma(X[0].size + len(shape)) * (unf @ babs).reshape(-1)
                assert_within(z[g, i], expected, tol)
    dense = algebra.dense_weights(file_factors)
    for g in range(groups):
        W = tensor.cp_to_tensor([f[g].T for f in file_factors])
        terms = tensor.cp_to_tensor([np.abs(f[g].T) for f in file_factors])
        tol = 2 * gamma(len(shape) + rank) * terms.reshape(-1)
        assert_within(dense[g], W.reshape(-1), tol)


def test_rebalance_keeps_tensor_and_lowers_penalty():
    rng = np.random.default_rng(4)
    factors = [
        rng.normal(size=(2, 3, i)) * s for i, s in [(4, 10.0), (5, 0.1), (3, 1.0)]
    ]
    before = algebra.dense_weights(factors)
    penalty = algebra.factor_norms_sq(factors).sum()
    logs = np.abs(np.log(np.stack([np.linalg.norm(f, axis=2) for f in factors])))
    algebra.rebalance(factors)
    # Each rank-one term is scaled by prod_d target / |a_d| = 1, computed through
    # exp(mean log |a_d|): off 1 by gamma(4 D + 4) (1 + max |log|a_d||); then both
    # folds as in test_cp_to_tensor_and_khatri_rao_match_einsum.
    terms = algebra.dense_weights([np.abs(f) for f in factors])
    scale_err = gamma(4 * 3 + 4) * (1 + logs.max())
    tol = (2 * gamma(3 + 3) + scale_err) * terms
    assert_within(algebra.dense_weights(factors), before, tol)
    assert algebra.factor_norms_sq(factors).sum() < penalty
    # every |a_d| * target / |a_d| is the common target, up to a norm of I_d terms
    norms = np.stack([np.linalg.norm(f, axis=2) for f in factors])
    np.testing.assert_allclose(norms, norms[:1].repeat(3, axis=0), rtol=2 * gamma(9))


def test_errors_name_what_was_expected():
    with pytest.raises(ValueError, match="mode in"):
        tensor.unfold(np.zeros((2, 3)), 2)
    with pytest.raises(ValueError, match="3 columns"):
        tensor.khatri_rao([np.zeros((2, 3)), np.zeros((2, 2))])
    with pytest.raises(ValueError, match="one shape"):
        tensor.inner(np.zeros(3), np.zeros(4))
    with pytest.raises(ValueError, match="fold"):
        tensor.fold(np.zeros((2, 5)), 0, (2, 3))
