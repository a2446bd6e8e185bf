"""The five methods of the tactile-myography comparison (RR, ME, GP, TRR, TME):
each fitted on one participant's training samples and timed on its test stream."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from ... import TensorMixtureOfExperts, TensorRidge
from ...datasets.tmg import CYCLE_S, MOVEMENTS, N_REPETITIONS
from ..common import choose_by_cv, fit_gp, recorded_warnings
from .settings import TmgSettings

__all__ = [
    "FittedMethod",
    "MethodRun",
    "ParticipantData",
    "cv_groups",
    "fit_estimator",
    "fit_method",
]


class ParticipantData(NamedTuple):
    """One participant's training samples (with their CV groups) and test frames."""

    X_train: NDArray[np.float64]
    Y_train: NDArray[np.float64]
    labels: NDArray[np.intp]
    groups: NDArray[np.int64]
    X_test: NDArray[np.float64]


class MethodRun(NamedTuple):
    """What :func:`fit_method` measured for one method."""

    hyperparameters: dict[str, Any]
    predictions: NDArray[np.float64]
    test_time_ms: float
    timed_with_predictor: bool
    n_train_used: int
    cv: str
    warnings: tuple[str, ...]
    #: Largest difference between the Rust Predictor and the estimator (TRR, TME).
    predictor_error: float
    train_time: float


def cv_groups(timestamps: NDArray, cv_folds: int) -> NDArray[np.int64]:
    """CV group of each sample: its repetition, or its cycle for > 3 folds.

    Examples
    --------
    >>> cv_groups(np.array([0.0, 19.9, 20.0, 120.0]), 3).tolist()
    [0, 0, 0, 1]
    """
    cycle = np.floor(timestamps / CYCLE_S).astype(np.int64)
    if cv_folds <= N_REPETITIONS:
        return cycle // len(MOVEMENTS)
    return cycle


def _time_own(est: Any, X: NDArray, n_timing: int) -> float:
    """Mean ms of ``est.predict`` on one sample, over the first test samples."""
    rows = X[: max(1, n_timing)]
    clock = time.perf_counter
    t0 = clock()
    for i in range(len(rows)):
        est.predict(rows[i : i + 1])
    return 1000.0 * (clock() - t0) / len(rows)


def _time_predictor(predictor: Any, X: NDArray) -> tuple[float, NDArray]:
    """Mean ms of ``predictor.predict_one`` over the stream, and its predictions."""
    X = np.ascontiguousarray(X, dtype=np.float64)
    buf = np.empty(predictor.prediction_len)
    out = np.empty((len(X), predictor.prediction_len))
    clock = time.perf_counter
    t0 = clock()
    for i in range(len(X)):
        predictor.predict_one(X[i], out=buf)
        out[i] = buf
    return 1000.0 * (clock() - t0) / len(X), out


class FittedMethod(NamedTuple):
    """One method fitted by :func:`fit_estimator`, its hyperparameters chosen."""

    estimator: Any
    hyperparameters: dict[str, Any]
    cv: str
    n_train_used: int
    warnings: tuple[str, ...]
    train_time: float


def fit_estimator(
    method: str, data: ParticipantData, settings: TmgSettings
) -> FittedMethod:
    """Fit one method on ``data``'s training samples, its hyperparameters chosen
    by grouped CV (GP: by the marginal likelihood, on a subset). RR, ME and GP are
    fitted on the flattened frames, TRR and TME on the (8, 40) frames."""
    Xtr, Ytr, labels, groups, _ = data
    n = len(Xtr)
    flat_tr = Xtr.reshape(n, -1)
    k = len(MOVEMENTS)
    seed = settings.seed
    used = n
    unit = "repetition" if settings.cv_folds <= N_REPETITIONS else "cycle"

    def choose(
        make: Callable[..., Any],
        grid: list[dict[str, Any]],
        X: NDArray,
        fit_params: dict[str, Any] | None = None,
    ) -> tuple[Any, dict[str, Any], str]:
        return choose_by_cv(
            make,
            grid,
            X,
            Ytr,
            groups=groups,
            folds=settings.cv_folds,
            group_name=unit,
            fit_params=fit_params,
        )

    with recorded_warnings() as caught:
        t0 = time.perf_counter()
        if method == "GP":
            est, used = fit_gp(flat_tr, Ytr, settings.max_train_gp, settings.seed)
            params: dict[str, Any] = {"kernel": str(est.kernel_)}
            cv = "marginal likelihood"
        elif method == "RR":
            est, params, cv = choose(
                lambda **kw: TensorRidge(rank=1, random_state=seed, **kw),
                [{"alpha": float(a)} for a in settings.rr_alphas],
                flat_tr,
            )
        elif method == "ME":
            est, params, cv = choose(
                lambda **kw: TensorMixtureOfExperts(
                    n_experts=k, init="labels", random_state=seed, **kw
                ),
                [
                    {"gate_alpha": float(a), "expert_alpha": float(a)}
                    for a in settings.me_alphas
                ],
                flat_tr,
                {"init_labels": labels},
            )
        elif method == "TRR":
            est, params, cv = choose(
                lambda **kw: TensorRidge(random_state=seed, **kw),
                [{"rank": int(r)} for r in settings.trr_ranks],
                Xtr,
            )
        else:  # TME
            est, params, cv = choose(
                lambda **kw: TensorMixtureOfExperts(
                    n_experts=k, init="labels", random_state=seed, **kw
                ),
                [
                    {"gate_rank": int(g), "expert_rank": int(e)}
                    for g, e in settings.tme_ranks
                ],
                Xtr,
                {"init_labels": labels},
            )
        train_time = time.perf_counter() - t0
    return FittedMethod(est, params, cv, used, tuple(caught), train_time)


def fit_method(method: str, data: ParticipantData, settings: TmgSettings) -> MethodRun:
    """Fit one method on ``data``, choosing its hyperparameters
    (:func:`fit_estimator`), and time it.

    TRR and TME are timed through the Rust Predictor (``est.to_predictor()``) over
    the whole test stream; RR, ME and GP with their own ``predict`` on one sample
    at a time over the first ``settings.n_timing`` test samples.
    """
    fitted = fit_estimator(method, data, settings)
    est, Xte = fitted.estimator, data.X_test
    flat_te = Xte.reshape(len(Xte), -1)
    if method in ("TRR", "TME"):
        ms, pred = _time_predictor(est.to_predictor(), Xte)
        predictor_error = float(np.abs(pred - est.predict(Xte)).max())
        with_predictor = True
    else:
        pred = est.predict(flat_te)
        ms = _time_own(est, flat_te, settings.n_timing)
        predictor_error = 0.0
        with_predictor = False
    return MethodRun(
        hyperparameters=fitted.hyperparameters,
        predictions=pred,
        test_time_ms=ms,
        timed_with_predictor=with_predictor,
        n_train_used=fitted.n_train_used,
        cv=fitted.cv,
        warnings=fitted.warnings,
        predictor_error=predictor_error,
        train_time=fitted.train_time,
    )
