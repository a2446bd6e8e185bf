"""The tactile-myography comparison of the TME paper (Tables I and II, Figure 6).

Jaquier, Haschke and Calinon (arXiv 1902.11104) decode six hand and wrist movements
from a 320-taxel tactile bracelet (an 8 x 40 torus around the forearm). Models are
fitted per participant on the samples of zero and full activation and tested on the
transitions between them. The real recordings cannot be downloaded here, so this
module runs the comparison on the virtual participants of
:mod:`tme.datasets.tmg`; the numbers are therefore **not** the paper's. Earlier
results on the real data (Technologies 2017): ridge regression 0.41 +- 0.23, GP (RBF)
0.31 +- 0.05; the TME paper reports TME slightly better than GP, both better than TRR,
TRR better than RR and ME.

Methods (all on the preprocessed, centred frames of
:func:`tme.datasets.tmg.train_test_split`)
-------------------------------------------------------------------------------------
The frames are further divided by one scalar, the standard deviation of the
participant's training frames (counts are ~300 around their mean), so that the
penalty grids mean the same for every participant; a common scale changes nothing
but the meaning of ``alpha``.

``RR``
    :class:`tme.TensorRidge` on flattened frames (320 features; order 1, so rank 1 is
    a full weight vector, i.e. vector ridge regression); ``alpha`` by CV over
    ``rr_alphas``.
``ME``
    :class:`tme.TensorMixtureOfExperts` on flattened frames, 6 experts, EM started
    from the movement labels (``init_labels``); ``gate_alpha = expert_alpha`` by CV
    over ``me_alphas``.
``GP``
    :class:`sklearn.gaussian_process.GaussianProcessRegressor`, kernel
    ``C * RBF + White`` with hyperparameters optimised by the marginal likelihood
    (no CV), on flattened frames. Exact GP regression is cubic in the sample size,
    so it is trained on ``max_train_gp`` training samples taken evenly in time.
``TRR``
    :class:`tme.TensorRidge` on (8, 40) frames; the CP rank by CV over ``trr_ranks``.
``TME``
    :class:`tme.TensorMixtureOfExperts` on (8, 40) frames, one expert per movement,
    EM started from the movement labels; (gate rank, expert rank) by CV over
    ``tme_ranks``.

Cross-validation
----------------
The samples are a time series (neighbours are strongly correlated after the 1 Hz
low-pass), so shuffled K-fold would leak. :class:`sklearn.model_selection.GroupKFold`
is used with one group per **repetition** of the 6-movement sequence (3 groups, so
every fold holds every movement) when ``cv_folds <= 3``, and one group per stimulus
cycle otherwise. The score is the negative RMSE; the best candidate is refitted on
all training samples. A grid of a single candidate is fitted directly, without CV.

Measurements
------------
Test RMSE over all outputs and samples; the chosen hyperparameters; the training
time (s, CV and refit included); the test time per sample (ms). For TRR and TME the
fitted model is converted to the Rust :class:`tme.Predictor`
(``est.to_predictor()``) and timed with ``predict_one`` over the whole test stream;
for RR, ME and GP the estimator's own ``predict`` is called on one sample at a time
over the first ``n_timing`` test samples. Warnings of the fits are recorded, not
raised.

Command line::

    python -m tme.experiments.tmg [--quick] [--participants N] [--seed S] [--out DIR]
"""

from __future__ import annotations

import argparse
import csv
import json
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..datasets.tmg import (
    CYCLE_S,
    MOVEMENTS,
    N_REPETITIONS,
    OFFLINE_PROTOCOL,
    Recording,
    TMGParameters,
    lowpass,
    participant_activation,
    simulate_participant,
    train_test_split,
)
from ..mixture import TensorMixtureOfExperts
from ..ridge import TensorRidge
from ._report import markdown_table, progress_lines, pyplot, write_rows_csv

__all__ = [
    "CSV_COLUMNS",
    "METHODS",
    "MethodFit",
    "TmgResult",
    "describe",
    "main",
    "plot_predictions",
    "read_csv",
    "run_tmg",
    "table_rmse",
    "table_rows",
    "table_times",
    "write_csv",
]

