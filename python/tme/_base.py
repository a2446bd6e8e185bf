"""Shared plumbing of the tme estimators: parameter checks and tensor-shaped input.

Every estimator flattens its samples to (n, P) in C order and keeps the tensor shape
in ``input_shape_``; this module is the one place that decides what X may look like.
"""

from __future__ import annotations

import functools
import numbers
from collections.abc import Callable, Sequence
from typing import Any, TypeVar

import numpy as np
from numpy.typing import NDArray
from sklearn.base import BaseEstimator
from sklearn.utils import check_random_state
from sklearn.utils.validation import (
    _check_sample_weight,
    check_is_fitted,
    validate_data,
)
from threadpoolctl import threadpool_limits

F = TypeVar("F", bound=Callable[..., Any])


def single_blas_thread(fit: F) -> F:
    """Run ``fit`` with one BLAS thread, restoring the estimator if it fails.

    The fits are many small dense products (a few hundred rows and columns);
    on a 2-core machine BLAS threads made them 5-10x slower (docs/benchmarks.md).
    """

    @functools.wraps(fit)
    def wrapper(self: Any, *args: Any, **kwargs: Any) -> Any:
        # A fit that fails leaves the estimator as it was (fitted or not), never
        # half-fitted with some new attributes beside the old ones.
        state = dict(self.__dict__)
        try:
            with threadpool_limits(limits=1, user_api="blas"):
                return fit(self, *args, **kwargs)
        except BaseException:
            self.__dict__.clear()
            self.__dict__.update(state)
            raise

    return wrapper  # type: ignore[return-value]


def check_int(name: str, value: Any, minimum: int) -> int:
    """Return ``value`` as int, or raise ValueError naming the parameter."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise ValueError(
            f"{name} must be an integer >= {minimum}; found {value!r} "
            f"of type {type(value).__name__}"
        )
    if value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}; found {value}")
    return int(value)


def check_float(name: str, value: Any, minimum: float, *, strict: bool) -> float:
    """Return ``value`` as float, or raise ValueError naming the parameter."""
    bound = f"> {minimum}" if strict else f">= {minimum}"
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ValueError(
            f"{name} must be a real number {bound}; found {value!r} "
            f"of type {type(value).__name__}"
        )
    value = float(value)
    if not np.isfinite(value) or value < minimum or (strict and value == minimum):
        raise ValueError(f"{name} must be a finite number {bound}; found {value}")
    return value


def check_input_shape(value: Any) -> tuple[int, ...] | None:
    """Validate the ``input_shape`` parameter: None or a sequence of positive ints."""
    if value is None:
        return None
    if isinstance(value, numbers.Integral) and not isinstance(value, bool):
        value = (value,)
    if not isinstance(value, Sequence) or isinstance(value, str) or not value:
        raise ValueError(
            "input_shape must be None or a non-empty sequence of positive "
            f"integers; found {value!r}"
        )
    return tuple(check_int("input_shape entries", v, 1) for v in value)


def check_rank(name: str, value: Any, n: int | None = None) -> list[int]:
    """A rank parameter: one int, or (when ``n`` is given) one int per group."""
    if n is not None and isinstance(value, Sequence) and not isinstance(value, str):
        if len(value) != n:
            raise ValueError(
                f"{name} must be an int or a sequence of {n} ints (one per "
                f"expert); found a sequence of length {len(value)}"
            )
        return [check_int(name, v, 1) for v in value]
    rank = check_int(name, value, 1)
    return [rank] * (1 if n is None else n)


def validate_X(
    est: Any, X: Any, *, fit: bool, y: Any = None, **kwargs: Any
) -> tuple[NDArray[np.float64], Any]:
    """Check X (and y when fitting) and flatten the samples to (n, P).

    Accepts X of shape (n, I_1, ..., I_D), or (n, P) with ``P = prod(input_shape)``.
    When fitting, sets ``est.input_shape_``. Returns ``(X2d, y)``.
    """
    tensor_shape: tuple[int, ...] | None = None
    if isinstance(X, list | tuple):
        X = np.asarray(X)  # nested lists of samples: array_like tensors
    if isinstance(X, np.ndarray) and X.ndim >= 3:
        tensor_shape = tuple(X.shape[1:])
        X = X.reshape(X.shape[0], -1)
    if fit:
        shape_param = check_input_shape(est.input_shape)
        X2, y = validate_data(est, X, y, reset=True, dtype=np.float64, **kwargs)
        p = X2.shape[1]
        if shape_param is not None:
            if int(np.prod(shape_param)) != p:
                raise ValueError(
                    f"input_shape={shape_param} holds {int(np.prod(shape_param))} "
                    f"values per sample, but X has {p} features"
                )
            if tensor_shape is not None and tensor_shape != shape_param:
                raise ValueError(
                    f"X has samples of shape {tensor_shape}, but "
                    f"input_shape={shape_param}"
                )
            est.input_shape_ = shape_param
        else:
            est.input_shape_ = tensor_shape if tensor_shape is not None else (p,)
        return X2, y
    check_is_fitted(est)
    if tensor_shape is not None and tensor_shape != tuple(est.input_shape_):
        raise ValueError(
            f"X has samples of shape {tensor_shape}, but {type(est).__name__} was "
            f"fitted on samples of shape {tuple(est.input_shape_)}"
        )
    X2 = validate_data(est, X, reset=False, dtype=np.float64)
    return X2, None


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


class SingleCPModel(BaseEstimator):
    """Constructor and fit prologue shared by TensorRidge and TensorLogisticRegression
    (one CP tensor per output or class, one rank, one penalty)."""

    def __init__(
        self,
        rank: int = 1,
        alpha: float = 1e-2,
        input_shape: tuple[int, ...] | None = None,
        max_iter: int = 200,
        tol: float = 1e-6,
        random_state: Any = None,
    ) -> None:
        self.rank = rank
        self.alpha = alpha
        self.input_shape = input_shape
        self.max_iter = max_iter
        self.tol = tol
        self.random_state = random_state

    def _checked_params(self, *, strict_tol: bool) -> tuple[int, float, int, float]:
        """(rank, alpha, max_iter, tol), each checked with a clear ValueError."""
        return (
            check_int("rank", self.rank, 1),
            check_float("alpha", self.alpha, 0.0, strict=False),
            check_int("max_iter", self.max_iter, 1),
            check_float("tol", self.tol, 0.0, strict=strict_tol),
        )

    def _centred(
        self, X2: NDArray, sample_weight: Any
    ) -> tuple[NDArray, NDArray, NDArray, np.random.Generator]:
        """Sample weights, the weighted input mean, the centred samples and the
        generator seeded from ``random_state``."""
        sw = _check_sample_weight(sample_weight, X2, ensure_non_negative=True)
        if sw.sum() <= 0:
            raise ValueError("sample_weight must have a positive sum; found all zeros")
        mean = sw @ X2 / sw.sum()
        rng = np.random.default_rng(
            check_random_state(self.random_state).randint(2**31 - 1)
        )
        return sw, mean, X2 - mean, rng
