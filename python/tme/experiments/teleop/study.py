"""The simulated teleoperation study (Tables III and IV of the paper): per virtual
participant, train TME and RR on a recording and run the 8 tasks with each."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from ... import TensorMixtureOfExperts, TensorRidge
from ...datasets.tmg import (
    CALIBRATED,
    TELEOP_MOVEMENTS,
    TELEOP_PROTOCOL,
    Anatomy,
    TMGParameters,
    draw_participant,
    preprocess,
    simulate_recording,
)
from ...parallel import iter_tasks
from ...validation import check_int
from ..common import (
    Progress,
    check_methods,
    choose_by_cv,
    evenly_spaced,
    recorded_warnings,
    rmse,
)
from .adapting import (
    ADAPT,
    adaptation_config,
    adapted_model,
    aligned_reference,
    short_recording,
)
from .participant import ParticipantSettings, ScriptedParticipant
from .trial import (
    OracleController,
    TrialResult,
    controller_config,
    make_controller,
    make_mapper,
    run_trial,
)
from .world import TASKS, Task, World, WorldConfig

__all__ = [
    "METHODS",
    "QUICK",
    "TeleopResult",
    "TeleopSettings",
    "TrainedModels",
    "run_teleop",
    "train_models",
]

#: Methods of the study, in table order (``oracle``: true activations).
METHODS = ("TME", "RR", "oracle")


@dataclass(frozen=True)
class TeleopSettings:
    """Everything a run of the teleoperation study depends on.

    Parameters
    ----------
    n_participants : int, default=9
        Virtual participants 0 .. n - 1 (teleoperation anatomies).
    methods : tuple of str, default=("TME", "RR", "oracle")
        Controllers; ``"oracle"`` maps the true activations (no training).
    rate_hz : float, default=50.0
        Control rate (and rate of the training recording).
    task_s : float, default=120.0
        Time limit per task (the paper: 2 minutes).
    seed : int or None, default=0
        Participant ``p`` is ``SeedSequence(seed, spawn_key=(p,))`` (anatomy and
        training recording, as :func:`tme.datasets.tmg.simulate_participant` with
        :data:`~tme.datasets.tmg.TELEOP_PROTOCOL`); its task-session shift
        ``spawn_key=(p, 1)``; tremor and sensor noise of task ``i``
        ``spawn_key=(p, 2, i)``, the same for every method. The estimators are
        seeded with ``seed``.
    tasks : tuple of Task, default=TASKS
    tme_ranks : tuple of (int, int), default=((1, 1), (2, 2))
        (gate, expert) ranks tried for TME, chosen by grouped CV on the
        training recording only.
    rr_alphas : tuple of float, default=(1e-2, 1e-1, 1, 10, 100)
        Penalties tried for RR (grouped CV when more than one).
    cv_folds : int, default=3
        Folds, grouped by repetition of the movement sequence.
    max_train : int or None, default=None
        Training samples used at most, evenly in time (None: all, 6000 at 50 Hz).
    cutoff_hz : float, default=1.0
        Low-pass of the frames, in training and in the controller.
    parameters : TMGParameters, default=tme.datasets.tmg.CALIBRATED
        Simulator parameters: by default the calibrated set; ``TMGParameters()``
        is the original simulator.
    participant : ParticipantSettings, optional
        How the participants act; default
        :meth:`ParticipantSettings.from_parameters` of ``parameters``.
    world : WorldConfig, default=WorldConfig()
    plot_task : int, default=7
        Index of the task whose traces are recorded for participant 0.
    shift_taxels : float, default=0.0
        A rotation of the bracelet around the forearm, in taxels, between the
        training and the task session, on top of the session's own shift drawn
        from ``session_shift``.
    adapt : {"none", "calibrate", "online"}, default="none"
        What the controllers do about it (:mod:`.adapting`): nothing; a
        recalibration from a short recording before the tasks; or the control
        loop's online adaptation, its estimate carried from task to task.

    Raises
    ------
    ValueError
        For an unknown method or a non-positive count, rate or duration.

    Examples
    --------
    >>> s = TeleopSettings(n_participants=2, methods=("oracle",))
    >>> s.participant.lag_s == s.parameters.lag_s
    True
    """

    n_participants: int = 9
    methods: tuple[str, ...] = METHODS
    rate_hz: float = 50.0
    task_s: float = 120.0
    seed: int | None = 0
    tasks: tuple[Task, ...] = TASKS
    tme_ranks: tuple[tuple[int, int], ...] = ((1, 1), (2, 2))
    rr_alphas: tuple[float, ...] = (1e-2, 1e-1, 1.0, 10.0, 100.0)
    cv_folds: int = 3
    max_train: int | None = None
    cutoff_hz: float = 1.0
    parameters: TMGParameters = field(default_factory=lambda: CALIBRATED)
    participant: ParticipantSettings | None = None
    world: WorldConfig = field(default_factory=WorldConfig)
    plot_task: int = 7
    shift_taxels: float = 0.0
    adapt: str = "none"

    def __post_init__(self) -> None:
        def put(name: str, value: Any) -> None:
            object.__setattr__(self, name, value)  # frozen: set once, here

        put("n_participants", check_int("n_participants", self.n_participants, 1))
        put("methods", check_methods(self.methods, METHODS))
        for name in ("rate_hz", "task_s"):
            value = getattr(self, name)
            if not (
                isinstance(value, (int, float)) and np.isfinite(value) and value > 0
            ):
                raise ValueError(f"{name} must be > 0; found {value!r}")
            put(name, float(value))
        put("tasks", tuple(self.tasks))
        if not self.tasks:
            raise ValueError("tasks is empty")
        put("tme_ranks", tuple((int(g), int(e)) for g, e in self.tme_ranks))
        put("rr_alphas", tuple(float(a) for a in self.rr_alphas))
        shift = self.shift_taxels
        if not (isinstance(shift, int | float) and np.isfinite(shift)):
            raise ValueError(f"shift_taxels must be finite; found {shift!r}")
        put("shift_taxels", float(self.shift_taxels))
        if self.adapt not in ADAPT:
            raise ValueError(f"adapt must be one of {ADAPT}; found {self.adapt!r}")
        if self.parameters is None:  # accepted for "the defaults"
            put("parameters", CALIBRATED)
        if self.participant is None:
            put("participant", ParticipantSettings.from_parameters(self.parameters))

    @property
    def plotted_task(self) -> int:
        """Index in ``tasks`` of the task whose traces are recorded."""
        return self.plot_task % len(self.tasks)


#: The settings of ``--quick`` (the rest as in :class:`TeleopSettings`).
QUICK: dict[str, Any] = {
    "n_participants": 1,
    "task_s": 40.0,
    "max_train": 1000,
    "rr_alphas": (1.0,),
    "tme_ranks": ((2, 2),),
}


@dataclass
class TrainedModels:
    """The models of one participant, trained on its teleoperation recording.

    Attributes
    ----------
    models : dict
        Method -> fitted estimator (``"TME"``, ``"RR"``).
    model_bytes : dict
        Method -> model file bytes (``est.to_bytes()``).
    scale : float
        Divisor of the filtered counts (model input = filtered / scale).
    hyperparameters : dict
        Method -> chosen hyperparameters.
    cv : dict
        Method -> how they were chosen.
    offline_rmse : dict
        Method -> RMSE on the recording's transitions (the paper's offline test).
    train_time : dict
        Method -> seconds (CV included).
    warnings : dict
        Method -> warning categories raised while fitting.
    n_train : int
        Training samples used.
    frames, stimulus : ndarray, optional
        Every frame of the training recording as model inputs (filtered, divided
        by ``scale``), and its cue.
    train_inputs : dict, optional
        Method -> the inputs the method was fitted on (its own shape).
    """

    models: dict[str, Any]
    model_bytes: dict[str, bytes]
    scale: float
    hyperparameters: dict[str, dict[str, Any]]
    cv: dict[str, str]
    offline_rmse: dict[str, float]
    train_time: dict[str, float]
    warnings: dict[str, tuple[str, ...]]
    n_train: int
    frames: NDArray[np.float64] | None = None
    stimulus: NDArray[np.float64] | None = None
    train_inputs: dict[str, NDArray[np.float64]] = field(default_factory=dict)


def train_models(
    anatomy: Anatomy, random_state: Any, settings: TeleopSettings
) -> TrainedModels:
    """Record the teleoperation protocol and fit TME and RR on it.

    Parameters
    ----------
    anatomy : Anatomy
        The participant (teleoperation movements), in the training session.
    random_state : numpy Generator, int or None
        Session shifts and sensor noise of the recording.
    settings : TeleopSettings
        Rate, filter, grids, folds and training samples.

    Returns
    -------
    TrainedModels
    """
    s = settings
    rec = simulate_recording(anatomy, TELEOP_PROTOCOL, s.rate_hz, random_state)
    X = preprocess(rec, cutoff_hz=s.cutoff_hz, center=False)
    train = rec.phase != "transition"
    Xtr, Ytr, labels = X[train], rec.stimulus[train], rec.movement[train]
    stamps = rec.timestamps[train]
    rows = evenly_spaced(len(Xtr), s.max_train)
    Xtr, Ytr, labels, stamps = Xtr[rows], Ytr[rows], labels[rows], stamps[rows]
    scale = float((Xtr - Xtr.mean(axis=0)).std()) or 1.0
    Xtr = Xtr / scale
    Xte, Yte = X[~train] / scale, rec.stimulus[~train]
    cycle = np.floor(stamps / TELEOP_PROTOCOL.cycle_s).astype(np.int64)
    groups = cycle // len(TELEOP_MOVEMENTS)
    n = len(Xtr)
    out = TrainedModels({}, {}, scale, {}, {}, {}, {}, {}, n, X / scale, rec.stimulus)
    k = len(TELEOP_MOVEMENTS)
    specs: dict[str, tuple[Callable[..., Any], list[dict[str, Any]], NDArray, dict]] = {
        "TME": (
            lambda **kw: TensorMixtureOfExperts(
                n_experts=k, init="labels", random_state=s.seed, **kw
            ),
            [{"gate_rank": g, "expert_rank": e} for g, e in s.tme_ranks],
            Xtr,
            {"init_labels": labels},
        ),
        "RR": (
            lambda **kw: TensorRidge(rank=1, random_state=s.seed, **kw),
            [{"alpha": a} for a in s.rr_alphas],
            Xtr.reshape(n, -1),
            {},
        ),
    }
    for method, (make, grid, Xin, fit_params) in specs.items():
        if not grid:
            raise ValueError(f"the candidate grid of {method} is empty")
        with recorded_warnings() as caught:
            t0 = time.perf_counter()
            est, params, cv = choose_by_cv(
                make,
                grid,
                Xin,
                Ytr,
                groups=groups,
                folds=s.cv_folds,
                group_name="repetition",
                fit_params=fit_params,
            )
            out.train_time[method] = time.perf_counter() - t0
        out.warnings[method] = tuple(caught)
        out.models[method] = est
        out.model_bytes[method] = est.to_bytes()
        out.train_inputs[method] = Xin
        out.hyperparameters[method] = params
        out.cv[method] = cv
        test_in = Xte if method == "TME" else Xte.reshape(len(Xte), -1)
        out.offline_rmse[method] = rmse(est.predict(test_in), Yte)
    return out


@dataclass
class TeleopResult:
    """Settings, per-participant training and every trial of a study.

    Attributes
    ----------
    settings : TeleopSettings
    trials : list of TrialResult
        Participants, then methods, then tasks, in order.
    training : list of dict
        Per participant: hyperparameters, offline RMSE, training time, warnings.
    traces : dict
        Method -> trace of the plotted trial (participant 0, ``plot_task``).
    plot_task : str
        The name of the task whose traces were recorded.
    total_time : float
        Seconds of the whole run.
    """

    settings: TeleopSettings
    trials: list[TrialResult] = field(default_factory=list)
    training: list[dict[str, Any]] = field(default_factory=list)
    traces: dict[str, dict[str, Any]] = field(default_factory=dict, repr=False)
    plot_task: str = ""
    total_time: float = 0.0


class _ParticipantRun(NamedTuple):
    """What one participant's task returns to :func:`run_teleop`."""

    training: dict[str, Any] | None
    trials: list[Any]
    traces: dict[str, Any]
    train_s: float
    trials_s: float


