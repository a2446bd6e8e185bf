"""The five regressors (RR, ME, GP, TRR, TME) on a recorded HD-EMG contraction:
openhdemg's test recording, force from 64 channels (docs/reproduction.md, "Real
recordings"). One subject and one contraction: a smoke test of the tooling on
recorded signals, not evidence about the methods."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..datasets.hdemg import (
    HdEmgRecording,
    fetch_openhdemg,
    load_otb_mat,
    rms_windows,
)
from .common import (
    choose_by_cv,
    fit_gp,
    markdown_table,
    recorded_warnings,
    rmse,
    write_rows_csv,
    write_tables,
)

__all__ = [
    "METHODS",
    "HdemgResult",
    "HdemgSettings",
    "reproduce",
    "run_hdemg",
    "split_halves",
    "split_recording",
]

METHODS = ("RR", "ME", "GP", "TRR", "TME")


@dataclass(frozen=True)
class HdemgSettings:
    """The protocol of docs/reproduction.md ("Real recordings"), as parameters.

    Attributes
    ----------
    seed : int
        ``random_state`` of every estimator.
    cv_blocks : int
        Contiguous time blocks of the training windows, one CV fold each.
    rr_alphas, me_alphas : tuple of float
    trr_ranks : tuple of int
    tme_ranks : tuple of (int, int)
        (gate rank, expert rank) candidates.
    n_experts : int
        Of ME and TME.
    cache_dir : str, optional
        Where the recording is kept (:func:`tme.datasets.hdemg.fetch_openhdemg`).
    recording : str, optional
        An OTBiolab+ ``.mat`` export to use instead of openhdemg's (the same
        columns: EMG in ``[uV]`` and ``acquired data[ %(MVC)]``).
    """

    seed: int = 0
    cv_blocks: int = 4
    rr_alphas: tuple[float, ...] = (1e-3, 1e-2, 0.1, 1.0, 10.0, 100.0)
    me_alphas: tuple[float, ...] = (0.01, 0.1, 1.0)
    trr_ranks: tuple[int, ...] = (1, 2, 3)
    tme_ranks: tuple[tuple[int, int], ...] = ((1, 1), (1, 2), (2, 1), (2, 2))
    n_experts: int = 2
    cache_dir: str | None = None
    recording: str | None = None


@dataclass
class HdemgResult:
    """What :func:`run_hdemg` measured: per method, the test RMSE and R^2 (force
    as a fraction of MVC), the chosen hyperparameters, the fit time and the test
    predictions; and the split's sizes."""

    settings: HdemgSettings
    source: str
    n_train: int
    n_test: int
    input_shape: tuple[int, ...]
    y_test: NDArray[np.float64]
    rows: list[dict[str, Any]] = field(default_factory=list)
    predictions: dict[str, NDArray[np.float64]] = field(default_factory=dict)


def split_halves(
    X: NDArray, y: NDArray, end_s: NDArray, start_s: NDArray
) -> tuple[NDArray, NDArray, NDArray, NDArray]:
    """Training: the windows that end in the first half; test: those that start in
    the second; a window across the middle is in neither."""
    middle = 0.5 * (start_s.min() + end_s.max())
    train, test = end_s < middle, start_s >= middle
    return X[train], y[train], X[test], y[test]


def split_recording(
    recording: HdEmgRecording,
) -> tuple[NDArray, NDArray, NDArray, NDArray]:
    """The protocol's windows (:func:`tme.datasets.hdemg.rms_windows` with its
    defaults) split into halves (:func:`split_halves`): X_train, y_train, X_test,
    y_test."""
    X, y, start_s, end_s = rms_windows(recording)
    return split_halves(X, y, end_s, start_s)


def _candidates(method: str, s: HdemgSettings) -> tuple[Any, list[dict[str, Any]]]:
    """The estimator maker and the CV grid of one method (not GP)."""
    from .. import TensorMixtureOfExperts, TensorRidge

    def ridge(**kw: Any) -> Any:
        return TensorRidge(random_state=s.seed, **kw)

    def mixture(**kw: Any) -> Any:
        return TensorMixtureOfExperts(n_experts=s.n_experts, random_state=s.seed, **kw)

    if method == "RR":
        return (lambda **kw: ridge(rank=1, **kw)), [{"alpha": a} for a in s.rr_alphas]
    if method == "ME":
        return mixture, [{"gate_alpha": a, "expert_alpha": a} for a in s.me_alphas]
    if method == "TRR":
        return ridge, [{"rank": r} for r in s.trr_ranks]
    return mixture, [{"gate_rank": g, "expert_rank": e} for g, e in s.tme_ranks]


