"""The tactile-myography comparison on simulated participants (Tables I and II of
the paper): every method fitted per participant and tested on the transitions."""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from ...datasets.tmg import (
    N_REPETITIONS,
    OFFLINE_PROTOCOL,
    Recording,
    TMGParameters,
    lowpass,
    participant_activation,
    preprocess,
    simulate_participant,
    simulate_redonned,
    train_test_split,
)
from ...parallel import iter_tasks
from ..common import Progress, evenly_spaced, rmse
from .methods import ParticipantData, cv_groups, fit_method
from .settings import TmgSettings

__all__ = [
    "MethodFit",
    "TmgResult",
    "activation_rmse",
    "participant_data",
    "run_tmg",
    "split_recordings",
]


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
    settings : TmgSettings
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

    settings: TmgSettings
    fits: list[MethodFit] = field(default_factory=list)
    first_participant: dict[str, Any] = field(default_factory=dict, repr=False)
    activation_rmse: list[float] = field(default_factory=list)
    participant_times: list[float] = field(default_factory=list)
    total_time: float = 0.0

    def fits_of(self, method: str) -> list[MethodFit]:
        """The fits of a method, one per participant (in participant order)."""
        return [f for f in self.fits if f.method == method]

    def rmse(self, method: str) -> NDArray[np.float64]:
        """Test RMSE of a method, one per participant (in participant order)."""
        return np.array([f.rmse for f in self.fits_of(method)])

    def wins(self) -> dict[str, int]:
        """Participants on which each method has the lowest test RMSE."""
        counts = dict.fromkeys(self.settings.methods, 0)
        for p in sorted({f.participant for f in self.fits}):
            fits = [f for f in self.fits if f.participant == p]
            counts[min(fits, key=lambda f: f.rmse).method] += 1
        return counts


def activation_rmse(
    recording: Recording,
    parameters: TMGParameters | None = None,
    test: NDArray[np.bool_] | None = None,
) -> float:
    """RMSE on the test samples (transitions) between the stimulus and the
    participant's own activation, low-passed like the frames.

    The participant follows the stimulus with a lag and a first-order response
    (:func:`tme.datasets.tmg.participant_activation`), with the effort mechanisms
    also a gain, an onset and a ramp shape per cycle; the 1 Hz low-pass of the
    pipeline delays the frames further. A method that recovered the low-passed
    activation exactly from the frames would score this RMSE against the stimulus.

    Parameters
    ----------
    recording : Recording
        A simulated recording of the offline protocol. Its ``activation`` is used
        when it has one (every simulated recording does).
    parameters : TMGParameters, optional
        The simulator parameters it was made with, for a recording without its
        ``activation`` (the lag and response only).
    test : ndarray of bool, optional
        The test samples; default the transitions.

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
    act = recording.activation
    if act is None:
        act = participant_activation(
            OFFLINE_PROTOCOL, recording.timestamps, recording.rate_hz, parameters
        )
    test = recording.phase == "transition" if test is None else test
    filtered = lowpass(act, recording.rate_hz)
    return rmse(filtered[test], recording.stimulus[test])


def split_recordings(
    participant: int, settings: TmgSettings
) -> tuple[Recording, NDArray[np.bool_], NDArray[np.float64], NDArray[np.float64]]:
    """The split of ``settings.split`` for one participant, before scaling.

    Returns
    -------
    test_recording : Recording
        The recording the test samples come from.
    test : ndarray of bool
        Its test samples.
    train : tuple
        ``(X_train, Y_train, labels, timestamps)`` of the training samples.
    X_test : ndarray
        The test frames, preprocessed.
    """
    s = settings
    args = (participant, s.rate_hz, s.seed, s.parameters)
    if s.split == "redonned":
        rec, test_rec, _ = simulate_redonned(*args)
    else:
        rec = test_rec = simulate_participant(*args)
    plateau = rec.phase != "transition"
    if s.split == "paper":
        Xtr, Ytr, labels, Xte, _ = train_test_split(rec)
        test = ~plateau
        return test_rec, test, (Xtr, Ytr, labels, rec.timestamps[plateau]), Xte
    # The test frames are centred with the training frames' mean: a model in use
    # has no mean of frames it has not seen.
    x = preprocess(rec, center=False)
    if s.split == "repetition":
        seen = cv_groups(rec.timestamps, N_REPETITIONS) < N_REPETITIONS - 1
        train, test = plateau & seen, ~plateau & ~seen
        mean = x[seen].mean(axis=0)
        x_test = x[test] - mean
    else:
        train, test = plateau, test_rec.phase == "transition"
        mean = x.mean(axis=0)
        x_test = preprocess(test_rec, center=False)[test] - mean
    x_train = x[train] - mean
    data = (x_train, rec.stimulus[train], rec.movement[train], rec.timestamps[train])
    return test_rec, test, data, x_test


def participant_data(
    participant: int, settings: TmgSettings
) -> tuple[Recording, ParticipantData, NDArray[np.float64], NDArray[np.bool_]]:
    """One virtual participant's test recording, its training data (scaled, with
    CV groups), the test targets and which samples of the test recording they are,
    as :func:`run_tmg` fits them (``settings.split`` says which samples).

    The inputs are divided by one scalar, the training frames' s.d., so that the
    penalty grids mean the same for every participant (docs/reproduction.md).
    The CV groups are the repetitions, or the stimulus cycles when the training
    samples hold fewer repetitions than folds.
    """
    s = settings
    test_rec, test, (Xtr, Ytr, labels, stamps), Xte = split_recordings(participant, s)
    rows = evenly_spaced(len(Xtr), s.max_train)
    Xtr, Ytr, labels, stamps = Xtr[rows], Ytr[rows], labels[rows], stamps[rows]
    groups = cv_groups(stamps, s.cv_folds)
    if len(np.unique(groups)) < s.cv_folds:  # by cycle, as for more folds
        groups = cv_groups(stamps, N_REPETITIONS + 1)
    scale = float(Xtr.std()) or 1.0
    data = ParticipantData(Xtr / scale, Ytr, labels, groups, Xte / scale)
    return test_rec, data, test_rec.stimulus[test], test


class _ParticipantRun(NamedTuple):
    """What one participant's task returns to :func:`run_tmg`."""

    fits: list[MethodFit]
    y_test: NDArray[np.float64]
    predictions: dict[str, NDArray[np.float64]]
    activation_rmse: float
    seconds: float