def _run_participant(
    pid: int,
    s: TeleopSettings,
    make: Callable[[bytes, dict[str, Any]], Any],
    make_oracle: Callable[[dict[str, Any]], Any],
) -> _ParticipantRun:
    """Train and run every task for participant ``pid`` (one task of
    :func:`run_teleop`: a function of its arguments, for joblib's workers)."""
    t_part = time.perf_counter()
    p = s.parameters
    plotted = s.plotted_task
    rng = np.random.default_rng(np.random.SeedSequence(s.seed, spawn_key=(pid,)))
    anatomy = draw_participant(pid, rng, p, TELEOP_MOVEMENTS)
    p = anatomy.parameters  # the participant's own (participant_spread)
    models, training = None, None
    if any(m != "oracle" for m in s.methods):
        models = train_models(anatomy, rng, s)
        training = {
            "participant": pid,
            "hyperparameters": models.hyperparameters,
            "offline_rmse": models.offline_rmse,
            "train_time": models.train_time,
            "warnings": models.warnings,
            "n_train": models.n_train,
            "scale": models.scale,
        }
    t_trials = time.perf_counter()
    shift_rng = np.random.default_rng(
        np.random.SeedSequence(s.seed, spawn_key=(pid, 1))
    )
    drawn = shift_rng.normal(0, p.session_shift, 2)
    shifted = anatomy.shifted(drawn + np.array([0.0, s.shift_taxels]))
    scale = models.scale if models is not None else 1.0
    reference = calibration = None
    if s.adapt == "calibrate" and models is not None:
        # the short protocol in the training session and again after the move,
        # each from a stream of its own
        def stream(key: int) -> np.random.Generator:
            seq = np.random.SeedSequence(s.seed, spawn_key=(pid, key))
            return np.random.default_rng(seq)

        short = short_recording(anatomy, s.rate_hz, stream(3), s.cutoff_hz, scale)
        assert models.frames is not None and models.stimulus is not None
        recorded = (models.frames, models.stimulus)
        reference = aligned_reference(short, recorded, s.rate_hz)
        calibration = short_recording(
            shifted, s.rate_hz, stream(4), s.cutoff_hz, scale, in_place=True
        )
    trials, traces = [], {}
    for method in s.methods:
        # Each method's tasks are one session: the time-dependent mechanisms
        # (drift, creep, fatigue) start afresh for it and run through its tasks.
        session = shifted.with_rate(s.rate_hz)
        carried: tuple[float, float] | None = None
        model = None
        if method != "oracle":
            assert models is not None
            model = adapted_model(
                method,
                models.model_bytes[method],
                s.adapt,
                models.train_inputs[method],
                reference,
                calibration,
                s.rate_hz,
            )
        for ti, task in enumerate(s.tasks):
            person = ScriptedParticipant(
                session,
                task,
                s.rate_hz,
                s.participant,
                np.random.default_rng(
                    np.random.SeedSequence(s.seed, spawn_key=(pid, 2, ti))
                ),
                s.world,
            )
            if method == "oracle":
                cfg = controller_config(s.rate_hz, 1.0, task.holding, cutoff_hz=None)
                ctrl: Any = OracleController(make_oracle(cfg), person)
            else:
                assert model is not None
                cfg = controller_config(
                    s.rate_hz, 1.0 / scale, task.holding, cutoff_hz=s.cutoff_hz
                )
                if s.adapt == "online":
                    cfg["adaptation"] = adaptation_config(method)
                ctrl = make(model, cfg)
                if carried is not None:  # the session goes on: so does the estimate
                    ctrl.set_shift(*carried)
            record = pid == 0 and ti == plotted
            trial = run_trial(
                ctrl,
                person,
                World(task, s.world),
                s.rate_hz,
                s.task_s,
                method=method,
                participant_id=pid,
                record=record,
            )
            if record:
                traces[method] = trial.trace or {}
                trial.trace = None
            if s.adapt == "online" and method != "oracle":
                carried = ctrl.shift
            trials.append(trial)
    now = time.perf_counter()
    return _ParticipantRun(training, trials, traces, t_trials - t_part, now - t_trials)


