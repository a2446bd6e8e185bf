"""Tensor algebra of tme, in its C-order convention (last mode fastest): the one
module that the estimators, the file writer, the experiments and the reference
forward pass use.

Two layouts of CP factors appear, and only these two:

- *grouped* (the model file's): one array of shape (G, R, I_d) per mode d, for G
  CP tensors of rank R at once (the outputs of a ridge model, the classes of a
  gate); :func:`dense_weights`, :func:`other_modes_khatri_rao`, :func:`rebalance`;
- *one tensor* (Kolda & Bader's): one matrix (I_d, R) per mode, which is
  ``factor[g].T`` of the grouped layout; :func:`cp_to_tensor`, :func:`cp_inner`,
  the public face of :mod:`tme.tensor`.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]

__all__ = [
    "cp_inner",
    "cp_norm_sq",
    "cp_to_tensor",
    "dense_weights",
    "factor_norms_sq",
    "fold",
    "inner",
    "khatri_rao",
    "other_modes_khatri_rao",
    "rebalance",
    "relative_change",
    "scaled_factors",
    "unfold",
    "unfoldings",
]


def unfold(tensor: ArrayLike, mode: int) -> NDArray[np.float64]:
    """Mode-``mode`` unfolding: mode first, the other modes in increasing order.

    Parameters
    ----------
    tensor : array_like of shape (I_0, ..., I_{D-1})
    mode : int
        Mode to put first, ``0 <= mode < D``.

    Returns
    -------
    ndarray of shape (I_mode, prod of the other I_d)
        The columns run over the other modes in C order (last mode fastest), so
        ``unfold(X, 0) == X.reshape(X.shape[0], -1)``.

    Examples
    --------
    >>> import numpy as np
    >>> X = np.arange(24.0).reshape(2, 3, 4)
    >>> unfold(X, 1).shape
    (3, 8)
    >>> bool(np.array_equal(unfold(X, 0), X.reshape(2, -1)))
    True
    """
    arr = np.asarray(tensor)
    mode = _check_mode(mode, arr.ndim)
    return np.moveaxis(arr, mode, 0).reshape(arr.shape[mode], -1)


def fold(matrix: ArrayLike, mode: int, shape: Sequence[int]) -> NDArray[np.float64]:
    """Inverse of :func:`unfold`.

    Parameters
    ----------
    matrix : array_like of shape (shape[mode], prod of the other dims)
    mode : int
    shape : sequence of int
        Shape of the tensor to rebuild.

    Returns
    -------
    ndarray of shape ``shape``

    Examples
    --------
    >>> import numpy as np
    >>> X = np.arange(24.0).reshape(2, 3, 4)
    >>> bool(np.array_equal(fold(unfold(X, 2), 2, X.shape), X))
    True
    """
    mat = np.asarray(matrix)
    shape = tuple(int(s) for s in shape)
    mode = _check_mode(mode, len(shape))
    moved = (shape[mode], *(s for d, s in enumerate(shape) if d != mode))
    if mat.size != int(np.prod(shape)) or mat.shape[0] != shape[mode]:
        raise ValueError(
            f"fold: expected a matrix of shape ({shape[mode]}, "
            f"{int(np.prod(moved[1:]))}) for mode {mode} of {shape}, "
            f"found {mat.shape}"
        )
    return np.moveaxis(mat.reshape(moved), 0, mode)


def khatri_rao(matrices: Sequence[ArrayLike]) -> Array:
    """Column-wise Kronecker product, first matrix varying slowest; batched over
    any leading axes (one product per group).

    Parameters
    ----------
    matrices : sequence of array_like, each of shape (..., I_d, R)

    Returns
    -------
    ndarray of shape (..., prod I_d, R)
        Column r is ``kron(A_0[..., :, r], kron(A_1[..., :, r], ...))``. An empty
        sequence gives ``np.ones((1, 1))``.

    Examples
    --------
    >>> import numpy as np
    >>> A, B = np.ones((2, 3)), np.arange(12.0).reshape(4, 3)
    >>> khatri_rao([A, B]).shape
    (8, 3)
    >>> bool(np.allclose(khatri_rao([A, B])[:, 1], np.kron(A[:, 1], B[:, 1])))
    True
    """
    mats = [np.asarray(m, dtype=float) for m in matrices]
    if not mats:
        return np.ones((1, 1))
    rank = mats[0].shape[-1]
    for m in mats:
        if m.ndim < 2 or m.shape[-1] != rank or m.shape[:-2] != mats[0].shape[:-2]:
            raise ValueError(
                f"khatri_rao: expected matrices with {rank} columns and leading "
                f"shape {mats[0].shape[:-2]}, found shape {m.shape}"
            )
    out = mats[0]
    for m in mats[1:]:
        out = (out[..., :, None, :] * m[..., None, :, :]).reshape(
            *out.shape[:-2], -1, rank
        )
    return out


def cp_to_tensor(
    factors: Sequence[ArrayLike], weights: ArrayLike | None = None
) -> NDArray[np.float64]:
    """Dense tensor of a CP decomposition ``sum_r w_r a_r^(0) o ... o a_r^(D-1)``.

    Parameters
    ----------
    factors : sequence of D array_like, each of shape (I_d, R)
    weights : array_like of shape (R,), optional
        Weights of the rank-one terms (ones when omitted).

    Returns
    -------
    ndarray of shape (I_0, ..., I_{D-1})

    Examples
    --------
    >>> import numpy as np
    >>> a, b = np.array([[1.0], [2.0]]), np.array([[1.0], [0.0], [3.0]])
    >>> cp_to_tensor([a, b])
    array([[1., 0., 3.],
           [2., 0., 6.]])
    """
    mats = [np.asarray(f, dtype=float) for f in factors]
    if not mats:
        raise ValueError("cp_to_tensor: expected at least one factor, found none")
    kr = khatri_rao(mats)
    w = np.ones(kr.shape[1]) if weights is None else np.asarray(weights, float)
    return (kr @ w).reshape(tuple(m.shape[0] for m in mats))


def inner(a: ArrayLike, b: ArrayLike) -> float:
    """Inner product ``<A, B> = vec(A) . vec(B)`` of two tensors of one shape.

    Examples
    --------
    >>> import numpy as np
    >>> inner(np.ones((2, 3)), np.full((2, 3), 2.0))
    12.0
    """
    a_arr, b_arr = np.asarray(a, float), np.asarray(b, float)
    if a_arr.shape != b_arr.shape:
        raise ValueError(
            f"inner: expected tensors of one shape, found {a_arr.shape} "
            f"and {b_arr.shape}"
        )
    return float(a_arr.reshape(-1) @ b_arr.reshape(-1))


def cp_inner(factors: Sequence[ArrayLike], X: ArrayLike) -> NDArray[np.float64]:
    """Inner products ``<W, X_n>`` of one CP tensor with a batch of samples.

    Computed without forming the dense W, by contracting one mode at a time.

    Parameters
    ----------
    factors : sequence of D array_like, each of shape (I_d, R)
    X : array_like of shape (n, I_0, ..., I_{D-1})

    Returns
    -------
    ndarray of shape (n,)

    Examples
    --------
    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> f = [rng.normal(size=(3, 2)), rng.normal(size=(4, 2))]
    >>> X = rng.normal(size=(5, 3, 4))
    >>> W = cp_to_tensor(f)
    >>> bool(np.allclose(cp_inner(f, X), np.einsum("ij,nij->n", W, X)))
    True
    """
    mats = [np.asarray(f, dtype=float) for f in factors]
    arr = np.asarray(X, dtype=float)
    if arr.ndim != len(mats) + 1 or arr.shape[1:] != tuple(m.shape[0] for m in mats):
        raise ValueError(
            "cp_inner: expected samples of shape "
            f"{tuple(m.shape[0] for m in mats)}, found {arr.shape[1:]}"
        )
    # Contract the last mode first: (n, ..., I_last) @ (I_last, R) -> (n, ..., R),
    # then each earlier mode elementwise in r.
    out = arr @ mats[-1]
    for d in range(len(mats) - 2, -1, -1):
        out = np.einsum("n...ir,ir->n...r", out, mats[d])
    return out.sum(axis=-1)


def cp_norm_sq(factors: Sequence[ArrayLike]) -> float:
    """Sum of squared Frobenius norms of the factor matrices (the ridge penalty).

    Examples
    --------
    >>> import numpy as np
    >>> cp_norm_sq([np.ones((2, 1)), np.ones((3, 1))])
    5.0
    """
    return float(sum(np.sum(np.square(np.asarray(f, float))) for f in factors))


def other_modes_khatri_rao(factors: list[Array], mode: int) -> Array:
    """Khatri-Rao product of every mode but ``mode``, per group: (G, P / I_d, R).

    Rows run over the other modes in increasing order, C order, matching the
    columns of the mode-``mode`` unfolding.
    """
    others = [np.swapaxes(f, 1, 2) for d, f in enumerate(factors) if d != mode]
    if not others:
        g, r = factors[0].shape[:2]
        return np.ones((g, 1, r))
    return khatri_rao(others)


def dense_weights(factors: list[Array]) -> Array:
    """Fold CP factors into dense flattened weights, one row per group: (G, P).

    The Khatri-Rao product of all modes but the last, (G, P / I_last, R), then one
    matmul with the last factor: never a (G, P, R) array (8 GB for P = 2^22,
    R = 255).
    """
    g = factors[0].shape[0]
    if len(factors) == 1:
        return factors[0].sum(axis=1)
    head = khatri_rao([np.swapaxes(f, 1, 2) for f in factors[:-1]])
    return (head @ factors[-1]).reshape(g, -1)  # (G, P/I_last, R) @ (G, R, I_last)


def unfoldings(Xc: NDArray[np.float64], shape: Sequence[int]) -> list[NDArray]:
    """Mode-d unfoldings of every sample, one (n, I_d, P / I_d) array per mode.

    Computed once per fit so that each ALS or gate block is a single GEMM.
    """
    n = Xc.shape[0]
    X = Xc.reshape(n, *shape)
    return [
        np.ascontiguousarray(np.moveaxis(X, d + 1, 1)).reshape(n, shape[d], -1)
        for d in range(len(shape))
    ]


def scaled_factors(factors: list[Array], log2_scale: float) -> list[Array]:
    """Factors of the CP tensors times ``2**log2_scale``, the scale spread evenly
    over the modes so that a balanced set (see :func:`rebalance`) stays balanced.

    Exact (a power of two per mode) when ``log2_scale`` is a multiple of the
    number of modes.
    """
    if log2_scale == 0:
        return factors
    per_mode = log2_scale / len(factors)
    if per_mode == int(per_mode):
        return [np.ldexp(f, int(per_mode)) for f in factors]
    return [f * np.exp2(per_mode) for f in factors]


def relative_change(current: Array, previous: Array) -> float:
    """``||current - previous|| / ||current||`` (0 when both are zero)."""
    scale = float(np.linalg.norm(current))
    diff = float(np.linalg.norm(current - previous))
    return diff / scale if scale > 0 else diff


def factor_norms_sq(factors: list[Array]) -> Array:
    """Ridge penalty ``sum_d ||W^(d)||_F^2`` of each group: (G,)."""
    return sum(np.sum(np.square(f), axis=(1, 2)) for f in factors)


def rebalance(factors: list[Array]) -> list[Array]:
    """Equalise the norms of each rank-one term across the modes.

    The tensor is unchanged and, by the AM-GM inequality, ``sum_d ||W^(d)||^2``
    can only fall, so it is a free descent step on every penalised objective.
    Without it ALS creeps along the scaling indeterminacy for hundreds of sweeps.
    """
    if len(factors) < 2:
        return factors
    if len(factors) == 2:
        return _balance_matrix(factors)
    norms = np.stack([np.linalg.norm(f, axis=2) for f in factors])  # (D, G, R)
    alive = np.all(norms > 0, axis=0)
    safe = np.where(norms > 0, norms, 1.0)
    target = np.exp(np.mean(np.log(safe), axis=0))
    for d, f in enumerate(factors):
        scale = np.where(alive, target / safe[d], 0.0)
        factors[d] = f * scale[:, :, None]
    return factors


def _balance_matrix(factors: list[Array]) -> list[Array]:
    """Order 2: the factorisation W = A B^T with the least ``||A||^2 + ||B||^2``
    (which is 2 ||W||_*), from the SVD of W computed through QR of A and B."""
    a = np.swapaxes(factors[0], 1, 2)  # (G, I_0, R)
    b = np.swapaxes(factors[1], 1, 2)
    qa, ra = np.linalg.qr(a)
    qb, rb = np.linalg.qr(b)
    u, s, vt = np.linalg.svd(np.matmul(ra, np.swapaxes(rb, 1, 2)), full_matrices=False)
    root = np.sqrt(s)[:, None, :]
    new_a = np.matmul(qa, u) * root
    new_b = np.matmul(qb, np.swapaxes(vt, 1, 2)) * root
    rank = a.shape[2]
    for d, new in enumerate((new_a, new_b)):
        out = np.zeros_like(factors[d])
        out[:, : new.shape[2], :] = np.swapaxes(new, 1, 2)[:, :rank]
        factors[d] = out
    return factors


def _check_mode(mode: int, ndim: int) -> int:
    if not 0 <= int(mode) < ndim:
        raise ValueError(
            f"expected a mode in [0, {ndim}) for a tensor of order {ndim}, found {mode}"
        )
    return int(mode)
