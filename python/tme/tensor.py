"""Tensor algebra in the C-order convention of tme (last mode fastest).

Unfolding, folding, the Khatri-Rao product, CP factors to dense tensors and inner
products, for tensors of any order D >= 1. Factor matrices are (I_d, R) here, as in
Kolda & Bader; the model file stores them transposed, as (R, I_d).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "cp_inner",
    "cp_norm_sq",
    "cp_to_tensor",
    "fold",
    "inner",
    "khatri_rao",
    "unfold",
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


def khatri_rao(matrices: Sequence[ArrayLike]) -> NDArray[np.float64]:
    """Column-wise Kronecker product, first matrix varying slowest.

    Parameters
    ----------
    matrices : sequence of array_like, each of shape (I_d, R)

    Returns
    -------
    ndarray of shape (prod I_d, R)
        Column r is ``kron(A_0[:, r], kron(A_1[:, r], ...))``. An empty sequence
        gives the (1, R)-free identity ``np.ones((1, 1))``.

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
    rank = mats[0].shape[1]
    for m in mats:
        if m.ndim != 2 or m.shape[1] != rank:
            raise ValueError(
                f"khatri_rao: expected matrices with {rank} columns, "
                f"found shape {m.shape}"
            )
    out = mats[0]
    for m in mats[1:]:
        out = (out[:, None, :] * m[None, :, :]).reshape(-1, rank)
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


def _check_mode(mode: int, ndim: int) -> int:
    if not 0 <= int(mode) < ndim:
        raise ValueError(
            f"expected a mode in [0, {ndim}) for a tensor of order {ndim}, found {mode}"
        )
    return int(mode)