def run_teleop(
    settings: TeleopSettings | None = None,
    *,
    controller_factory: Callable[[bytes, dict[str, Any]], Any] | None = None,
    mapper_factory: Callable[[dict[str, Any]], Any] | None = None,
    progress: Progress | None = None,
    n_jobs: int | None = None,
) -> TeleopResult:
    """Train TME and RR per virtual participant and run the tasks with each.

    Parameters
    ----------
    settings : TeleopSettings, optional
        Default: ``TeleopSettings()``, 9 participants and the paper's 8 tasks.
    controller_factory : callable, optional
        ``(model_bytes, config_dict) -> controller``; default
        :func:`make_controller` (a :class:`tme.control.Controller`).
    mapper_factory : callable, optional
        ``config_dict -> mapper`` for the oracle; default :func:`make_mapper`
        (a :class:`tme.control.CommandMapper`).
    progress : callable, optional
        Called with a summary line after each participant (e.g. a
        :func:`tme.experiments.common.progress_lines` callback).
    n_jobs : int or None, default=None
        Participants run at once, through joblib (:mod:`tme.parallel`; None:
        one, unless a ``joblib.parallel_config`` context says otherwise). Each
        participant draws from its own seeds, so the results do not depend on it.

    Returns
    -------
    TeleopResult
    """
    t_start = time.perf_counter()
    s = TeleopSettings() if settings is None else settings
    make = make_controller if controller_factory is None else controller_factory
    make_oracle = make_mapper if mapper_factory is None else mapper_factory
    result = TeleopResult(s, plot_task=s.tasks[s.plotted_task].name)
    tasks = [(pid, s, make, make_oracle) for pid in range(s.n_participants)]
    for pid, run in enumerate(iter_tasks(_run_participant, tasks, n_jobs)):
        if run.training is not None:
            result.training.append(run.training)
        result.traces.update(run.traces)
        result.trials.extend(run.trials)
        if progress is not None:
            summary = ", ".join(
                f"{m} {sum(t.success for t in run.trials if t.method == m)}/"
                f"{sum(1 for t in run.trials if t.method == m)}"
                for m in s.methods
            )
            progress(
                f"participant {pid}: successes {summary} (training "
                f"{run.train_s:.1f} s, trials {run.trials_s:.1f} s)"
            )
    result.total_time = time.perf_counter() - t_start
    return result