#: Methods of the comparison, in table order.
METHODS = ("RR", "ME", "GP", "TRR", "TME")
#: Columns of :func:`table_rows`, :func:`write_csv` and :func:`read_csv`.
CSV_COLUMNS = (
    "participant",
    "method",
    "rmse",
    "hyperparameters",
    "train_time_s",
    "test_time_ms",
    "timed_with_predictor",
    "n_train",
    "n_train_used",
    "cv",
    "warnings",
)

Progress = Callable[[str], None]


# --------------------------------------------------------------------- results


@dataclass
class MethodFit:
    """One method fitted for one participant.

    Attributes
    ----------
    participant : int
    method : str
        One of :data:`METHODS`.
    rmse : float
        Test RMSE over all outputs and test samples.
    hyperparameters : dict
        The chosen hyperparameters (``alpha``, ``rank``, ``gate_rank`` and
        ``expert_rank``; for GP the optimised ``kernel`` as a string).
    train_time : float
        Seconds of training, CV and refit included.
    test_time_ms : float
        Mean milliseconds per one-sample prediction.
    timed_with_predictor : bool
        True when the test time was measured with the Rust ``Predictor``.
    n_train : int
        Training samples of the participant.
    n_train_used : int
        Training samples the method was fitted on (fewer for GP).
    cv : str
        How the hyperparameters were chosen.
    warnings : tuple of str
        Warning categories raised while fitting.
    """

    participant: int
    method: str
    rmse: float
    hyperparameters: dict[str, Any]
    train_time: float
    test_time_ms: float
    timed_with_predictor: bool
    n_train: int
    n_train_used: int
    cv: str
    warnings: tuple[str, ...] = ()


@dataclass
class TmgResult:
    """Settings, fits and the predictions of the first participant of a run.

    Attributes
    ----------
    n_participants, methods, rate_hz, cv_folds, rr_alphas, me_alphas, trr_ranks,
    tme_ranks, max_train, max_train_gp, n_timing, random_state, parameters
        The arguments of :func:`run_tmg` (``parameters`` as used, never None).
    fits : list of MethodFit
        One per (participant, method), participants in order.
    first_participant : dict
        ``"Y_test"`` (n_test, 6), ``"predictions"`` (method -> (n_test, 6)) and
        ``"rate_hz"`` of participant 0, for :func:`plot_predictions`.
    activation_rmse : list of float
        Per participant: RMSE, on the test samples, between the stimulus and the
        participant's own activation low-passed like the frames
        (:func:`activation_rmse`): what a method that recovered the activation
        exactly would score.
    participant_times : list of float
        Seconds per participant (simulation, split, every method).
    total_time : float
    """

    n_participants: int
    methods: tuple[str, ...]
    rate_hz: float
    cv_folds: int
    rr_alphas: tuple[float, ...]
    me_alphas: tuple[float, ...]
    trr_ranks: tuple[int, ...]
    tme_ranks: tuple[tuple[int, int], ...]
    max_train: int | None
    max_train_gp: int
    n_timing: int
    random_state: int | None
    parameters: TMGParameters = field(default_factory=TMGParameters)
    fits: list[MethodFit] = field(default_factory=list)
    first_participant: dict[str, Any] = field(default_factory=dict, repr=False)
    activation_rmse: list[float] = field(default_factory=list)
    participant_times: list[float] = field(default_factory=list)
    total_time: float = 0.0

    def rmse(self, method: str) -> NDArray[np.float64]:
        """Test RMSE of a method, one per participant (in participant order)."""
        return np.array([f.rmse for f in self.fits if f.method == method])

    def wins(self) -> dict[str, int]:
        """Participants on which each method has the lowest test RMSE."""
        counts = dict.fromkeys(self.methods, 0)
        for p in sorted({f.participant for f in self.fits}):
            fits = [f for f in self.fits if f.participant == p]
            counts[min(fits, key=lambda f: f.rmse).method] += 1
        return counts


# --------------------------------------------------------------------- helpers