def _run_participant(p: int, s: TmgSettings) -> _ParticipantRun:
    """Every method fitted and tested for participant ``p`` (one task of
    :func:`run_tmg`: a function of its arguments, for joblib's workers)."""
    t_part = time.perf_counter()
    rec, data, Yte, test = participant_data(p, s)
    fits, preds = [], {}
    for method in s.methods:
        run = fit_method(method, data, s)
        if run.predictor_error > 1e-6:
            raise RuntimeError(
                f"{method}: Predictor and estimator disagree by "
                f"{run.predictor_error:.2e}"
            )
        preds[method] = run.predictions
        fits.append(
            MethodFit(
                participant=p,
                method=method,
                rmse=rmse(run.predictions, Yte),
                hyperparameters=run.hyperparameters,
                train_time=run.train_time,
                test_time_ms=run.test_time_ms,
                timed_with_predictor=run.timed_with_predictor,
                n_train=len(data.X_train),
                n_train_used=run.n_train_used,
                cv=run.cv,
                warnings=run.warnings,
            )
        )
    return _ParticipantRun(
        fits,
        Yte,
        preds,
        activation_rmse(rec, s.parameters, test),
        time.perf_counter() - t_part,
    )


def run_tmg(
    settings: TmgSettings | None = None,
    progress: Progress | None = None,
    n_jobs: int | None = None,
) -> TmgResult:
    """Fit every method for every virtual participant and test on the transitions.

    Parameters
    ----------
    settings : TmgSettings, optional
        Default: ``TmgSettings()``.
    progress : callable, optional
        Called with a message per fit, as each participant finishes.
    n_jobs : int or None, default=None
        Participants fitted at once, through joblib (:mod:`tme.parallel`; None:
        one, unless a ``joblib.parallel_config`` context says otherwise, e.g.
        a Dask cluster). The results do not depend on it.

    Returns
    -------
    TmgResult

    Raises
    ------
    RuntimeError
        When the Rust Predictor and the estimator disagree (TRR, TME).
    """
    t_start = time.perf_counter()
    s = TmgSettings() if settings is None else settings
    result = TmgResult(s)
    tasks = [(p, s) for p in range(s.n_participants)]
    for p, run in enumerate(iter_tasks(_run_participant, tasks, n_jobs)):
        result.fits.extend(run.fits)
        if progress is not None:
            for fit in run.fits:
                progress(
                    f"participant {p} {fit.method}: RMSE {fit.rmse:.4f}, "
                    f"{json.dumps(fit.hyperparameters)}, train {fit.train_time:.1f} s, "
                    f"{fit.test_time_ms:.3f} ms/sample"
                )
        if p == 0:
            result.first_participant = {
                "Y_test": run.y_test,
                "predictions": run.predictions,
                "rate_hz": s.rate_hz,
            }
        result.activation_rmse.append(run.activation_rmse)
        result.participant_times.append(run.seconds)
    result.total_time = time.perf_counter() - t_start
    return result
