"""The 2-D shapes experiment: fit ME and TME to data of known gate and expert
weights, and measure how well each recovers them (docs/reproduction.md)."""

from __future__ import annotations

import itertools
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import linear_sum_assignment

from ... import TensorMixtureOfExperts
from ...datasets import make_tme_data, shape_image
from ...parallel import iter_tasks
from ..common import Progress, recorded_warnings, rmse
from .settings import EXPERT_SHAPES, GATE_SHAPE, ShapesSettings

__all__ = [
    "ModelFit",
    "ShapesData",
    "ShapesResult",
    "dense_weights",
    "fit_one",
    "run_shapes",
    "true_weights",
]


@dataclass
class ModelFit:
    """One fitted model of the shapes experiment and its recovery metrics.

    Attributes
    ----------
    protocol : str
        One of ``PROTOCOLS``: ``"true-assignments"``, ``"trr-start"`` or
        ``"data-driven"``.
    model : str
        ``"ME"`` (vector mixture of experts) or ``"TME"``.
    gate_rank, expert_rank : int or None
        CP ranks of the TME; None for ME.
    init_used : str
        ``init_used_`` of the fitted model (the kept start).
    permutation : tuple of int
        ``permutation[t]`` is the fitted expert matched to true expert t.
    rmse_experts : tuple of float
        Expert RMSE per true expert (disk, T).
    rmse_experts_pooled : float
        Expert RMSE pooled over both experts.
    rmse_gate : float
        RMSE of the fitted ``V_1 - V_0`` (matched order) against the true gate.
    gate_cosine : float
        Cosine between the fitted ``V_1 - V_0`` and the true gate.
    rmse_all : float
        RMSE over the pooled pixels of both experts and the gate difference.
    bic : float
        BIC on the training data.
    log_likelihood : float
        Final penalised log-likelihood of EM.
    n_iter : int
        EM iterations of the kept start.
    converged : bool
    fit_time : float
        Seconds spent in ``fit`` (all restarts).
    warnings : tuple of str
        Warning categories raised during ``fit``.
    expert_images : ndarray of shape (2, size, size)
        Fitted dense expert weights in the matched order (disk, T).
    gate_image : ndarray of shape (size, size)
        Fitted ``V_1 - V_0`` in the matched order.
    """

    protocol: str
    model: str
    gate_rank: int | None
    expert_rank: int | None
    init_used: str
    permutation: tuple[int, ...]
    rmse_experts: tuple[float, ...]
    rmse_experts_pooled: float
    rmse_gate: float
    gate_cosine: float
    rmse_all: float
    bic: float
    log_likelihood: float
    n_iter: int
    converged: bool
    fit_time: float
    warnings: tuple[str, ...]
    expert_images: NDArray[np.float64] = field(repr=False)
    gate_image: NDArray[np.float64] = field(repr=False)

    @property
    def label(self) -> str:
        """Short name: ``"ME"`` or ``"TME (r_g, r_e)"``."""
        if self.model == "ME":
            return "ME"
        return f"TME ({self.gate_rank}, {self.expert_rank})"


@dataclass
class ShapesResult:
    """Settings, truth and fitted models of one :func:`run_shapes` call.

    Attributes
    ----------
    settings : ShapesSettings
    true_gate : ndarray of shape (size, size)
        The cross (the true ``V_1 - V_0``).
    true_experts : ndarray of shape (2, size, size)
        Disk and T-shape.
    fits : list of ModelFit
        One per (protocol, model), protocols in the given order, ME first.
    data_time, total_time : float
        Seconds spent drawing the data, and in the whole run.
    """

    settings: ShapesSettings
    true_gate: NDArray[np.float64] = field(repr=False)
    true_experts: NDArray[np.float64] = field(repr=False)
    fits: list[ModelFit] = field(default_factory=list)
    data_time: float = 0.0
    total_time: float = 0.0

    def get(
        self,
        protocol: str,
        model: str = "TME",
        gate_rank: int | None = None,
        expert_rank: int | None = None,
    ) -> ModelFit:
        """The fit of a protocol and model (ranks for TME).

        Raises
        ------
        KeyError
            When no such fit was run.
        """
        for f in self.fits:
            if (f.protocol, f.model) == (protocol, model) and (
                model == "ME"
                or (f.gate_rank, f.expert_rank) == (gate_rank, expert_rank)
            ):
                return f
        raise KeyError((protocol, model, gate_rank, expert_rank))