def _rmse(a: NDArray, b: NDArray) -> float:
    return float(np.sqrt(np.mean((np.asarray(a) - np.asarray(b)) ** 2)))


def _even(n: int, m: int | None) -> NDArray[np.intp]:
    """Indices of ``min(n, m)`` samples spread evenly over ``range(n)``."""
    if m is None or m >= n:
        return np.arange(n)
    return np.unique(np.linspace(0, n - 1, m).round().astype(np.intp))


def _groups(timestamps: NDArray, cv_folds: int) -> NDArray[np.int64]:
    """CV group of each sample: its repetition, or its cycle for > 3 folds."""
    cycle = np.floor(timestamps / CYCLE_S).astype(np.int64)
    if cv_folds <= N_REPETITIONS:
        return cycle // len(MOVEMENTS)
    return cycle


def _choose(
    make: Callable[..., Any],
    grid: Sequence[dict[str, Any]],
    X: NDArray,
    Y: NDArray,
    groups: NDArray,
    cv_folds: int,
    fit_params: dict[str, Any],
) -> tuple[Any, dict[str, Any], str]:
    """Best of ``grid`` by grouped K-fold CV (neg. RMSE), refitted on all data."""
    if len(grid) == 1:
        est = make(**grid[0]).fit(X, Y, **fit_params)
        return est, dict(grid[0]), "single candidate (no CV)"
    from sklearn.model_selection import GridSearchCV, GroupKFold

    search = GridSearchCV(
        make(),
        [{k: [v] for k, v in g.items()} for g in grid],
        scoring="neg_root_mean_squared_error",
        cv=GroupKFold(n_splits=cv_folds),
        refit=True,
        error_score="raise",
    )
    search.fit(X, Y, groups=groups, **fit_params)
    unit = "repetition" if cv_folds <= N_REPETITIONS else "cycle"
    return (
        search.best_estimator_,
        dict(search.best_params_),
        f"GroupKFold({cv_folds}) by {unit}, {len(grid)} candidates",
    )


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


def _check_methods(methods: Sequence[str]) -> tuple[str, ...]:
    methods = tuple(methods)
    unknown = [m for m in methods if m not in METHODS]
    if unknown or not methods or len(set(methods)) != len(methods):
        raise ValueError(
            f"methods must be distinct names from {METHODS}; found {methods!r}"
        )
    return methods


def _fit_method(
    method: str,
    Xtr: NDArray,
    Ytr: NDArray,
    labels: NDArray,
    groups: NDArray,
    Xte: NDArray,
    *,
    result: TmgResult,
    seed: int | None,
) -> dict[str, Any]:
    """Fit one method: params, test predictions, ms per sample and details."""
    n = len(Xtr)
    flat_tr, flat_te = Xtr.reshape(n, -1), Xte.reshape(len(Xte), -1)
    k = len(MOVEMENTS)
    used = n
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        t0 = time.perf_counter()
        if method == "GP":
            from sklearn.gaussian_process import GaussianProcessRegressor
            from sklearn.gaussian_process.kernels import RBF, WhiteKernel
            from sklearn.gaussian_process.kernels import ConstantKernel as C

            rows = _even(n, result.max_train_gp)
            used = len(rows)
            p = flat_tr.shape[1]
            kernel = C(1.0, (1e-3, 1e3)) * RBF(
                np.sqrt(p), (1e-2 * np.sqrt(p), 1e2 * np.sqrt(p))
            ) + WhiteKernel(1e-2, (1e-6, 1e1))
            est: Any = GaussianProcessRegressor(
                kernel=kernel, normalize_y=True, random_state=seed
            ).fit(flat_tr[rows], Ytr[rows])
            params: dict[str, Any] = {"kernel": str(est.kernel_)}
            cv = "marginal likelihood"
        elif method == "RR":
            est, params, cv = _choose(
                lambda **kw: TensorRidge(rank=1, random_state=seed, **kw),
                [{"alpha": float(a)} for a in result.rr_alphas],
                flat_tr,
                Ytr,
                groups,
                result.cv_folds,
                {},
            )
        elif method == "ME":
            est, params, cv = _choose(
                lambda **kw: TensorMixtureOfExperts(
                    n_experts=k, init="labels", random_state=seed, **kw
                ),
                [
                    {"gate_alpha": float(a), "expert_alpha": float(a)}
                    for a in result.me_alphas
                ],
                flat_tr,
                Ytr,
                groups,
                result.cv_folds,
                {"init_labels": labels},
            )
        elif method == "TRR":
            est, params, cv = _choose(
                lambda **kw: TensorRidge(random_state=seed, **kw),
                [{"rank": int(r)} for r in result.trr_ranks],
                Xtr,
                Ytr,
                groups,
                result.cv_folds,
                {},
            )
        else:  # TME
            est, params, cv = _choose(
                lambda **kw: TensorMixtureOfExperts(
                    n_experts=k, init="labels", random_state=seed, **kw
                ),
                [
                    {"gate_rank": int(g), "expert_rank": int(e)}
                    for g, e in result.tme_ranks
                ],
                Xtr,
                Ytr,
                groups,
                result.cv_folds,
                {"init_labels": labels},
            )
        train_time = time.perf_counter() - t0
    caught = tuple(sorted({w.category.__name__ for w in record}))
    if method in ("TRR", "TME"):
        ms, pred = _time_predictor(est.to_predictor(), Xte)
        parity = float(np.abs(pred - est.predict(Xte)).max())
        with_predictor = True
    else:
        Xin = flat_te
        pred = est.predict(Xin)
        ms = _time_own(est, Xin, result.n_timing)
        parity = 0.0
        with_predictor = False
    return {
        "params": params,
        "pred": pred,
        "ms": ms,
        "with_predictor": with_predictor,
        "used": used,
        "cv": cv,
        "warnings": caught,
        "parity": parity,
        "train_time": train_time,
    }


