"""Tensor logistic regression (TLR): a softmax over classes with one rank-R CP tensor
per class, fitted by L-BFGS on one mode at a time (docs/equations.md, TLR).

It also fits soft targets (rows of class probabilities), which is how the gate of the
mixture of experts is trained on the responsibilities.
"""

from __future__ import annotations

import json
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import minimize
from scipy.special import softmax
from sklearn.base import ClassifierMixin
from sklearn.utils.multiclass import check_classification_targets

from . import algebra, blocks, validation
from .io import FileContent, ModelFile, ModelFileMixin, factor_tensors
from .single_cp import SingleCPModel

__all__ = ["TensorLogisticRegression"]

#: L-BFGS iterations allowed per mode block.
_BLOCK_MAXITER = 500
#: Alternating sweeps that warm-start the joint refinement of a standalone fit.
_WARM_SWEEPS = 10


def fit_softmax_factors(
    unfolded: list[NDArray],
    targets: NDArray,
    weights: NDArray,
    factors: list[NDArray],
    bias: NDArray,
    alpha: float,
    max_sweeps: int,
    tol: float,
    block_maxiter: int = _BLOCK_MAXITER,
) -> tuple[list[NDArray], NDArray, float, int, bool]:
    """Alternate L-BFGS over the modes of a CP softmax model.

    Parameters
    ----------
    unfolded : mode-d unfoldings of the centred samples, (n, I_d, P / I_d) each
    targets : (n, K) class probabilities (one-hot for labels)
    weights : (n,) sample weights
    factors : starting factors, one (K, R, I_d) array per mode (updated in place)
    bias : (K,) starting biases
    alpha : penalty on ``sum_k sum_d ||V_k^(d)||_F^2``
    max_sweeps : maximum sweeps over the modes
    tol : relative change of the class weights and biases over a sweep that
        ends the sweeps; also the L-BFGS gradient tolerance
    block_maxiter : L-BFGS iterations per block

    Returns
    -------
    factors, bias, objective, n_sweeps, converged
    """
    n_modes = len(factors)
    k, rank = factors[0].shape[:2]
    previous = np.append(algebra.dense_weights(factors).ravel(), bias)
    objective = np.inf
    for sweep in range(1, max_sweeps + 1):
        blocks_converged = True
        for d in range(n_modes):
            args = (targets, weights, alpha, block_maxiter, tol)
            if blocks.samples_form(unfolded[d], k, rank):
                coef, bias, loss, ok, _ = blocks.softmax_block_samples(
                    unfolded[d], factors, d, bias, *args
                )
            else:
                z = blocks.block_features(unfolded[d], factors, d)
                coef = np.swapaxes(factors[d], 1, 2).reshape(k, -1)
                coef, bias, loss, ok = blocks.softmax_block(z, coef, bias, *args)
            blocks_converged &= ok
            factors[d] = np.swapaxes(coef.reshape(k, -1, rank), 1, 2).copy()
            data_loss = loss - alpha * float(np.sum(coef * coef))
        algebra.rebalance(factors)  # same tensors, smaller penalty
        objective = data_loss + alpha * float(np.sum(algebra.factor_norms_sq(factors)))
        if n_modes == 1:
            return factors, bias, objective, sweep, blocks_converged
        current = np.append(algebra.dense_weights(factors).ravel(), bias)
        if algebra.relative_change(current, previous) <= tol:
            return factors, bias, objective, sweep, True
        previous = current
    return factors, bias, objective, max_sweeps, False


def softmax_objective(
    factors: list[NDArray],
    bias: NDArray,
    unfolded: list[NDArray],
    targets: NDArray,
    weights: NDArray,
    alpha: float,
) -> tuple[float, list[NDArray], NDArray]:
    """Penalised objective of the TLR and its analytic gradient.

    ``L = -sum_n w_n sum_k t_nk log p(k | X_n) + alpha sum_k sum_d ||V_k^(d)||^2``.

    Returns
    -------
    loss, gradient per factor (each (K, R, I_d)), gradient of the bias (K,)
    """
    k, rank = factors[0].shape[:2]
    grads = []
    loss = 0.0
    grad_logits = np.zeros_like(targets)
    for d in range(len(factors)):
        z = blocks.block_features(unfolded[d], factors, d)
        coef = np.swapaxes(factors[d], 1, 2).reshape(k, -1)
        logits = np.matmul(z, coef[:, :, None])[:, :, 0].T + bias
        loss, grad_logits = blocks.softmax_loss(logits, targets, weights)
        g = np.matmul(np.swapaxes(z, 1, 2), grad_logits.T[:, :, None])[:, :, 0]
        grads.append(np.swapaxes(g.reshape(k, -1, rank), 1, 2) + 2 * alpha * factors[d])
    loss += alpha * float(sum(np.sum(f * f) for f in factors))
    return loss, grads, grad_logits.sum(axis=0)


