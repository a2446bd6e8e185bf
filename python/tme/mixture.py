"""Tensor-variate mixture of experts (TME): a CP softmax gate over CP ridge experts
with full output covariances, fitted by generalised EM (docs/equations.md, TME).

Every M-step block is an exact or monotone maximiser of the penalised expected
complete log-likelihood, so the penalised log-likelihood never decreases.
"""

from __future__ import annotations

import json
import warnings
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.special import log_softmax, logsumexp, softmax
from sklearn.base import BaseEstimator, RegressorMixin
from sklearn.utils import check_array, check_random_state

from . import algebra, validation
from .em import COLLAPSE_MASS, log_gaussians, n_free_parameters, output_scale
from .exceptions import CollapsedExpertWarning
from .io import FileContent, ModelFile, ModelFileMixin, factor_tensors
from .selection import FitData, fit_with_choices
from .starts import STARTS

__all__ = ["MixtureParams", "TensorMixtureOfExperts"]


def _is_auto(value: Any) -> bool:
    return isinstance(value, str) and value == "auto"


class MixtureParams(NamedTuple):
    """The checked parameters of one :meth:`TensorMixtureOfExperts.fit`; None where
    the parameter is ``"auto"`` (chosen on held-out samples)."""

    n_experts: int | None
    gate_rank: int | None
    expert_ranks: list[int] | None
    gate_alpha: float
    expert_alpha: float
    max_iter: int
    tol: float
    n_init: int
    reg_covar: float
    max_rank: int
    max_experts: int
    validation_fraction: float


_INITS = ("auto", *STARTS)