# ------------------------------------------------------------------------- run


def activation_rmse(
    recording: Recording, parameters: TMGParameters | None = None
) -> float:
    """RMSE on the test samples (transitions) between the stimulus and the
    participant's own activation, low-passed like the frames.

    The participant follows the stimulus with a lag and a first-order response
    (:func:`tme.datasets.tmg.participant_activation`), and the 1 Hz low-pass of the
    pipeline delays the frames further. A method that recovered the low-passed
    activation exactly from the frames would score this RMSE against the stimulus.

    Parameters
    ----------
    recording : Recording
        A simulated recording of the offline protocol.
    parameters : TMGParameters, optional
        The simulator parameters it was made with.

    Returns
    -------
    float

    Examples
    --------
    >>> from tme.datasets.tmg import simulate_participant
    >>> from tme.experiments.tmg import activation_rmse
    >>> rec = simulate_participant(0, rate_hz=20.0, random_state=0)
    >>> round(activation_rmse(rec), 3)
    0.065
    """
    act = participant_activation(
        OFFLINE_PROTOCOL, recording.timestamps, recording.rate_hz, parameters
    )
    test = recording.phase == "transition"
    filtered = lowpass(act, recording.rate_hz)
    return _rmse(filtered[test], recording.stimulus[test])


def run_tmg(
    n_participants: int = 9,
    methods: Sequence[str] = METHODS,
    rate_hz: float = 20.0,
    cv_folds: int = 3,
    trr_ranks: Sequence[int] = (1, 2, 3),
    tme_ranks: Sequence[tuple[int, int]] = ((1, 1), (2, 2)),
    max_train: int | None = None,
    random_state: int | None = 0,
    progress: Progress | None = None,
    *,
    rr_alphas: Sequence[float] = (1e-2, 1e-1, 1.0, 10.0, 100.0),
    me_alphas: Sequence[float] = (1e-2, 1.0),
    max_train_gp: int = 600,
    n_timing: int = 200,
    parameters: TMGParameters | None = None,
) -> TmgResult:
    """Fit every method for every virtual participant and test on the transitions.

    Parameters
    ----------
    n_participants : int, default=9
        Virtual participants 0 .. n - 1 of :func:`simulate_participant`.
    methods : sequence of str, default=METHODS
        Any of ``"RR"``, ``"ME"``, ``"GP"``, ``"TRR"``, ``"TME"``.
    rate_hz : float, default=20.0
        Sampling rate of the simulated recordings.
    cv_folds : int, default=3
        Folds of the grouped CV (by repetition up to 3, by cycle above).
    trr_ranks : sequence of int, default=(1, 2, 3)
        CP ranks tried for TRR.
    tme_ranks : sequence of (int, int), default=((1, 1), (2, 2))
        (gate rank, expert rank) pairs tried for TME.
    max_train : int, optional
        Use at most this many training samples (evenly in time) for every method.
    random_state : int or None, default=0
        Seed of the simulation and of the estimators.
    progress : callable, optional
        Called with a message after each fit.
    rr_alphas : sequence of float, default=(1e-2, 1e-1, 1, 10, 100)
        Penalties tried for RR.
    me_alphas : sequence of float, default=(1e-2, 1)
        Penalties (gate and experts) tried for ME.
    max_train_gp : int, default=600
        Training samples of the GP (evenly in time).
    n_timing : int, default=200
        Test samples of the one-sample timing loop of RR, ME and GP.
    parameters : TMGParameters, optional
        Simulator parameters (default: ``TMGParameters()``), e.g. to see how the
        comparison changes on harder data.

    Returns
    -------
    TmgResult

    Raises
    ------
    ValueError
        For an unknown method, an empty grid or a non-positive count.
    """
    t_start = time.perf_counter()
    methods = _check_methods(methods)
    for name, value in (
        ("n_participants", n_participants),
        ("cv_folds", cv_folds),
        ("max_train_gp", max_train_gp),
        ("n_timing", n_timing),
    ):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
            raise ValueError(f"{name} must be an integer; found {value!r}")
        if value < (2 if name == "cv_folds" else 1):
            raise ValueError(f"{name} is too small; found {value!r}")
    grids = {
        "RR": tuple(float(a) for a in rr_alphas),
        "ME": tuple(float(a) for a in me_alphas),
        "TRR": tuple(int(r) for r in trr_ranks),
        "TME": tuple((int(g), int(e)) for g, e in tme_ranks),
    }
    for name, grid in grids.items():
        if name in methods and not grid:
            raise ValueError(f"the candidate grid of {name} is empty")
    result = TmgResult(
        n_participants=int(n_participants),
        methods=methods,
        rate_hz=float(rate_hz),
        cv_folds=int(cv_folds),
        rr_alphas=grids["RR"],  # type: ignore[arg-type]
        me_alphas=grids["ME"],  # type: ignore[arg-type]
        trr_ranks=grids["TRR"],  # type: ignore[arg-type]
        tme_ranks=grids["TME"],  # type: ignore[arg-type]
        max_train=max_train,
        max_train_gp=int(max_train_gp),
        n_timing=int(n_timing),
        random_state=random_state,
        parameters=TMGParameters() if parameters is None else parameters,
    )
    for p in range(result.n_participants):
        t_part = time.perf_counter()
        rec = simulate_participant(
            p,
            rate_hz=rate_hz,
            random_state=random_state,
            parameters=result.parameters,
        )
        Xtr, Ytr, labels, Xte, Yte = train_test_split(rec)
        stamps = rec.timestamps[rec.phase != "transition"]
        rows = _even(len(Xtr), max_train)
        Xtr, Ytr, labels, stamps = Xtr[rows], Ytr[rows], labels[rows], stamps[rows]
        scale = float(Xtr.std()) or 1.0
        Xtr, Xte = Xtr / scale, Xte / scale
        groups = _groups(stamps, result.cv_folds)
        preds: dict[str, NDArray] = {}
        for method in methods:
            out = _fit_method(
                method, Xtr, Ytr, labels, groups, Xte, result=result, seed=random_state
            )
            if out["parity"] > 1e-6:
                raise RuntimeError(
                    f"{method}: Predictor and estimator disagree by {out['parity']:.2e}"
                )
            preds[method] = out["pred"]
            fit = MethodFit(
                participant=p,
                method=method,
                rmse=_rmse(out["pred"], Yte),
                hyperparameters=out["params"],
                train_time=out["train_time"],
                test_time_ms=out["ms"],
                timed_with_predictor=out["with_predictor"],
                n_train=len(Xtr),
                n_train_used=out["used"],
                cv=out["cv"],
                warnings=out["warnings"],
            )
            result.fits.append(fit)
            if progress is not None:
                progress(
                    f"participant {p} {method}: RMSE {fit.rmse:.4f}, "
                    f"{json.dumps(fit.hyperparameters)}, train {fit.train_time:.1f} s, "
                    f"{fit.test_time_ms:.3f} ms/sample"
                )
        if p == 0:
            result.first_participant = {
                "Y_test": Yte,
                "predictions": preds,
                "rate_hz": float(rate_hz),
            }
        result.activation_rmse.append(activation_rmse(rec, result.parameters))
        result.participant_times.append(time.perf_counter() - t_part)
    result.total_time = time.perf_counter() - t_start
    return result