class ShapesData(NamedTuple):
    """The training data of one run and the weights they were drawn from."""

    X: NDArray[np.float64]
    y: NDArray[np.float64]
    labels: NDArray[np.intp]
    true_gate: NDArray[np.float64]
    true_experts: NDArray[np.float64]


def dense_weights(factors: Sequence[NDArray]) -> NDArray[np.float64]:
    """Dense weights (G, I_1, ..., I_D) from CP factors [(G, R, I_d), ...].

    Examples
    --------
    >>> a, b = np.ones((1, 1, 2)), np.arange(3.0).reshape(1, 1, 3)
    >>> dense_weights([a, b]).tolist()
    [[[0.0, 1.0, 2.0], [0.0, 1.0, 2.0]]]
    """
    out = np.asarray(factors[0])
    for f in factors[1:]:
        g, r = f.shape[:2]
        out = out[..., None] * f.reshape(g, r, *([1] * (out.ndim - 2)), f.shape[2])
    return out.sum(axis=1)


def _cosine(a: NDArray, b: NDArray) -> float:
    na, nb = float(np.linalg.norm(a)), float(np.linalg.norm(b))
    return float(np.sum(a * b) / (na * nb)) if na > 0 and nb > 0 else 0.0


def true_weights(size: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The true gate (the cross) and experts (disk, T-shape) on ``size x size``."""
    gate = shape_image(GATE_SHAPE, size)
    experts = np.stack([shape_image(s, size) for s in EXPERT_SHAPES])
    return gate, experts


def _match(
    model: TensorMixtureOfExperts,
    X: NDArray,
    labels: NDArray,
    experts_hat: NDArray,
    experts_true: NDArray,
    matching: str,
) -> NDArray[np.intp]:
    """perm[t] = fitted expert matched to true expert t."""
    k = experts_true.shape[0]
    if matching == "gate-mass":
        gate = model.gate_probabilities(X)
        mass = np.stack([gate[labels == t].sum(axis=0) for t in range(k)])
        _, perm = linear_sum_assignment(-mass)
        return np.asarray(perm, dtype=np.intp)
    best = min(
        itertools.permutations(range(k)),
        key=lambda p: rmse(experts_hat[list(p)], experts_true),
    )
    return np.asarray(best, dtype=np.intp)


#: ``init`` of each protocol but the data-driven one (``settings.data_driven_init``).
_INIT_OF = {"true-assignments": "labels", "trr-start": "trr"}


def fit_one(
    data: ShapesData,
    model: str,
    ranks: tuple[int, int] | None,
    protocol: str,
    settings: ShapesSettings,
) -> ModelFit:
    """Fit one ME (``ranks`` None) or TME and measure its recovery of the weights."""
    X, y, labels, true_gate, true_experts = data
    gate_rank, expert_rank = (None, None) if ranks is None else ranks
    n = X.shape[0]
    shape = true_gate.shape
    Xfit = X.reshape(n, -1) if model == "ME" else X
    true_start = protocol == "true-assignments"
    est = TensorMixtureOfExperts(
        n_experts=true_experts.shape[0],
        gate_rank=1 if gate_rank is None else gate_rank,
        expert_rank=1 if expert_rank is None else expert_rank,
        gate_alpha=settings.alpha,
        expert_alpha=settings.alpha,
        input_shape=None,
        max_iter=settings.max_iter,
        init=_INIT_OF.get(protocol, settings.data_driven_init),
        n_init=settings.n_init,
        random_state=settings.seed,
    )
    with recorded_warnings() as caught:
        t0 = time.perf_counter()
        est.fit(Xfit, y, init_labels=labels if true_start else None)
        fit_time = time.perf_counter() - t0
        bic = float(est.bic(Xfit, y))
    experts_hat = np.stack([dense_weights(f)[0] for f in est.expert_factors_])
    experts_hat = experts_hat.reshape(-1, *shape)
    perm = _match(est, Xfit, labels, experts_hat, true_experts, settings.matching)
    experts_hat = experts_hat[perm]
    gate_hat = dense_weights(est.gate_factors_).reshape(-1, *shape)[perm]
    gate_diff = gate_hat[1] - gate_hat[0]
    pooled_hat = np.concatenate([experts_hat.ravel(), gate_diff.ravel()])
    pooled_true = np.concatenate([true_experts.ravel(), true_gate.ravel()])
    return ModelFit(
        protocol=protocol,
        model=model,
        gate_rank=gate_rank,
        expert_rank=expert_rank,
        init_used=str(est.init_used_),
        permutation=tuple(int(p) for p in perm),
        rmse_experts=tuple(
            rmse(experts_hat[t], true_experts[t]) for t in range(len(true_experts))
        ),
        rmse_experts_pooled=rmse(experts_hat, true_experts),
        rmse_gate=rmse(gate_diff, true_gate),
        gate_cosine=_cosine(gate_diff, true_gate),
        rmse_all=rmse(pooled_hat, pooled_true),
        bic=bic,
        log_likelihood=float(est.log_likelihood_[-1]),
        n_iter=int(est.n_iter_),
        converged=bool(est.converged_),
        fit_time=fit_time,
        warnings=tuple(caught),
        expert_images=experts_hat,
        gate_image=gate_diff,
    )


def run_shapes(
    settings: ShapesSettings | None = None,
    progress: Progress | None = None,
    n_jobs: int | None = None,
) -> ShapesResult:
    """Run the 2-D shapes experiment: ME and TME at every rank pair and protocol.

    Parameters
    ----------
    settings : ShapesSettings, optional
        Default: ``ShapesSettings()``, the paper's setting.
    progress : callable, optional
        Called with a one-line message after each fit.
    n_jobs : int or None, default=None
        Fits run at once, through joblib (:mod:`tme.parallel`; None: one, unless
        a ``joblib.parallel_config`` context says otherwise). Every fit is
        seeded by the settings, so the results do not depend on it.

    Returns
    -------
    ShapesResult
        Settings, truth, and one :class:`ModelFit` per (protocol, model).

    Examples
    --------
    >>> from tme.experiments.shapes import ShapesSettings, run_shapes
    >>> res = run_shapes(ShapesSettings(size=16, n_per_expert=40, ranks=(1,),
    ...                                 protocols=("true-assignments",), max_iter=5))
    >>> [f.label for f in res.fits]
    ['ME', 'TME (1, 1)']
    """
    t_start = time.perf_counter()
    settings = ShapesSettings() if settings is None else settings
    true_gate, true_experts = true_weights(settings.size)
    t0 = time.perf_counter()
    X, y, labels = make_tme_data(
        true_gate,
        true_experts,
        settings.n_per_expert,
        settings.noise,
        random_state=settings.seed,
    )
    data_time = time.perf_counter() - t0
    data = ShapesData(X, y, labels, true_gate, true_experts)
    result = ShapesResult(settings, true_gate, true_experts, data_time=data_time)
    jobs: list[tuple[str, tuple[int, int] | None]] = []
    if settings.include_me:
        jobs.append(("ME", None))
    jobs += [("TME", pair) for pair in settings.rank_pairs_fitted]
    tasks = [
        (data, model, ranks, protocol, settings)
        for protocol in settings.protocols
        for model, ranks in jobs
    ]
    for task, fit in zip(tasks, iter_tasks(fit_one, tasks, n_jobs), strict=True):
        result.fits.append(fit)
        if progress is not None:
            progress(
                f"{task[3]} / {fit.label}: expert RMSE "
                f"{fit.rmse_experts_pooled:.4f}, gate RMSE {fit.rmse_gate:.4f}, "
                f"{fit.fit_time:.2f} s"
            )
    result.total_time = time.perf_counter() - t_start
    return result