def _fit(method: str, Xtr: NDArray, ytr: NDArray, s: HdemgSettings) -> tuple:
    """The fitted method, its chosen parameters, how, and whether it takes the
    inputs flattened (RR, ME, GP) or as matrices (TRR, TME)."""
    n = len(Xtr)
    flat = method in ("RR", "ME", "GP")
    X = Xtr.reshape(n, -1) if flat else Xtr
    if method == "GP":
        gp, _ = fit_gp(X, ytr, None, s.seed)
        return gp, {"kernel": str(gp.kernel_)}, "marginal likelihood", flat
    make, grid = _candidates(method, s)
    blocks = np.minimum(np.arange(n) * s.cv_blocks // n, s.cv_blocks - 1)
    est, params, cv = choose_by_cv(
        make, grid, X, ytr, groups=blocks, folds=s.cv_blocks, group_name="block"
    )
    return est, params, cv, flat


def run_hdemg(settings: HdemgSettings | None = None) -> HdemgResult:
    """Fetch the recording, preprocess it, fit the five methods, score them.

    Parameters
    ----------
    settings : HdemgSettings, optional

    Returns
    -------
    HdemgResult
    """
    s = HdemgSettings() if settings is None else settings
    source = s.recording if s.recording is not None else fetch_openhdemg(s.cache_dir)
    recording = load_otb_mat(source)
    Xtr, ytr, Xte, yte = split_recording(recording)
    scale = float(Xtr.mean())  # one number: the tensor structure is kept
    Xtr, Xte = Xtr / scale, Xte / scale
    result = HdemgResult(s, str(source), len(Xtr), len(Xte), tuple(Xtr.shape[1:]), yte)
    for method in METHODS:
        with recorded_warnings() as caught:
            t0 = time.perf_counter()
            est, params, cv, flat = _fit(method, Xtr, ytr, s)
            seconds = time.perf_counter() - t0
        pred = np.ravel(est.predict(Xte.reshape(len(Xte), -1) if flat else Xte))
        err = rmse(pred, yte)
        r2 = 1.0 - float(np.sum((pred - yte) ** 2) / np.sum((yte - yte.mean()) ** 2))
        result.predictions[method] = pred
        result.rows.append(
            {
                "method": method,
                "test_rmse": err,
                "r2": r2,
                "hyperparameters": params,
                "chosen_by": cv,
                "fit_s": seconds,
                "warnings": ", ".join(caught) or "none",
            }
        )
    return result


def reproduce(
    settings: HdemgSettings | None = None,
    out: str | Path | None = None,
) -> HdemgResult:
    """What ``tme reproduce hdemg`` does: run, print the table, write ``hdemg.csv``.

    Parameters
    ----------
    settings : HdemgSettings, optional
    out : path, optional
        Folder for ``hdemg.csv`` (created when the run is done).

    Returns
    -------
    HdemgResult
    """
    result = run_hdemg(settings)
    rows = [
        [
            r["method"],
            f"{r['test_rmse']:.4f}",
            f"{r['r2']:.3f}",
            ", ".join(f"{k}={v}" for k, v in r["hyperparameters"].items()),
            r["chosen_by"],
            f"{r['fit_s']:.1f}",
            r["warnings"],
        ]
        for r in result.rows
    ]
    header = ["method", "test RMSE", "R^2", "chosen", "by", "fit s", "warnings"]
    write_tables(
        print,
        f"{result.source}: {result.n_train} training and {result.n_test} test "
        f"windows of {result.input_shape[0]} x {result.input_shape[1]} RMS values "
        "(time x channel); force as a fraction of MVC. One subject and one "
        "contraction: a smoke test, not evidence about the methods.",
        [("", markdown_table(header, rows))],
    )
    if out is not None:
        folder = Path(out)
        folder.mkdir(parents=True, exist_ok=True)
        columns = list(result.rows[0])
        csv_rows = [
            {**r, "hyperparameters": str(r["hyperparameters"])} for r in result.rows
        ]
        print("wrote", write_rows_csv(csv_rows, columns, folder / "hdemg.csv"))
    return result