# ---------------------------------------------------------------------- tables


def _mean_std(values: NDArray) -> str:
    return f"{np.mean(values):.4f} +- {np.std(values):.4f}" if values.size else "-"


def table_rmse(result: TmgResult) -> str:
    """Table I: test RMSE mean +- std over participants, and wins, per method.

    Parameters
    ----------
    result : TmgResult

    Returns
    -------
    str
        Markdown: a header, a separator and one line per method; the standard
        deviation is over participants (ddof 0); ``wins`` counts the participants
        on which the method has the lowest RMSE.
    """
    wins = result.wins()
    n = len({f.participant for f in result.fits})
    rows = []
    for m in result.methods:
        fits = [f for f in result.fits if f.method == m]
        chosen = sorted({json.dumps(f.hyperparameters) for f in fits})
        hp = "; ".join(chosen) if m != "GP" else "optimised (marginal likelihood)"
        rows.append([m, _mean_std(result.rmse(m)), wins[m], n, hp.replace("|", "/")])
    header = ["method", "test RMSE (mean +- std)", "wins", "participants"]
    return markdown_table([*header, "hyperparameters"], rows)


def table_times(result: TmgResult) -> str:
    """Table II: training time and test time per sample, per method.

    Parameters
    ----------
    result : TmgResult

    Returns
    -------
    str
        Markdown: training time (s, CV included; mean +- std over participants),
        test time per sample (ms; mean +- std) and how it was measured.
    """
    rows = []
    for m in result.methods:
        fits = [f for f in result.fits if f.method == m]
        train = np.array([f.train_time for f in fits])
        test = np.array([f.test_time_ms for f in fits])
        how = (
            "Rust Predictor.predict_one"
            if all(f.timed_with_predictor for f in fits)
            else "estimator.predict, one sample"
        )
        rows.append(
            [
                m,
                f"{np.mean(train):.2f} +- {np.std(train):.2f}",
                f"{np.mean(test):.4f} +- {np.std(test):.4f}",
                how,
            ]
        )
    header = ["method", "training time (s)", "test time per sample (ms)", "timed with"]
    return markdown_table(header, rows)


