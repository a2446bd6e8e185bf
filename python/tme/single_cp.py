"""The base of the estimators with one CP tensor per output or class
(TensorRidge, TensorLogisticRegression): constructor, fit prologue, fitted state.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray
from sklearn.base import BaseEstimator
from sklearn.utils import check_random_state
from sklearn.utils.validation import _check_sample_weight

from . import validation
from .algebra import dense_weights

__all__ = ["SingleCPModel"]


class SingleCPModel(BaseEstimator):
    """Constructor, fit prologue and fitted state shared by TensorRidge and
    TensorLogisticRegression (one CP tensor per output or class, one rank, one
    penalty)."""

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
            validation.check_int("rank", self.rank, 1),
            validation.check_float("alpha", self.alpha, 0.0, strict=False),
            validation.check_int("max_iter", self.max_iter, 1),
            validation.check_float("tol", self.tol, 0.0, strict=strict_tol),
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

    def _set_fitted(
        self, factors: list[NDArray], bias: NDArray, mean: NDArray, n_iter: int
    ) -> tuple[NDArray, NDArray]:
        """Store the fitted factors and fold them; returns the dense weights as
        (G, *input_shape) and the raw-input intercepts (G,)."""
        self.factors_ = factors
        self.bias_ = bias
        self.input_mean_ = mean
        self.n_iter_ = n_iter
        self._weights = dense_weights(factors)  # (G, P)
        coef = self._weights.reshape(-1, *self.input_shape_)
        return coef, bias - self._weights @ mean.reshape(-1)