def refine_softmax_factors(
    unfolded: list[NDArray],
    targets: NDArray,
    weights: NDArray,
    factors: list[NDArray],
    bias: NDArray,
    alpha: float,
    max_iter: int,
    tol: float,
) -> tuple[list[NDArray], NDArray, float, int, bool]:
    """L-BFGS over all factors and biases jointly (docs/equations.md, eq. (C)).

    Alternating over the modes is cheap per step but zig-zags when the penalty
    is small; the joint problem converges in far fewer iterations once the
    alternating sweeps have found the right basin. The gradient tolerance is
    ``tol`` times the total sample weight (the loss is a sum over samples).

    Returns
    -------
    factors, bias, objective, n_iter, converged
    """
    shapes = [f.shape for f in factors]
    sizes = np.cumsum([0] + [f.size for f in factors])

    def unpack(theta: NDArray) -> tuple[list[NDArray], NDArray]:
        fs = [
            theta[sizes[d] : sizes[d + 1]].reshape(shapes[d])
            for d in range(len(shapes))
        ]
        return fs, theta[sizes[-1] :]

    def fun(theta: NDArray) -> tuple[float, NDArray]:
        fs, b = unpack(theta)
        loss, grads, grad_b = softmax_objective(
            fs, b, unfolded, targets, weights, alpha
        )
        return loss, np.concatenate([g.ravel() for g in grads] + [grad_b])

    theta0 = np.concatenate([f.ravel() for f in factors] + [bias])
    f0 = fun(theta0)[0]
    res = minimize(
        fun,
        theta0,
        jac=True,
        method="L-BFGS-B",
        options={
            "maxiter": max_iter,
            "gtol": tol * max(float(weights.sum()), 1.0),
            "ftol": 1e-15,
            "maxcor": 20,
        },
    )
    theta, objective = (res.x, float(res.fun)) if res.fun <= f0 else (theta0, f0)
    fs, b = unpack(theta)
    fs = algebra.rebalance([f.copy() for f in fs])
    return fs, b.copy(), objective, int(res.nit), res.nit < max_iter


def start_factors(
    Xc: NDArray,
    targets: NDArray,
    weights: NDArray,
    shape: tuple[int, ...],
    rank: int,
    rng: np.random.Generator,
) -> tuple[list[NDArray], NDArray]:
    """Data-driven start of a CP softmax model: the other modes from the class-mean
    differences, the first mode at zero, biases at the log class frequencies."""
    prior = weights @ targets / weights.sum()
    factors = blocks.cross_moment_start(Xc, targets.T, weights, shape, rank, rng)
    factors[0] = np.zeros_like(factors[0])
    return factors, np.log(np.clip(prior, 1e-12, None))