def describe(result: TmgResult) -> str:
    """Settings and notes of a run, as a few markdown lines."""
    gp = (
        f" GP trained on at most {result.max_train_gp} training samples taken "
        "evenly in time (exact GP is cubic in N)."
        if "GP" in result.methods
        else ""
    )
    unit = "repetition" if result.cv_folds <= N_REPETITIONS else "stimulus cycle"
    changed = {
        f.name: getattr(result.parameters, f.name)
        for f in fields(TMGParameters)
        if getattr(result.parameters, f.name) != f.default
    }
    params = (
        f" Simulator parameters changed from the defaults: {json.dumps(changed)}."
        if changed
        else ""
    )
    return "\n".join(
        [
            f"Simulated tactile myography (tme.datasets.tmg, NOT the paper's data): "
            f"{result.n_participants} virtual participants, {result.rate_hz:g} Hz, "
            f"seed {result.random_state}; train on rest and full activation, test "
            "on the transitions; frames low-passed (1 Hz), centred and divided by "
            f"their training std.{params}",
            "Reference: the participants' own activation, low-passed like the "
            "frames, is at RMSE "
            f"{_mean_std(np.asarray(result.activation_rmse))} from the "
            "stimulus on the test samples (the lag of the participant and of the "
            "filter); a method that recovered it exactly would score this.",
            f"Hyperparameters by GroupKFold({result.cv_folds}) by {unit} (negative "
            f"RMSE): RR alpha in {list(result.rr_alphas)}, ME alpha in "
            f"{list(result.me_alphas)}, TRR rank in {list(result.trr_ranks)}, TME "
            f"(gate, expert) rank in {[list(r) for r in result.tme_ranks]}; 6 "
            f"experts started from the movement labels.{gp}",
            "Test time: TRR and TME with the Rust Predictor (predict_one over the "
            f"test stream), others with their own predict on one sample (first "
            f"{result.n_timing} test samples). Training time includes CV.",
            f"Total time {result.total_time:.1f} s "
            f"({np.mean(result.participant_times or [0.0]):.1f} s per participant).",
        ]
    )