class TensorMixtureOfExperts(ModelFileMixin, RegressorMixin, BaseEstimator):
    """Tensor-variate mixture of experts regression.

    ``p(y | X) = sum_k g_k(X) N(y | mu_k(X), Sigma_k)`` with a tensor softmax gate
    ``g_k(X) = softmax_k(b_k + <V_k, X>)`` (rank ``gate_rank``) and tensor ridge
    experts ``mu_kj(X) = b_kj + <W_kj, X>`` (rank ``expert_rank``), fitted by EM
    with penalties ``gate_alpha sum ||V^(d)||^2`` and ``expert_alpha`` on the
    expert factors (see docs/equations.md for the exact objective). With 2-D X and
    ``input_shape=None`` it is the classical (vector) mixture of experts.

    Parameters
    ----------
    n_experts : int or "auto", default=2
        ``"auto"``: 1, 2, ... experts are fitted (at most ``max_experts``) and the
        number chosen on held-out samples (see Notes); ``n_experts_`` says which.
    gate_rank : int or "auto", default=1
        ``"auto"``: chosen on held-out samples up to ``max_rank``.
    expert_rank : int, sequence of int or "auto", default=1
        One rank for all experts, one per expert, or ``"auto"``: a rank per
        expert chosen on held-out samples up to ``max_rank``.
    gate_alpha : float, default=1e-2
    expert_alpha : float, default=1e-2
        Ridge penalty of the experts, on the same scale as
        :class:`TensorRidge`'s ``alpha``.
    input_shape : tuple of int, optional
        Shape of one sample when X is given flattened as (n, P).
    max_iter : int, default=100
        Maximum number of EM iterations.
    tol : float, default=1e-5
        EM stops when the penalised log-likelihood rises by less than ``tol``
        times its absolute value in one iteration, or stalls: rises by less
        than ``10 * tol`` times its absolute value per iteration on average over
        the last 10 iterations (a weakly identified fit that creeps; see
        ``tme.em.stopping_rule`` and docs/equations.md, "Stop"). Both count as
        converged; ``tol=0`` stops only when it no longer rises.
    init : {"auto", "labels", "subspace", "trr", "kmeans", "random"}, default="auto"
        Initial responsibilities, to which the first M-step fits each expert and
        the gate (docs/equations.md, "Starts"). ``"labels"``: from
        ``init_labels`` (one expert per training sample, e.g. the movement
        performed). ``"trr"``: the paper's start: a tensor ridge regression on
        all samples, every expert at its weights moved along a random rank-one
        direction of its own (the symmetry breaker), a uniform gate.
        ``"subspace"``: the samples projected on the span of that regression's
        factors (a few dozen features), a vector mixture of experts fitted there
        from random starts, its responsibilities. ``"kmeans"``: k-means on the
        standardised outputs. ``"random"``: random soft responsibilities.
        ``"auto"`` is ``"labels"`` when ``init_labels`` is given, else
        ``"subspace"``, ``"kmeans"`` and ``"trr"`` in turn over the ``n_init``
        starts (``"kmeans"`` and ``"trr"`` for vector inputs, whose regression
        spans too few directions for ``"subspace"``).
    n_init : int, default=1
        Number of data-driven starts. With more than one, each start is fitted
        on all but ``validation_fraction`` of the samples, the one with the best
        held-out log-likelihood is kept and refitted on all samples
        (``init_used_`` says which). Starts from labels run once.
    random_state : int, RandomState instance or None, default=None
    verbose : int, default=0
        Print the penalised log-likelihood of every EM iteration when > 0.
    reg_covar : float, default=1e-6
        Covariance floor, relative to the mean output variance: every
        ``Sigma_k >= reg_covar * var(Y) * I`` (a fixed conjugate prior term, so
        EM stays monotone).
    max_rank : int, default=3
        Largest rank an ``"auto"`` rank may take.
    max_experts : int, default=8
        Largest number of experts ``n_experts="auto"`` may take.
    validation_fraction : float, default=0.2
        Share of the training samples held out to choose starts, ranks and the
        number of experts (used only when something is chosen).
    n_jobs : int or None, default=None
        Jobs that fit the candidates of a choice (starts, ranks, numbers of
        experts) at once, through joblib: None is one unless a
        ``joblib.parallel_config`` context says otherwise (e.g. the ``"dask"``
        backend of a ``distributed.Client``), -1 all cores. The result does not
        depend on it (docs/parallel.md).

    Attributes
    ----------
    gate_factors_ : list of ndarray, one (n_experts, gate_rank, I_d) per mode
    gate_bias_ : ndarray of shape (n_experts,)
    expert_factors_ : list (per expert) of lists (per mode) of ndarray
        ``expert_factors_[k][d]`` has shape (n_outputs, expert_rank[k], I_d).
    expert_bias_ : ndarray of shape (n_experts, n_outputs)
    covariances_ : ndarray of shape (n_experts, n_outputs, n_outputs)
    input_mean_ : ndarray of shape input_shape_
        Mean of the training samples (the centering of every weight).
    input_shape_ : tuple of int
    n_features_in_ : int
    log_likelihood_ : ndarray of shape (n_iter_ + 1,)
        Penalised log-likelihood after the start and after every EM iteration.
    n_iter_ : int
        EM iterations run (in the kept start).
    converged_ : bool
    init_used_ : str
        The start that produced the kept fit.
    n_experts_ : int
    gate_rank_ : int
    expert_rank_ : tuple of int
        The number of experts and the ranks fitted (given or chosen).
    selection_ : list of dict
        What a held-out choice tried, in order: one row per candidate with its
        step, number of experts, ranks, mean held-out log-likelihood per sample
        and its standard error, BIC on the training part, seconds, and whether
        it was chosen (for a start's row: the best start of its candidate, which
        may be a number of experts not chosen). Empty when nothing was chosen.

    Notes
    -----
    EM ascends the penalised log-likelihood of docs/equations.md, eq. (D); every
    block of the M-step is exact or monotone, so ``log_likelihood_`` never
    decreases. An expert whose responsibilities collapse (less than one sample's
    worth) is kept, with a :class:`tme.CollapsedExpertWarning`: its weights
    shrink under the penalty and its covariance widens, and no value becomes NaN.
    The expert blocks use an N-free form built from responsibility-weighted
    moments when the input is small (P <= 1024), and the direct form otherwise.

    Choices (several starts, an ``"auto"`` rank or number of experts) are made
    on held-out samples: the candidates are fitted on all but
    ``validation_fraction`` of the samples, scored by their mean held-out
    log-likelihood, and the simplest candidate within one standard error of the
    best is kept (fewer experts, lower ranks). Ranks are chosen by cutting a fit
    at ``max_rank`` to its strongest rank-one components, the gate first, then
    each expert in turn, each cut refined by a few EM iterations before it is
    scored; experts are counted 1, 2, ... until two in a row fail to improve by
    one standard error, each number from 3 on also started by splitting the
    worst expert of the best fit with one fewer (greedy growth,
    docs/equations.md). The choice is then refitted on all samples,
    warm-started. ``selection_`` lists what was tried.

    Examples
    --------
    >>> import numpy as np
    >>> from tme import TensorMixtureOfExperts
    >>> rng = np.random.default_rng(0)
    >>> X = rng.normal(size=(400, 4, 4))
    >>> side = X[:, 0, 0] > 0
    >>> y = np.where(side, 2 * X[:, 1, 1], -3 * X[:, 2, 2])
    >>> model = TensorMixtureOfExperts(n_experts=2, random_state=0)
    >>> _ = model.fit(X, y, init_labels=side.astype(int))
    >>> bool(model.score(X, y) > 0.9)
    True
    """

    model_kind = "tme"

    def __init__(
        self,
        n_experts: int | str = 2,
        gate_rank: int | str = 1,
        expert_rank: int | tuple[int, ...] | str = 1,
        gate_alpha: float = 1e-2,
        expert_alpha: float = 1e-2,
        input_shape: tuple[int, ...] | None = None,
        max_iter: int = 100,
        tol: float = 1e-5,
        init: str = "auto",
        n_init: int = 1,
        random_state: Any = None,
        verbose: int = 0,
        reg_covar: float = 1e-6,
        max_rank: int = 3,
        max_experts: int = 8,
        validation_fraction: float = 0.2,
        n_jobs: int | None = None,
    ) -> None:
        self.n_experts = n_experts
        self.gate_rank = gate_rank
        self.expert_rank = expert_rank
        self.gate_alpha = gate_alpha
        self.expert_alpha = expert_alpha
        self.input_shape = input_shape
        self.max_iter = max_iter
        self.tol = tol
        self.init = init
        self.n_init = n_init
        self.random_state = random_state
        self.verbose = verbose
        self.reg_covar = reg_covar
        self.max_rank = max_rank
        self.max_experts = max_experts
        self.validation_fraction = validation_fraction
        self.n_jobs = n_jobs

    def __sklearn_tags__(self):  # type: ignore[no-untyped-def]
        tags = super().__sklearn_tags__()
        tags.target_tags.multi_output = True
        tags.non_deterministic = False
        return tags

    # ------------------------------------------------------------------ fitting

    @validation.single_blas_thread
    def fit(
        self,
        X: ArrayLike,
        y: ArrayLike,
        init_labels: ArrayLike | None = None,
        groups: ArrayLike | None = None,
    ) -> TensorMixtureOfExperts:
        """Fit by EM.

        Parameters
        ----------
        X : array_like of shape (n_samples, I_1, ..., I_D) or (n_samples, P)
        y : array_like of shape (n_samples,) or (n_samples, n_outputs)
        init_labels : array_like of shape (n_samples,), optional
            Expert index in ``[0, n_experts)`` of each training sample, used to
            initialise expert k and the gate.
        groups : array_like of shape (n_samples,), optional
            Group of each training sample (e.g. the repetition of a recording):
            a held-out choice then holds out whole groups, as near
            ``validation_fraction`` of the samples as whole groups allow. Give it
            for time series, whose neighbouring samples are nearly copies of each
            other; unused when nothing is chosen.

        Returns
        -------
        self : TensorMixtureOfExperts
        """
        p = self._checked_params()
        X2, y = validation.validate_X(
            self, X, fit=True, y=y, multi_output=True, y_numeric=True
        )
        Y = np.asarray(y, dtype=np.float64)
        self._y_ndim = Y.ndim
        Y = Y.reshape(Y.shape[0], -1)
        n = X2.shape[0]
        k_min = 1 if p.n_experts is None else p.n_experts
        if n < k_min:
            raise ValueError(
                f"TensorMixtureOfExperts with n_experts={k_min} needs at least "
                f"{k_min} samples; found n_samples={n}"
                + (" (1 sample)" if n == 1 else "")
            )
        labels = validation.check_init_labels(init_labels, n, p.n_experts, self.init)
        group_index = validation.check_groups(groups, n)
        init = self.init
        if init == "auto" and labels is not None:
            init = "labels"

        shape = tuple(self.input_shape_)
        k_cap = p.max_experts if p.n_experts is None else p.n_experts
        validation.check_file_caps(
            "TensorMixtureOfExperts",
            "tme",
            shape,
            k_cap,
            Y.shape[1],
            p.max_rank if p.gate_rank is None else p.gate_rank,
            [max(p.expert_ranks or [p.max_rank])] * k_cap,
            f"n_experts={self.n_experts!r}, gate_rank={self.gate_rank!r}, "
            f"expert_rank={self.expert_rank!r}",
        )
        # Data whose squares leave float64 are fitted divided by powers of two
        # (exact), with the penalties that make the two problems the same: the gate
        # weights are 2**-ex times the fitted ones, the expert weights 2**(ey - ex),
        # the means 2**ey and the covariances 2**(2 ey) times.
        ex, ey = validation.scale_exponent(X2), validation.scale_exponent(Y)
        X2, Y = np.ldexp(X2, -ex), np.ldexp(Y, -ey)
        mean = X2.mean(axis=0)
        data = FitData(
            Xc=X2 - mean,
            Y=Y,
            shape=shape,
            gate_alpha=validation.rescaled_penalty(p.gate_alpha, -ex, len(shape), 0),
            expert_alpha=validation.rescaled_penalty(
                p.expert_alpha, ey - ex, len(shape), 2 * ey
            ),
            reg=p.reg_covar,
            output_scale=output_scale(Y),
            log2_y=ey,
        )
        best, table = fit_with_choices(
            data,
            p,
            init,
            labels,
            check_random_state(self.random_state),
            self.verbose,
            groups=group_index,
            n_jobs=self.n_jobs,
        )
        self.log_likelihood_ = np.asarray(best.history)
        self.converged_ = best.converged
        self.init_used_ = best.init_used
        self.selection_ = [c.as_dict() for c in table]
        with validation.overflow_checked():
            self._set_fitted(
                algebra.scaled_factors(best.gate_factors, -ex),
                best.gate_bias,
                [algebra.scaled_factors(f, ey - ex) for f in best.expert_factors],
                np.ldexp(best.expert_bias, ey),
                np.ldexp(best.cov, 2 * ey),
                np.ldexp(mean, ex).reshape(shape),
                len(best.history) - 1,
            )
        top_y = np.ldexp(np.abs(Y).max(), ey)
        validation.check_finite_parameters(
            "TensorMixtureOfExperts",
            f"y holds values of magnitude up to {top_y:.3g} and the covariances_ "
            "their squares, which overflow float64 above "
            f"sqrt({np.finfo(np.float64).max:.3g}) = {validation.SQRT_MAX_FLOAT:.3g}; "
            "the weights are of magnitude y / X, with X of magnitude up to "
            f"{np.ldexp(np.abs(X2).max(), ex):.3g}",
            covariances_=self.covariances_,
            expert_bias_=self.expert_bias_,
            expert_factors_=[f for e in self.expert_factors_ for f in e],
            gate_factors_=self.gate_factors_,
        )
        if not best.converged:
            validation.warn_not_converged(
                "TensorMixtureOfExperts", p.max_iter, "EM iterations", p.tol
            )
        if best.collapsed:
            warnings.warn(
                f"expert(s) {sorted(best.collapsed)} received less than "
                f"{COLLAPSE_MASS} sample of responsibility during EM; they were "
                "kept (weights shrunk by the penalty, covariance widened).",
                CollapsedExpertWarning,
                stacklevel=3,  # past the single_blas_thread wrapper
            )
        return self

    def _checked_params(self) -> MixtureParams:
        """The constructor's parameters, each checked with a clear ValueError."""
        max_rank = validation.check_int("max_rank", self.max_rank, 1)
        max_experts = validation.check_int("max_experts", self.max_experts, 1)
        k = None
        if not _is_auto(self.n_experts):
            k = validation.check_int("n_experts", self.n_experts, 1)
        expert_ranks = None
        if not _is_auto(self.expert_rank):
            expert_ranks = validation.check_rank("expert_rank", self.expert_rank, k)
        params = MixtureParams(
            n_experts=k,
            gate_rank=None
            if _is_auto(self.gate_rank)
            else validation.check_rank("gate_rank", self.gate_rank)[0],
            expert_ranks=expert_ranks,
            gate_alpha=validation.check_float(
                "gate_alpha", self.gate_alpha, 0.0, strict=False
            ),
            expert_alpha=validation.check_float(
                "expert_alpha", self.expert_alpha, 0.0, strict=False
            ),
            max_iter=validation.check_int("max_iter", self.max_iter, 1),
            tol=validation.check_float("tol", self.tol, 0.0, strict=False),
            n_init=validation.check_int("n_init", self.n_init, 1),
            reg_covar=validation.check_float(
                "reg_covar", self.reg_covar, 0.0, strict=True
            ),
            max_rank=max_rank,
            max_experts=max_experts,
            validation_fraction=validation.check_float(
                "validation_fraction", self.validation_fraction, 0.0, strict=True
            ),
        )
        if params.validation_fraction >= 1.0:
            raise ValueError(
                "validation_fraction must lie in (0, 1); found "
                f"{self.validation_fraction!r}"
            )
        validation.check_n_jobs(self.n_jobs)
        if self.init not in _INITS:
            raise ValueError(f"init must be one of {_INITS}; found {self.init!r}")
        return params

    def _set_fitted(
        self,
        gate_factors: list[NDArray],
        gate_bias: NDArray,
        expert_factors: list[list[NDArray]],
        expert_bias: NDArray,
        covariances: NDArray,
        mean: NDArray,
        n_iter: int,
    ) -> None:
        self.gate_factors_ = gate_factors
        self.gate_bias_ = gate_bias
        self.expert_factors_ = expert_factors
        self.expert_bias_ = expert_bias
        self.covariances_ = covariances
        self.input_mean_ = mean
        self.n_iter_ = n_iter
        self.n_experts_ = len(expert_factors)
        self.gate_rank_ = int(gate_factors[0].shape[1])
        self.expert_rank_ = tuple(int(f[0].shape[1]) for f in expert_factors)
        self._gate_weights = algebra.dense_weights(gate_factors)  # (K, P)
        self._expert_weights = np.stack(
            [algebra.dense_weights(f) for f in expert_factors]
        )  # (K, J, P)

    def _file_content(self) -> FileContent:
        tensors = {"gate.bias": self.gate_bias_}
        tensors.update(factor_tensors("gate", self.gate_factors_))
        experts = zip(
            self.expert_bias_, self.expert_factors_, self.covariances_, strict=True
        )
        for k, (bias, factors, cov) in enumerate(experts):
            tensors[f"expert.{k}.bias"] = bias
            tensors.update(factor_tensors(f"expert.{k}", factors))
            tensors[f"expert.{k}.covariance"] = cov
        info = {
            # JSON has no NaN or infinity (the reader rejects them): null.
            "log_likelihood": [
                float(v) if np.isfinite(v) else None for v in self.log_likelihood_
            ],
            "converged": bool(self.converged_),
            "init": self.init_used_,
        }
        meta = {"target_ndim": str(self._y_ndim), "fit_info": json.dumps(info)}
        return FileContent(
            tensors, meta, len(self.gate_bias_), self.covariances_.shape[1]
        )

    def _restore(self, m: ModelFile) -> None:
        self._y_ndim = int(m.metadata.get("target_ndim", "2"))
        info = json.loads(m.metadata.get("fit_info", "{}"))
        self.log_likelihood_ = np.array(
            [np.nan if v is None else v for v in info.get("log_likelihood", [])],
            dtype=float,
        )
        self.converged_ = bool(info.get("converged", False))
        self.init_used_ = str(info.get("init", "file"))
        self.selection_ = []  # what a fit tried is not kept in the file
        k = range(m.n_experts)
        self._set_fitted(
            m.factors("gate"),
            m.tensors["gate.bias"],
            [m.factors(f"expert.{e}") for e in k],
            np.stack([m.tensors[f"expert.{e}.bias"] for e in k]),
            np.stack([m.tensors[f"expert.{e}.covariance"] for e in k]),
            m.input_mean,
            m.n_iter,
        )

    # --------------------------------------------------------------- prediction

    def _centred(self, X: ArrayLike) -> NDArray[np.float64]:
        X2, _ = validation.validate_X(self, X, fit=False)
        with validation.overflow_checked():
            return X2 - self.input_mean_.reshape(-1)

    def _gate(self, xc: NDArray, method: str, log: bool = False) -> NDArray:
        """Gate probabilities (or their logarithms) of centred samples.

        The logits are checked finite; from finite logits, however large, scipy's
        softmax and log_softmax (which subtract the largest logit) give valid
        probabilities.
        """
        with validation.overflow_checked():
            logits = xc @ self._gate_weights.T + self.gate_bias_
        validation.check_finite_result(method, logits)
        return log_softmax(logits, axis=1) if log else softmax(logits, axis=1)

    def _experts(self, xc: NDArray, method: str) -> NDArray:
        """Expert means (n, n_experts, n_outputs) of centred samples, checked finite."""
        with validation.overflow_checked():
            mu = np.einsum("np,kjp->nkj", xc, self._expert_weights) + self.expert_bias_
        return validation.check_finite_result(method, mu)

    def _mean(
        self, X: ArrayLike, method: str
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """Gate, expert means and mixture mean (n, n_outputs), checked finite."""
        xc = self._centred(X)
        gate, mu = self._gate(xc, method), self._experts(xc, method)
        with validation.overflow_checked():
            y = np.einsum("nk,nkj->nj", gate, mu)
        return gate, mu, validation.check_finite_result(method, y)

    def gate_probabilities(self, X: ArrayLike) -> NDArray[np.float64]:
        """Gate probabilities g_k(X), shape (n_samples, n_experts).

        Parameters
        ----------
        X : array_like of shape (n_samples, *input_shape_) or (n_samples, P)
        """
        return self._gate(self._centred(X), "gate_probabilities")

    def predict_experts(self, X: ArrayLike) -> NDArray[np.float64]:
        """Expert means mu_k(X), shape (n_samples, n_experts, n_outputs).

        Parameters
        ----------
        X : array_like of shape (n_samples, *input_shape_) or (n_samples, P)
        """
        return self._experts(self._centred(X), "predict_experts")

    def predict(self, X: ArrayLike) -> NDArray[np.float64]:
        """Mixture mean ``sum_k g_k(X) mu_k(X)``.

        Parameters
        ----------
        X : array_like of shape (n_samples, *input_shape_) or (n_samples, P)

        Returns
        -------
        ndarray of shape (n_samples,) or (n_samples, n_outputs)
        """
        y = self._mean(X, "predict")[2]
        return y[:, 0] if self._y_ndim == 1 else y

    def predict_covariance(self, X: ArrayLike) -> NDArray[np.float64]:
        """Predictive covariance ``sum_k g_k (Sigma_k + mu_k mu_k^T) - y y^T``.

        Computed as the equal ``sum_k g_k (Sigma_k + (mu_k - y)(mu_k - y)^T)``, as
        :class:`tme.Predictor` does: it never loses the covariance to cancellation
        against ``y y^T``, nor overflows where the covariance itself is finite.

        Parameters
        ----------
        X : array_like of shape (n_samples, *input_shape_) or (n_samples, P)

        Returns
        -------
        ndarray of shape (n_samples, n_outputs, n_outputs)
        """
        gate, mu, y = self._mean(X, "predict_covariance")
        with validation.overflow_checked():
            d = mu - y[:, None, :]
            cov = np.einsum("nk,kij->nij", gate, self.covariances_) + np.einsum(
                "nk,nki,nkj->nij", gate, d, d
            )
        return validation.check_finite_result("predict_covariance", cov)

    def log_likelihood(self, X: ArrayLike, y: ArrayLike) -> float:
        """Log-likelihood ``sum_n log p(y_n | X_n)`` (no penalty); 0 for 0 samples.

        Parameters
        ----------
        X : array_like of shape (n_samples, *input_shape_) or (n_samples, P)
        y : array_like of shape (n_samples,) or (n_samples, n_outputs)
        """
        xc = self._centred(X)
        log_gate = self._gate(xc, "log_likelihood", log=True)
        mu = self._experts(xc, "log_likelihood")
        n, _, j = mu.shape
        Y = check_array(
            y, ensure_2d=False, dtype=np.float64, input_name="y", ensure_min_samples=0
        )  # finite, numeric
        if Y.shape not in ((n, j), (n,) if j == 1 else (n, j)):
            raise ValueError(
                f"y must have shape ({n}, {j})"
                + (f" or ({n},)" if j == 1 else "")
                + f" for {n} samples and {j} outputs; found {Y.shape}"
            )
        with validation.overflow_checked():
            log_comp = log_gaussians(
                Y.reshape(n, j), mu.transpose(1, 0, 2), self.covariances_
            )
            per_sample = logsumexp(log_gate + log_comp, axis=1)
        validation.check_finite_result("log_likelihood", per_sample, "`X` and `y`")
        with validation.overflow_checked():
            total = np.sum(per_sample)
        return float(
            validation.check_finite_result("log_likelihood", total, "`X` and `y`")
        )

    def n_parameters(self) -> int:
        """Free parameters counted by :meth:`bic`.

        Each CP tensor of rank R counts ``R * (sum_d I_d - D + 1)`` (scaling
        indeterminacy removed); the gate counts K - 1 tensors and biases (only
        differences between classes are identifiable); each expert counts its
        n_outputs tensors and biases and a symmetric covariance.
        """
        return n_free_parameters(
            tuple(self.input_shape_),
            self.gate_factors_[0].shape[1],
            [f[0].shape[1] for f in self.expert_factors_],
            self.expert_bias_.shape[1],
        )

    def bic(self, X: ArrayLike, y: ArrayLike) -> float:
        """Bayesian information criterion ``-2 log L + n_params log N``; lower is
        better.

        Parameters
        ----------
        X : array_like of shape (n_samples, *input_shape_) or (n_samples, P)
        y : array_like of shape (n_samples,) or (n_samples, n_outputs)
        """
        log_likelihood = self.log_likelihood(X, y)  # validates X and y
        n = np.shape(y)[0]
        validation.check_has_samples("bic", np.shape(X))  # log N is -inf for N = 0
        return -2.0 * log_likelihood + self.n_parameters() * np.log(n)


# ---------------------------------------------------------------------- EM engine