class TensorLogisticRegression(ModelFileMixin, ClassifierMixin, SingleCPModel):
    """Multiclass tensor logistic regression (softmax with a CP tensor per class).

    ``p(k | X) = softmax_k(b_k + <V_k, X>)`` with ``V_k`` of CP rank R, fitted by
    minimising the weighted cross-entropy plus ``alpha sum_k sum_d ||V_k^(d)||^2``,
    with analytic gradients and SciPy's L-BFGS, one mode at a time. With 2-D X and
    ``input_shape=None`` this is multinomial logistic regression.

    ``fit`` takes class labels (n,), or soft targets: an (n, K) array of class
    probabilities with K >= 2 whose rows sum to 1 (then ``classes_`` is
    ``arange(K)``). A single column (n, 1) is read as labels, with sklearn's
    ``DataConversionWarning``.

    Parameters
    ----------
    rank : int, default=1
        CP rank of each class tensor.
    alpha : float, default=1e-2
        Penalty on the squared Frobenius norms of the factor matrices.
    input_shape : tuple of int, optional
        Shape (I_1, ..., I_D) of a sample when X is given flattened as (n, P).
    max_iter : int, default=200
        Maximum number of L-BFGS iterations of the joint fit over all factors
        (after a few alternating sweeps over the modes that warm-start it).
    tol : float, default=1e-6
        Gradient tolerance of the joint L-BFGS fit, per unit of total sample
        weight. The warm-up sweeps over the modes use it unscaled, as the
        per-block L-BFGS gradient tolerance and as the relative change of the
        weights that ends them early.
    random_state : int, RandomState instance or None, default=None
        Seeds the padding of the data-driven start.

    Attributes
    ----------
    classes_ : ndarray of shape (n_classes,)
    factors_ : list of ndarray, one of shape (n_classes, rank, I_d) per mode
    bias_ : ndarray of shape (n_classes,)
        Biases for centred inputs ``X - input_mean_``.
    coef_ : ndarray of shape (n_classes, *input_shape_)
        Dense class weight tensors (only differences between classes are
        identifiable; the penalty picks the minimum-norm set).
    intercept_ : ndarray of shape (n_classes,)
        Biases for raw inputs.
    input_mean_ : ndarray of shape input_shape_
    input_shape_ : tuple of int
    n_features_in_ : int
    n_iter_ : int
        L-BFGS iterations of the joint fit.
    objective_ : float
        Final value of the penalised objective.

    Examples
    --------
    >>> import numpy as np
    >>> from tme import TensorLogisticRegression
    >>> rng = np.random.default_rng(0)
    >>> X = rng.normal(size=(300, 4, 5))
    >>> y = (X[:, 0, 0] + X[:, 1, 2] > 0).astype(int)
    >>> clf = TensorLogisticRegression(rank=2, alpha=1e-3).fit(X, y)
    >>> bool(clf.score(X, y) > 0.95)
    True
    >>> clf.predict_proba(X[:2]).shape
    (2, 2)
    """

    model_kind = "tlr"

    @validation.single_blas_thread
    def fit(
        self, X: ArrayLike, y: ArrayLike, sample_weight: ArrayLike | None = None
    ) -> TensorLogisticRegression:
        """Fit on class labels or on soft targets.

        Parameters
        ----------
        X : array_like of shape (n_samples, I_1, ..., I_D) or (n_samples, P)
        y : array_like of shape (n_samples,) or (n_samples, n_classes)
            Labels, or class probabilities (rows summing to 1, n_classes >= 2).
        sample_weight : array_like of shape (n_samples,), optional

        Returns
        -------
        self : TensorLogisticRegression
        """
        rank, alpha, max_iter, tol = self._checked_params(strict_tol=True)
        y_shape = np.asarray(y).shape if y is not None else ()
        soft = len(y_shape) == 2 and y_shape[1] >= 2
        if soft:
            X2, y2 = validation.validate_X(
                self, X, fit=True, y=y, multi_output=True, y_numeric=True
            )
            targets = np.asarray(y2, dtype=np.float64)
            if np.any(targets < 0) or not np.allclose(targets.sum(axis=1), 1.0):
                raise ValueError(
                    "soft targets must be non-negative with rows summing to 1; "
                    f"found row sums in [{targets.sum(axis=1).min():.6g}, "
                    f"{targets.sum(axis=1).max():.6g}] and minimum "
                    f"{targets.min():.6g}"
                )
            self.classes_ = np.arange(targets.shape[1])
        else:
            X2, y2 = validation.validate_X(self, X, fit=True, y=y)
            check_classification_targets(y2)
            self.classes_, labels = np.unique(y2, return_inverse=True)
            targets = np.eye(len(self.classes_))[labels]
        shape = self.input_shape_
        if len(self.classes_) >= 2:  # fewer is refused below, in the user's terms
            validation.check_file_caps(
                "TensorLogisticRegression",
                "tlr",
                shape,
                len(self.classes_),
                0,
                rank,
                [],
                f"rank={rank}",
            )
        # Inputs whose squares leave float64 are fitted divided by a power of two
        # (exact), with the penalty that makes the two problems the same; the class
        # weights are 2**-ex times the fitted ones, the logits the same.
        ex = validation.scale_exponent(X2)
        X2 = np.ldexp(X2, -ex)
        alpha_fit = validation.rescaled_penalty(alpha, -ex, len(shape), 0)
        sw, mean, Xc, rng = self._centred(X2, sample_weight)
        present = np.flatnonzero(sw @ targets > 0)
        if len(self.classes_) < 2 or present.size < 2:
            raise ValueError(
                "TensorLogisticRegression needs at least 2 classes with positive "
                f"weight; found {present.size} class"
                f"{'' if present.size == 1 else 'es'}"
            )
        factors, bias = start_factors(Xc, targets, sw, shape, rank, rng)
        unfolded = algebra.unfoldings(Xc, shape)
        if len(shape) > 1:
            factors, bias, *_ = fit_softmax_factors(
                unfolded, targets, sw, factors, bias, alpha_fit, _WARM_SWEEPS, tol, 50
            )
        factors, bias, objective, n_iter, converged = refine_softmax_factors(
            unfolded, targets, sw, factors, bias, alpha_fit, max_iter, tol
        )
        self.objective_ = objective  # the same in the caller's units
        # X is only ever divided (ex >= 0): the class weights shrink, the logits
        # are those fitted, so nothing can overflow here
        self._set_fitted(
            algebra.scaled_factors(factors, -ex),
            bias,
            np.ldexp(mean, ex).reshape(shape),
            n_iter,
        )
        if not converged:
            validation.warn_not_converged(
                "TensorLogisticRegression", max_iter, "L-BFGS iterations", tol
            )
        return self

    def _set_fitted(
        self, factors: list[NDArray], bias: NDArray, mean: NDArray, n_iter: int
    ) -> tuple[NDArray, NDArray]:
        self.coef_, self.intercept_ = super()._set_fitted(factors, bias, mean, n_iter)
        return self.coef_, self.intercept_

    def _file_content(self) -> FileContent:
        tensors = {"gate.bias": self.bias_, **factor_tensors("gate", self.factors_)}
        meta = {"classes": json.dumps(np.asarray(self.classes_).tolist())}
        return FileContent(tensors, meta, len(self.bias_), 0)

    def _restore(self, m: ModelFile) -> None:
        if "classes" in m.metadata:
            self.classes_ = _classes_array(json.loads(m.metadata["classes"]))
        else:
            self.classes_ = np.arange(m.n_experts)
        self.objective_ = float("nan")
        self._set_fitted(
            m.factors("gate"), m.tensors["gate.bias"], m.input_mean, m.n_iter
        )

    def _logits(self, X: ArrayLike, method: str) -> NDArray[np.float64]:
        """Class logits (n, n_classes), checked finite: every method needs them."""
        X2, _ = validation.validate_X(self, X, fit=False)
        with validation.overflow_checked():
            logits = (X2 - self.input_mean_.reshape(-1)) @ self._weights.T + self.bias_
        return validation.check_finite_result(method, logits)

    def decision_function(self, X: ArrayLike) -> NDArray[np.float64]:
        """Class logits (n, n_classes); for two classes the logit difference (n,).

        Parameters
        ----------
        X : array_like of shape (n_samples, *input_shape_) or (n_samples, P)
        """
        logits = self._logits(X, "decision_function")
        if logits.shape[1] != 2:
            return logits
        with validation.overflow_checked():
            diff = logits[:, 1] - logits[:, 0]
        return validation.check_finite_result("decision_function", diff)

    def predict_proba(self, X: ArrayLike) -> NDArray[np.float64]:
        """Class probabilities, shape (n_samples, n_classes).

        Parameters
        ----------
        X : array_like of shape (n_samples, *input_shape_) or (n_samples, P)
        """
        # scipy's softmax subtracts the largest logit: finite logits, however
        # large, give probabilities in [0, 1] summing to 1
        return softmax(self._logits(X, "predict_proba"), axis=1)

    def predict_log_proba(self, X: ArrayLike) -> NDArray[np.float64]:
        """Logarithm of :meth:`predict_proba`.

        Parameters
        ----------
        X : array_like of shape (n_samples, *input_shape_) or (n_samples, P)
        """
        logits = self._logits(X, "predict_log_proba")
        with validation.overflow_checked():
            log_proba = logits - np.logaddexp.reduce(logits, axis=1, keepdims=True)
        return validation.check_finite_result("predict_log_proba", log_proba)

    def predict(self, X: ArrayLike) -> NDArray:
        """Most probable class of each sample, shape (n_samples,).

        Parameters
        ----------
        X : array_like of shape (n_samples, *input_shape_) or (n_samples, P)
        """
        logits = self._logits(X, "predict")
        return self.classes_[np.argmax(logits, axis=1)]


def _classes_array(classes: list[Any]) -> NDArray:
    """Class labels as written (JSON numbers, strings or booleans) in the NumPy dtype
    that holds them exactly: integers above 2**63 - 1 need uint64, which
    ``np.asarray`` would turn into float64."""
    if classes and all(isinstance(c, int) and not isinstance(c, bool) for c in classes):
        lo, hi = min(classes), max(classes)
        int64 = np.iinfo(np.int64)
        if lo >= 0 and hi > int64.max:
            return np.array(classes, dtype=np.uint64)
        if lo < int64.min or hi > int64.max:
            return np.array(classes, dtype=object)
        return np.array(classes, dtype=np.int64)
    return np.asarray(classes)