def table_rows(result: TmgResult) -> list[dict[str, Any]]:
    """One dict per fit, keys :data:`CSV_COLUMNS`."""
    return [
        {
            "participant": f.participant,
            "method": f.method,
            "rmse": f.rmse,
            "hyperparameters": json.dumps(f.hyperparameters, sort_keys=True),
            "train_time_s": f.train_time,
            "test_time_ms": f.test_time_ms,
            "timed_with_predictor": f.timed_with_predictor,
            "n_train": f.n_train,
            "n_train_used": f.n_train_used,
            "cv": f.cv,
            "warnings": ";".join(f.warnings),
        }
        for f in result.fits
    ]


def write_csv(result: TmgResult, path: str | Path) -> Path:
    """Write :func:`table_rows` as CSV (floats in full precision).

    Parameters
    ----------
    result : TmgResult
    path : str or path-like

    Returns
    -------
    pathlib.Path
        The path written.
    """
    return write_rows_csv(table_rows(result), CSV_COLUMNS, path)


def read_csv(path: str | Path) -> list[dict[str, Any]]:
    """Read a file of :func:`write_csv` back into :func:`table_rows` form.

    Parameters
    ----------
    path : str or path-like

    Returns
    -------
    list of dict
        Same keys and types as :func:`table_rows`.
    """
    ints = ("participant", "n_train", "n_train_used")
    floats = ("rmse", "train_time_s", "test_time_ms")
    rows = []
    with Path(path).open(newline="") as fh:
        for raw in csv.DictReader(fh):
            row: dict[str, Any] = dict(raw)
            for k in ints:
                row[k] = int(row[k])
            for k in floats:
                row[k] = float(row[k])
            row["timed_with_predictor"] = row["timed_with_predictor"] == "True"
            rows.append(row)
    return rows


# -------------------------------------------------------------------- figures


def plot_predictions(
    result_or_data: TmgResult | dict[str, Any],
    path: str | Path,
    methods: Sequence[str] = ("GP", "TME"),
) -> Path:
    """Figure 6-like plot: true and predicted activations over the test stream.

    One panel per movement (6); the test samples (the transitions, concatenated)
    of the first participant on the horizontal axis.

    Parameters
    ----------
    result_or_data : TmgResult or dict
        A result, or a dict with ``"Y_test"`` (n, 6), ``"predictions"`` (method
        -> (n, 6)) and optionally ``"rate_hz"``.
    path : str or path-like
        Output PNG file.
    methods : sequence of str, default=("GP", "TME")
        Methods drawn; those missing from the data are skipped.

    Returns
    -------
    pathlib.Path
        The path written.

    Raises
    ------
    ValueError
        When the data hold none of ``methods``.
    """
    data = (
        result_or_data.first_participant
        if isinstance(result_or_data, TmgResult)
        else result_or_data
    )
    Y = np.asarray(data["Y_test"])
    shown = [m for m in methods if m in data["predictions"]]
    if not shown:
        raise ValueError(f"none of {tuple(methods)} in the predictions")
    rate = float(data.get("rate_hz", 1.0))
    t = np.arange(len(Y)) / rate
    plt = pyplot()
    fig, axes = plt.subplots(
        len(MOVEMENTS), 1, figsize=(9, 9), sharex=True, layout="constrained"
    )
    for j, ax in enumerate(axes):
        ax.plot(t, Y[:, j], color="k", lw=1.2, label="stimulus")
        for m in shown:
            ax.plot(t, np.asarray(data["predictions"][m])[:, j], lw=0.9, label=m)
        ax.set_ylabel(MOVEMENTS[j].replace("_", " "), fontsize=7)
        ax.set_ylim(-0.3, 1.3)
        ax.grid(True, alpha=0.3)
    axes[0].legend(fontsize=7, ncol=len(shown) + 1, loc="upper right")
    axes[-1].set_xlabel("time over the test stream (s, transitions concatenated)")
    fig.suptitle("Tactile myography, participant 0: true vs predicted", fontsize=10)
    path = Path(path)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


