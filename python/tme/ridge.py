"""Tensor ridge regression (TRR): one rank-R CP weight tensor per output, fitted by
alternating least squares with an unpenalised intercept (docs/equations.md, TRR).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray
from sklearn.base import RegressorMixin

from . import algebra, blocks, validation
from .io import FileContent, ModelFile, ModelFileMixin, factor_tensors
from .single_cp import SingleCPModel

__all__ = ["TensorRidge"]


def fit_ridge_factors(
    unfolded: list[NDArray],
    targets: NDArray,
    weights: NDArray,
    factors: list[NDArray],
    alpha: float,
    max_sweeps: int,
    tol: float,
    moments: blocks.Moments | None = None,
    moment_sets: NDArray | None = None,
) -> tuple[list[NDArray], NDArray, int, bool]:
    """Weighted ALS for G independent CP ridge problems sharing one design.

    Parameters
    ----------
    unfolded : mode-d unfoldings of the centred samples, (n, I_d, P / I_d) each
    targets : (G, n) targets, one row per CP tensor
    weights : (G, n) or (n,) sample weights
    factors : starting factors, one (G, R, I_d) array per mode (updated in place)
    alpha : ridge penalty on ``sum_d ||W^(d)||_F^2``
    max_sweeps : maximum number of sweeps over the modes
    tol : stop when a sweep lowers the penalised objective (summed over the
        groups) by less than ``tol`` relative
    moments : optional weighted moments of (samples, outputs); when given, every
        block is solved from them (docs/equations.md, eq. (B'')) and target row
        g must be output ``g % n_outputs`` of the moments' outputs, weighted by
        moment set ``moment_sets[g]`` (default 0)

    Returns
    -------
    factors, intercepts (G,), n_sweeps, converged
    """
    n_modes = len(factors)
    rank = factors[0].shape[1]
    g = targets.shape[0]
    w = np.broadcast_to(weights, targets.shape)
    if moments is not None:
        n_out = moments.ybar.shape[1]
        which = np.zeros(g, dtype=int) if moment_sets is None else moment_sets
        u = np.eye(n_out)[np.arange(g) % n_out]
    previous = np.inf
    bias = np.zeros(g)
    for sweep in range(1, max_sweeps + 1):
        for d in range(n_modes):
            if moments is None:
                z = blocks.block_features(unfolded[d], factors, d)
                coef, bias = blocks.ridge_block(z, w, targets, alpha)
            else:
                coef, bias, sse = moments.ridge_block(
                    which,
                    factors,
                    d,
                    output_mix=u,
                    input_offset=None,
                    target_offset=None,
                    alpha=alpha,
                )
            factors[d] = np.swapaxes(coef.reshape(g, -1, rank), 1, 2).copy()
        algebra.rebalance(factors)  # same tensors, smaller penalty
        if moments is None:
            fitted = np.matmul(z, coef[:, :, None])[:, :, 0] + bias[:, None]
            sse = np.sum(w * (targets - fitted) ** 2, axis=1)
        objective = float(
            np.sum(sse) + alpha * np.sum(algebra.factor_norms_sq(factors))
        )
        # A single mode is solved exactly by one sweep.
        if n_modes == 1 or previous - objective <= tol * abs(objective):
            return factors, bias, sweep, True
        previous = objective
    return factors, bias, max_sweeps, False


class TensorRidge(ModelFileMixin, RegressorMixin, SingleCPModel):
    """Tensor ridge regression with CP (rank-R) weight tensors.

    For each output j, ``y_j = b_j + <W_j, X> + noise`` with
    ``W_j = sum_r w_jr^(1) o ... o w_jr^(D)``, fitted by minimising
    ``sum_n s_n (y_nj - b_j - <W_j, X_n>)^2 + alpha sum_d ||W_j^(d)||_F^2`` with
    alternating least squares over the modes. The intercept is not penalised.
    With 2-D X and ``input_shape=None`` this is ridge regression (order 1).

    Parameters
    ----------
    rank : int, default=1
        CP rank R of each weight tensor.
    alpha : float, default=1e-2
        Penalty on the squared Frobenius norms of the factor matrices.
    input_shape : tuple of int, optional
        Shape (I_1, ..., I_D) of one sample when X is given flattened as (n, P).
        Not needed when X is passed as (n, I_1, ..., I_D).
    max_iter : int, default=200
        Maximum number of ALS sweeps over the modes.
    tol : float, default=1e-6
        Stop when a sweep lowers the penalised objective by less than ``tol``
        relative (as TensorLy's CP solvers do).
    random_state : int, RandomState instance or None, default=None
        Seeds the padding of the data-driven start when the rank exceeds what the
        data's cross-moment tensor provides.

    Attributes
    ----------
    coef_ : ndarray of shape (n_outputs, *input_shape_) or (*input_shape_,)
        Dense weight tensors (the latter for 1-D y).
    intercept_ : ndarray of shape (n_outputs,) or float
        Intercepts for raw (uncentred) inputs: ``predict(X) = <coef_, X> +
        intercept_``.
    factors_ : list of ndarray, one of shape (n_outputs, rank, I_d) per mode
        CP factors (as stored in the model file).
    bias_ : ndarray of shape (n_outputs,)
        Intercepts for centred inputs ``X - input_mean_``.
    input_mean_ : ndarray of shape input_shape_
        Weighted mean of the training samples.
    input_shape_ : tuple of int
    n_features_in_ : int
    n_iter_ : int
        Number of ALS sweeps run.

    Examples
    --------
    >>> import numpy as np
    >>> from tme import TensorRidge
    >>> rng = np.random.default_rng(0)
    >>> X = rng.normal(size=(200, 4, 5))
    >>> W = np.outer(rng.normal(size=4), rng.normal(size=5))
    >>> y = np.einsum("nij,ij->n", X, W) + 0.01 * rng.normal(size=200)
    >>> model = TensorRidge(rank=1).fit(X, y)
    >>> bool(np.allclose(model.coef_, W, atol=0.01))
    True
    """

    model_kind = "trr"

    def __sklearn_tags__(self):  # type: ignore[no-untyped-def]
        tags = super().__sklearn_tags__()
        tags.target_tags.multi_output = True
        return tags

    @validation.single_blas_thread
    def fit(
        self, X: ArrayLike, y: ArrayLike, sample_weight: ArrayLike | None = None
    ) -> TensorRidge:
        """Fit the CP weights by alternating least squares.

        Parameters
        ----------
        X : array_like of shape (n_samples, I_1, ..., I_D) or (n_samples, P)
        y : array_like of shape (n_samples,) or (n_samples, n_outputs)
        sample_weight : array_like of shape (n_samples,), optional
            Non-negative weights; an integer weight equals repeating the sample.

        Returns
        -------
        self : TensorRidge
        """
        rank, alpha, max_iter, tol = self._checked_params(strict_tol=False)
        X2, y = validation.validate_X(
            self, X, fit=True, y=y, multi_output=True, y_numeric=True
        )
        y2 = np.asarray(y, dtype=np.float64)
        self._y_ndim = y2.ndim
        shape = self.input_shape_
        n_out = 1 if y2.ndim == 1 else int(np.prod(y2.shape[1:]))
        validation.check_file_caps(
            "TensorRidge", "trr", shape, 1, n_out, None, [rank], f"rank={rank}"
        )
        # Data whose squares leave float64 are fitted divided by powers of two (exact),
        # with the penalty that makes the two problems the same; the weights are
        # 2**(ey - ex) times the fitted ones.
        ex, ey = validation.scale_exponent(X2), validation.scale_exponent(y2)
        X2 = np.ldexp(X2, -ex)
        targets = np.ldexp(y2.reshape(y2.shape[0], -1), -ey).T.copy()  # (J, n)
        alpha_fit = validation.rescaled_penalty(alpha, ey - ex, len(shape), 2 * ey)
        sw, mean, Xc, rng = self._centred(X2, sample_weight)
        unfolded = algebra.unfoldings(Xc, shape)
        factors = blocks.cross_moment_start(Xc, targets, sw, shape, rank, rng)
        moments = None
        if blocks.use_moments(shape, rank, len(targets)):
            moments = blocks.Moments(Xc, targets.T, sw[None], shape)
        factors, bias, n_iter, converged = fit_ridge_factors(
            unfolded, targets, sw, factors, alpha_fit, max_iter, tol, moments
        )
        with validation.overflow_checked():
            self._set_fitted(
                algebra.scaled_factors(factors, ey - ex),
                np.ldexp(bias, ey),
                np.ldexp(mean, ex).reshape(shape),
                n_iter,
            )
        validation.check_finite_parameters(
            "TensorRidge",
            f"y of magnitude up to {np.ldexp(np.abs(targets).max(), ey):.3g} "
            f"and X of magnitude up to {np.ldexp(np.abs(X2).max(), ex):.3g} give "
            "weights and intercepts beyond the float64 maximum "
            f"{np.finfo(np.float64).max:.3g}",
            factors_=self.factors_,
            bias_=self.bias_,
            coef_=self.coef_,
            intercept_=self.intercept_,
        )
        if not converged:
            validation.warn_not_converged("TensorRidge", max_iter, "ALS sweeps", tol)
        return self

    def _set_fitted(
        self, factors: list[NDArray], bias: NDArray, mean: NDArray, n_iter: int
    ) -> tuple[NDArray, NDArray]:
        coef, intercept = super()._set_fitted(factors, bias, mean, n_iter)
        if self._y_ndim == 1:
            self.coef_, self.intercept_ = coef[0], float(intercept[0])
        else:
            self.coef_, self.intercept_ = coef, intercept
        return coef, intercept

    def _file_content(self) -> FileContent:
        tensors = {"expert.0.bias": self.bias_}
        tensors.update(factor_tensors("expert.0", self.factors_))
        meta = {"target_ndim": str(self._y_ndim)}
        return FileContent(tensors, meta, 1, len(self.bias_))

    def _restore(self, m: ModelFile) -> None:
        self._y_ndim = int(m.metadata.get("target_ndim", "2"))
        bias = m.tensors["expert.0.bias"]
        self._set_fitted(m.factors("expert.0"), bias, m.input_mean, m.n_iter)

    def predict(self, X: ArrayLike) -> NDArray[np.float64]:
        """Predict the outputs.

        Parameters
        ----------
        X : array_like of shape (n_samples, *input_shape_) or (n_samples, P)

        Returns
        -------
        ndarray of shape (n_samples,) or (n_samples, n_outputs)
        """
        X2, _ = validation.validate_X(self, X, fit=False)
        with validation.overflow_checked():
            y = (X2 - self.input_mean_.reshape(-1)) @ self._weights.T + self.bias_
        validation.check_finite_result("predict", y)
        return y[:, 0] if self._y_ndim == 1 else y