# ------------------------------------------------------------------------ CLI

#: Settings of ``--quick``.
QUICK = {
    "rate_hz": 10.0,
    "rr_alphas": (1e-1, 10.0),
    "me_alphas": (1.0,),
    "trr_ranks": (1, 2),
    "tme_ranks": ((2, 2),),
    "max_train_gp": 300,
}


def _parameters(text: str) -> TMGParameters:
    """``--parameters``: a JSON object of TMGParameters fields."""
    try:
        values = json.loads(text)
    except json.JSONDecodeError as exc:
        raise argparse.ArgumentTypeError(f"not JSON ({exc})") from None
    if not isinstance(values, dict):
        raise argparse.ArgumentTypeError(f"expected a JSON object; found {text!r}")
    known = [f.name for f in fields(TMGParameters)]
    unknown = sorted(set(values) - set(known))
    if unknown:
        raise argparse.ArgumentTypeError(
            f"unknown simulator parameters {unknown}; expected some of {known}"
        )
    if not all(
        isinstance(v, (int, float)) and not isinstance(v, bool) for v in values.values()
    ):
        raise argparse.ArgumentTypeError(f"every value must be a number; found {text}")
    try:
        return TMGParameters(**{k: float(v) for k, v in values.items()})
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: run the comparison, print Tables I and II, write CSV, figure."""
    parser = argparse.ArgumentParser(
        prog="tme reproduce tmg",
        description="Tactile-myography comparison of the TME paper (simulated).",
    )
    parser.add_argument(
        "--quick",
        action="store_true",
        help="2 participants, 10 Hz, fewer CV candidates, GP on 300 samples",
    )
    parser.add_argument("--participants", type=int, help="participants (default 9)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, help="directory for CSV and figure")
    parser.add_argument(
        "--parameters",
        type=_parameters,
        metavar="JSON",
        help="simulator parameters to change, as a JSON object, e.g. "
        "'{\"noise_counts\": 32}' (see tme.datasets.tmg.TMGParameters)",
    )
    parser.add_argument(
        "--quiet", action="store_true", help="no progress bar or per-fit lines"
    )
    args = parser.parse_args(argv)
    kwargs: dict[str, Any] = {
        "random_state": args.seed,
        "n_participants": 9,
        "parameters": args.parameters,
    }
    if args.quick:
        kwargs.update(QUICK, n_participants=2)
    if args.participants is not None:
        kwargs["n_participants"] = args.participants
    n_fits = max(kwargs["n_participants"], 0) * len(METHODS)
    with progress_lines(n_fits, "tmg fits", args.quiet) as progress:
        result = run_tmg(progress=progress, **kwargs)
    print()
    print(describe(result))
    print()
    print("Table I (test RMSE)")
    print(table_rmse(result))
    print()
    print("Table II (times)")
    print(table_times(result))
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        print("wrote", write_csv(result, args.out / "tmg.csv"))
        try:
            print("wrote", plot_predictions(result, args.out / "tmg_predictions.png"))
        except (ImportError, ValueError) as exc:
            print(f"figure skipped: {exc}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
