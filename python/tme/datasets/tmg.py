"""Simulated tactile myography (TMG): a 320-taxel pressure bracelet on the forearm.

The TME paper decodes hand and wrist movements from a tactile bracelet worn on the
forearm: 320 taxels in 10 modules of 4 x 8 cells, described as an 8 x 40 torus
around the forearm, with 12-bit values. That data set cannot be downloaded, so this
module simulates virtual participants following the same stimulus protocol. The
simulator is a plausible stand-in for tests and examples, not a model fitted to the
real recordings; every parameter is listed in :class:`TMGParameters` and in
``docs/data.md`` with what it models and why its default is plausible.

Layout
------
A frame is an array of shape ``(8, 40)``: axis 0 holds the 8 rows **along** the
forearm (row 0 proximal, towards the elbow; an assumed orientation), axis 1 the 40
columns **around** the forearm. The circumferential axis wraps around: column 39 is
next to column 0. Each module is assumed to cover all 8 rows and 4 columns, so the
10 modules sit side by side around the forearm. Flattened frames (320 values) are in
C order: taxel ``k`` is row ``k // 40``, column ``k % 40``.

Protocol
--------
Six movements (:data:`MOVEMENTS`), in this order, form a sequence; the sequence is
repeated 3 times, so a recording has 18 stimulus cycles. A cycle is::

    transition (5 s, raised-cosine ramp 0 -> 1)
    activation (6 s at 1)
    transition (5 s, ramp 1 -> 0)
    relaxation (4 s at 0)

i.e. 20 s per cycle and 360 s per recording. The stimulus of the cycle's movement
follows this profile; the other five stay at 0.

Physics
-------
For each movement ``j`` the participant's muscle activation ``a_j(t)`` follows the
stimulus after a delay and a first-order response. Pattern ``j`` is driven by
``d_j = a_j + crosstalk * sum_{i != j} a_i``, and the pressure of taxel ``x`` is::

    p(x, t) = baseline(x) + sum_j P_j(x) * tanh(saturation * d_j) / tanh(saturation)

where ``P_j`` is a smooth bump on the torus (wrapped Gaussian around the forearm,
Gaussian along it) whose centre, width and amplitude vary per participant and whose
position shifts slightly for each repetition (the bracelet moves between sessions).
Gaussian sensor noise is added, and the counts are rounded and clipped to the
12-bit range [0, 4095]. :func:`preprocess` then applies the pipeline of the paper:
a causal first-order Butterworth low-pass at 1 Hz and centring.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import signal

__all__ = [
    "CYCLE_S",
    "MOVEMENTS",
    "N_ALONG",
    "N_AROUND",
    "N_REPETITIONS",
    "PHASES",
    "Recording",
    "TMGParameters",
    "cycle_profile",
    "preprocess",
    "simulate_participant",
    "simulate_study",
    "train_test_split",
]

#: Degrees of freedom (one expert each), in the order of the stimulus columns.
MOVEMENTS = (
    "wrist_flexion",
    "wrist_extension",
    "wrist_supination",
    "thumb_flexion",
    "index_flexion",
    "little_finger_flexion",
)
#: Phase labels of a stimulus cycle.
PHASES = ("transition", "activation", "relaxation")
#: Taxel rows along the forearm (axis 0 of a frame).
N_ALONG = 8
#: Taxel columns around the forearm (axis 1 of a frame, circular).
N_AROUND = 40
#: Repetitions of the 6-movement sequence.
N_REPETITIONS = 3
#: Phase durations of one cycle (s), offline protocol of the paper.
TRANSITION_S = 5.0
ACTIVATION_S = 6.0
RELAXATION_S = 4.0
#: Duration of one stimulus cycle (s).
CYCLE_S = 2 * TRANSITION_S + ACTIVATION_S + RELAXATION_S
#: Largest 12-bit count.
ADC_MAX = 4095

# Nominal pattern centres (row along, column around) per movement. Illustrative
# placement only: the six bumps are spread around the circumference and along the
# forearm so that they overlap partly, as muscle groups do; no anatomy is claimed.
_NOMINAL_CENTRES = np.array(
    [
        [2.5, 6.0],  # wrist flexion
        [2.5, 26.0],  # wrist extension
        [1.5, 16.0],  # wrist supination
        [5.0, 10.0],  # thumb flexion
        [4.5, 2.0],  # index flexion
        [4.0, 34.0],  # little-finger flexion
    ]
)


@dataclass(frozen=True)
class TMGParameters:
    """Parameters of the bracelet simulator, one per modelled effect.

    Parameters
    ----------
    pattern_width : float, default=3.0
        Standard deviation (taxels, both axes; an equal pitch along and around is
        assumed) of a movement's pressure bump before participant variation.
    amplitude_counts : float, default=1200.0
        Peak pressure increase (12-bit counts) of a movement's bump at full
        activation, before participant variation.
    baseline_counts : float, default=600.0
        Mean static pressure of the strap (counts); each taxel's baseline varies
        around it by ``baseline_counts / 4`` (smooth over the torus).
    saturation : float, default=2.0
        Gain ``s`` of the saturating response ``tanh(s d) / tanh(s)`` of pressure to
        muscle drive ``d``; 0 would be linear, larger saturates earlier.
    crosstalk : float, default=0.15
        Fraction of each movement's activation that also drives the other five
        patterns (co-contraction and mechanical coupling).
    anatomy_variability : float, default=0.25
        Spread between participants: log-normal s.d. of each bump's width and
        amplitude, and s.d. of its centre shift in units of the mean spacing of the
        bumps (``40 / 6`` taxels around, ``8 / 4`` rows along). The bracelet's
        rotation around the forearm is also drawn per participant (uniform).
    session_shift : float, default=0.5
        S.d. (taxels) of the bracelet's displacement between repetitions, drawn
        independently around (circular) and along the forearm.
    noise_counts : float, default=8.0
        S.d. of the white Gaussian sensor noise (counts), per taxel and frame.
    lag_s : float, default=0.3
        Delay (s) of the participant's activation behind the stimulus.
    response_tau_s : float, default=0.3
        Time constant (s) of the first-order response of the activation.

    Examples
    --------
    >>> from tme.datasets.tmg import TMGParameters
    >>> TMGParameters().crosstalk
    0.15
    >>> TMGParameters(noise_counts=0.0).noise_counts
    0.0
    """

    pattern_width: float = 3.0
    amplitude_counts: float = 1200.0
    baseline_counts: float = 600.0
    saturation: float = 2.0
    crosstalk: float = 0.15
    anatomy_variability: float = 0.25
    session_shift: float = 0.5
    noise_counts: float = 8.0
    lag_s: float = 0.3
    response_tau_s: float = 0.3

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if not np.isfinite(value) or value < 0:
                raise ValueError(f"{f.name} must be finite and >= 0; found {value!r}")
        if self.pattern_width == 0:
            raise ValueError("pattern_width must be > 0; found 0")


@dataclass
class Recording:
    """One participant's recording: raw frames and the stimulus they followed.

    Parameters
    ----------
    frames : ndarray of shape (n, 8, 40)
        Taxel values (float64). Simulated frames are raw 12-bit counts (integers
        in [0, 4095]); loaded ones are whatever the file holds.
    timestamps : ndarray of shape (n,)
        Sample times (s), strictly increasing.
    stimulus : ndarray of shape (n, 6)
        Requested activation of each movement (:data:`MOVEMENTS` order), in [0, 1].
    phase : ndarray of shape (n,)
        Phase label of each sample, one of :data:`PHASES` (str).
    movement : ndarray of shape (n,)
        Index (0..5) of the movement of the current cycle (int64).
    participant : int
        Participant identifier.
    rate_hz : float
        Sampling rate (Hz).

    Raises
    ------
    ValueError
        If the shapes disagree, a label is unknown or a value is out of range.

    Examples
    --------
    >>> from tme.datasets.tmg import simulate_participant
    >>> rec = simulate_participant(0, rate_hz=10.0, random_state=1)
    >>> rec.frames.shape, rec.stimulus.shape, len(rec)
    ((3600, 8, 40), (3600, 6), 3600)
    """

    frames: NDArray[np.float64]
    timestamps: NDArray[np.float64]
    stimulus: NDArray[np.float64]
    phase: NDArray[np.str_]
    movement: NDArray[np.int64]
    participant: int = 0
    rate_hz: float = 20.0

    def __post_init__(self) -> None:
        self.frames = np.asarray(self.frames, dtype=np.float64)
        self.timestamps = np.asarray(self.timestamps, dtype=np.float64)
        self.stimulus = np.asarray(self.stimulus, dtype=np.float64)
        self.phase = np.asarray(self.phase, dtype=str)
        self.movement = np.asarray(self.movement, dtype=np.int64)
        n = self.frames.shape[0] if self.frames.ndim else 0
        expected = {
            "frames": (n, N_ALONG, N_AROUND),
            "timestamps": (n,),
            "stimulus": (n, len(MOVEMENTS)),
            "phase": (n,),
            "movement": (n,),
        }
        for name, shape in expected.items():
            found = getattr(self, name).shape
            if found != shape:
                raise ValueError(f"{name} must have shape {shape}; found {found}")
        if n > 1 and not np.all(np.diff(self.timestamps) > 0):
            raise ValueError("timestamps must be strictly increasing")
        unknown = set(np.unique(self.phase).tolist()) - set(PHASES)
        if unknown:
            raise ValueError(
                f"phase labels must be in {PHASES}; found {sorted(unknown)}"
            )
        if n and (self.movement.min() < 0 or self.movement.max() >= len(MOVEMENTS)):
            raise ValueError(
                f"movement must be in 0..{len(MOVEMENTS) - 1}; found "
                f"{self.movement.min()}..{self.movement.max()}"
            )
        if not np.all(np.isfinite(self.stimulus)) or (
            n and (self.stimulus.min() < 0 or self.stimulus.max() > 1)
        ):
            raise ValueError("stimulus must be finite and in [0, 1]")
        if not (np.isfinite(self.rate_hz) and self.rate_hz > 0):
            raise ValueError(f"rate_hz must be > 0; found {self.rate_hz!r}")
        self.participant = int(self.participant)
        self.rate_hz = float(self.rate_hz)

    def __len__(self) -> int:
        return int(self.frames.shape[0])

    def __eq__(self, other: object) -> bool:
        # Arrays make the dataclass' generated __eq__ ambiguous; compare exactly.
        if not isinstance(other, Recording):
            return NotImplemented
        return (
            self.participant == other.participant
            and self.rate_hz == other.rate_hz
            and np.array_equal(self.frames, other.frames)
            and np.array_equal(self.timestamps, other.timestamps)
            and np.array_equal(self.stimulus, other.stimulus)
            and np.array_equal(self.phase, other.phase)
            and np.array_equal(self.movement, other.movement)
        )

    __hash__ = None  # type: ignore[assignment]  # mutable arrays: not hashable


def cycle_profile(
    t: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Stimulus level and phase index of one cycle at times ``t`` in the cycle.

    Parameters
    ----------
    t : ndarray
        Times (s) since the start of the cycle, in ``[0, CYCLE_S)``.

    Returns
    -------
    level : ndarray
        Requested activation in [0, 1]: a raised-cosine ramp up over 5 s, 1 for
        6 s, a ramp down over 5 s, 0 for 4 s.
    phase : ndarray of int
        Index into :data:`PHASES` (0 transition, 1 activation, 2 relaxation).

    Examples
    --------
    >>> import numpy as np
    >>> from tme.datasets.tmg import cycle_profile
    >>> level, phase = cycle_profile(np.array([0.0, 2.5, 8.0, 13.5, 18.0]))
    >>> level.round(3).tolist(), phase.tolist()
    ([0.0, 0.5, 1.0, 0.5, 0.0], [0, 0, 1, 0, 2])
    """
    t = np.asarray(t, dtype=np.float64)
    up_end = TRANSITION_S
    act_end = up_end + ACTIVATION_S
    down_end = act_end + TRANSITION_S
    level = np.zeros_like(t)
    phase = np.full(t.shape, 2, dtype=np.int64)
    up = (t >= 0) & (t < up_end)
    act = (t >= up_end) & (t < act_end)
    down = (t >= act_end) & (t < down_end)
    # Raised cosine: a smooth ramp with zero slope at both ends.
    level[up] = 0.5 * (1 - np.cos(np.pi * t[up] / TRANSITION_S))
    level[act] = 1.0
    level[down] = 0.5 * (1 + np.cos(np.pi * (t[down] - act_end) / TRANSITION_S))
    phase[up | down] = 0
    phase[act] = 1
    return level, phase


def _stimulus_at(t: NDArray[np.float64]) -> NDArray[np.float64]:
    """Stimulus (len(t), 6) of the full protocol at absolute times ``t`` (s)."""
    n_cycles = N_REPETITIONS * len(MOVEMENTS)
    cycle = np.floor(t / CYCLE_S).astype(np.int64)
    inside = (t >= 0) & (cycle < n_cycles)
    level, _ = cycle_profile(t - cycle * CYCLE_S)
    out = np.zeros((t.size, len(MOVEMENTS)))
    rows = np.flatnonzero(inside)
    out[rows, cycle[rows] % len(MOVEMENTS)] = level[rows]
    return out


def _rng(random_state: Any, participant: int) -> np.random.Generator:
    """Generator of one participant: seeds give independent streams per participant."""
    if isinstance(random_state, np.random.Generator):
        return random_state
    if isinstance(random_state, np.random.RandomState):
        random_state = int(random_state.randint(2**31 - 1))
    # Keying the stream by participant makes participant p the same whether it is
    # simulated alone or within a study with the same seed.
    return np.random.default_rng(
        np.random.SeedSequence(entropy=random_state, spawn_key=(participant,))
    )


def _bumps(
    centres: NDArray[np.float64], widths: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Unit-peak bumps on the torus, shape (len(centres), 8, 40).

    Around the forearm the Gaussian is wrapped (summed over the neighbouring turns)
    so that the bump is smooth and periodic across column 39 -> 0.
    """
    rows = np.arange(N_ALONG, dtype=np.float64)
    cols = np.arange(N_AROUND, dtype=np.float64)
    d_row = rows[None, :] - centres[:, 0:1]
    d_col = cols[None, :] - centres[:, 1:2]
    w = widths[:, None]
    along = np.exp(-0.5 * (d_row / w) ** 2)
    around = np.zeros_like(d_col)
    for k in (-1, 0, 1):
        around += np.exp(-0.5 * ((d_col + k * N_AROUND) / w) ** 2)
    return along[:, :, None] * around[:, None, :]


def simulate_participant(
    participant: int = 0,
    rate_hz: float = 20.0,
    random_state: Any = None,
    parameters: TMGParameters | None = None,
) -> Recording:
    """Simulate one virtual participant following the offline stimulus protocol.

    Parameters
    ----------
    participant : int, default=0
        Participant identifier (>= 0). With an integer ``random_state``, each
        identifier gets its own anatomy, reproducibly.
    rate_hz : float, default=20.0
        Sampling rate (Hz); samples are at ``t = i / rate_hz``, ``i = 0 .. n - 1``,
        with ``n = round(360 * rate_hz)``.
    random_state : int, numpy Generator or RandomState, or None, default=None
        Seed of the draws. An integer (or None, fresh entropy) is combined with
        ``participant``; a Generator is used as is.
    parameters : TMGParameters, optional
        Simulator parameters; the defaults of :class:`TMGParameters` if omitted.

    Returns
    -------
    Recording
        Raw frames (12-bit counts as float64), timestamps, stimulus, phase labels
        and the movement of each sample's cycle.

    Examples
    --------
    >>> import numpy as np
    >>> from tme.datasets.tmg import simulate_participant, PHASES
    >>> rec = simulate_participant(3, random_state=0)
    >>> rec.frames.shape, rec.participant, rec.rate_hz
    ((7200, 8, 40), 3, 20.0)
    >>> bool(rec.frames.min() >= 0 and rec.frames.max() <= 4095)
    True
    >>> bool(np.all(rec.frames == np.round(rec.frames)))
    True
    >>> sorted(set(rec.phase.tolist())) == sorted(PHASES)
    True
    """
    if isinstance(participant, bool) or not isinstance(participant, (int, np.integer)):
        raise ValueError(f"participant must be an integer; found {participant!r}")
    if participant < 0:
        raise ValueError(f"participant must be >= 0; found {participant}")
    if not (np.isfinite(rate_hz) and rate_hz > 0):
        raise ValueError(f"rate_hz must be > 0; found {rate_hz!r}")
    p = TMGParameters() if parameters is None else parameters
    rng = _rng(random_state, int(participant))
    n_mov = len(MOVEMENTS)
    n_cycles = N_REPETITIONS * n_mov
    n = round(n_cycles * CYCLE_S * rate_hz)
    if n < 2:
        raise ValueError(f"rate_hz too low: {n} samples; need at least 2")
    t = np.arange(n) / rate_hz

    # Protocol: ground truth and labels.
    cycle = np.minimum((t // CYCLE_S).astype(np.int64), n_cycles - 1)
    _, phase_idx = cycle_profile(t - cycle * CYCLE_S)
    stimulus = _stimulus_at(t)
    movement = cycle % n_mov
    repetition = cycle // n_mov

    # Participant anatomy: where and how strongly each movement presses.
    v = p.anatomy_variability
    rotation = rng.uniform(0, N_AROUND)
    spacing = np.array([N_ALONG / 4, N_AROUND / n_mov])
    centres = _NOMINAL_CENTRES + rng.normal(0, v, (n_mov, 2)) * spacing
    centres[:, 1] += rotation
    centres[:, 0] = np.clip(centres[:, 0], 0, N_ALONG - 1)
    widths = p.pattern_width * np.exp(rng.normal(0, v, n_mov))
    amplitudes = p.amplitude_counts * np.exp(rng.normal(0, v, n_mov))
    # Static strap pressure: smooth over the torus (a few random wide bumps).
    base_centres = np.column_stack(
        [rng.uniform(0, N_ALONG - 1, 4), rng.uniform(0, N_AROUND, 4)]
    )
    base_bumps = _bumps(base_centres, np.full(4, 2 * p.pattern_width))
    base_var = np.tensordot(rng.normal(0, 1, 4), base_bumps, axes=1)
    base_var /= max(float(base_var.std()), 1e-12)
    baseline = p.baseline_counts * (1 + base_var / 4)

    # Patterns per repetition: the bracelet shifts a little between sessions.
    patterns = np.empty((N_REPETITIONS, n_mov, N_ALONG * N_AROUND))
    for r in range(N_REPETITIONS):
        shift = rng.normal(0, p.session_shift, 2)
        bumps = _bumps(centres + shift, widths) * amplitudes[:, None, None]
        patterns[r] = bumps.reshape(n_mov, -1)

    # Participant's activation: delayed stimulus through a first-order response.
    activation = _stimulus_at(t - p.lag_s)
    if p.response_tau_s > 0:
        alpha = 1 - np.exp(-1 / (rate_hz * p.response_tau_s))
        activation = signal.lfilter([alpha], [1, -(1 - alpha)], activation, axis=0)
    drive = activation + p.crosstalk * (
        activation.sum(axis=1, keepdims=True) - activation
    )
    if p.saturation > 0:
        response = np.tanh(p.saturation * drive) / np.tanh(p.saturation)
    else:
        response = drive

    pressure = np.empty((n, N_ALONG * N_AROUND))
    for r in range(N_REPETITIONS):
        rows = repetition == r
        pressure[rows] = response[rows] @ patterns[r]
    pressure += baseline.reshape(1, -1)
    if p.noise_counts > 0:
        pressure += rng.normal(0, p.noise_counts, pressure.shape)
    frames = np.clip(np.round(pressure), 0, ADC_MAX)

    return Recording(
        frames=frames.reshape(n, N_ALONG, N_AROUND),
        timestamps=t,
        stimulus=stimulus,
        phase=np.asarray(PHASES)[phase_idx],
        movement=movement,
        participant=int(participant),
        rate_hz=float(rate_hz),
    )


def simulate_study(
    n_participants: int = 9,
    rate_hz: float = 20.0,
    random_state: Any = None,
    parameters: TMGParameters | None = None,
) -> list[Recording]:
    """Simulate a study: participants ``0 .. n_participants - 1``.

    Parameters
    ----------
    n_participants : int, default=9
        Number of virtual participants (the paper's data set has 9).
    rate_hz : float, default=20.0
        Sampling rate (Hz).
    random_state : int, numpy Generator or RandomState, or None, default=None
        Seed; with an integer, participant ``p`` equals
        ``simulate_participant(p, rate_hz, random_state)``.
    parameters : TMGParameters, optional
        Simulator parameters shared by all participants.

    Returns
    -------
    list of Recording

    Examples
    --------
    >>> from tme.datasets.tmg import simulate_study
    >>> study = simulate_study(2, rate_hz=5.0, random_state=0)
    >>> [rec.participant for rec in study], len(study[0])
    ([0, 1], 1800)
    """
    if isinstance(n_participants, bool) or not isinstance(
        n_participants, (int, np.integer)
    ):
        raise ValueError(f"n_participants must be an integer; found {n_participants!r}")
    if n_participants < 1:
        raise ValueError(f"n_participants must be >= 1; found {n_participants}")
    if random_state is None:
        # One fresh entropy for the whole study, keyed by participant as for seeds.
        random_state = int(np.random.SeedSequence().entropy)  # type: ignore[arg-type]
    return [
        simulate_participant(p, rate_hz, random_state, parameters)
        for p in range(int(n_participants))
    ]


def preprocess(
    recording: Recording,
    cutoff_hz: float | None = 1.0,
    center: bool = True,
) -> NDArray[np.float64]:
    """Low-pass filter and centre the frames, as in the paper's pipeline.

    The filter is a first-order Butterworth low-pass (``scipy.signal.butter``),
    applied causally with ``scipy.signal.lfilter`` as an online pipeline would.
    Its state starts at the steady state of the first frame, so the output does
    not begin with a transient from 0 to the strap's baseline (an assumption:
    the real pipeline's start-up is not documented in our sources). Centring
    subtracts each taxel's mean over the recording.

    Parameters
    ----------
    recording : Recording
        The recording; its ``rate_hz`` sets the filter's sampling rate.
    cutoff_hz : float or None, default=1.0
        Cut-off frequency (Hz); None skips the filter. Must be below the Nyquist
        frequency ``rate_hz / 2``.
    center : bool, default=True
        Subtract each taxel's mean.

    Returns
    -------
    ndarray of shape (n, 8, 40)

    Examples
    --------
    >>> import numpy as np
    >>> from tme.datasets.tmg import preprocess, simulate_participant
    >>> rec = simulate_participant(0, rate_hz=10.0, random_state=0)
    >>> X = preprocess(rec)
    >>> X.shape, bool(np.allclose(X.mean(axis=0), 0))
    ((3600, 8, 40), True)
    """
    x = recording.frames.reshape(len(recording), -1)
    if cutoff_hz is not None:
        nyquist = recording.rate_hz / 2
        if not (0 < cutoff_hz < nyquist):
            raise ValueError(
                f"cutoff_hz must be in (0, {nyquist}) at rate {recording.rate_hz} Hz; "
                f"found {cutoff_hz!r}"
            )
        b, a = signal.butter(1, cutoff_hz, btype="low", fs=recording.rate_hz)
        if len(x):
            zi = signal.lfilter_zi(b, a)[:, None] * x[0][None, :]
            x, _ = signal.lfilter(b, a, x, axis=0, zi=zi)
    else:
        x = x.copy()
    if center and len(x):
        x = x - x.mean(axis=0, keepdims=True)
    return x.reshape(recording.frames.shape)


def train_test_split(
    recording: Recording,
    cutoff_hz: float | None = 1.0,
) -> tuple[
    NDArray[np.float64],
    NDArray[np.float64],
    NDArray[np.int64],
    NDArray[np.float64],
    NDArray[np.float64],
]:
    """Split a recording as in the paper: train on rest and full activation.

    The frames are preprocessed (:func:`preprocess`) on the whole recording first,
    then split: the training set holds the samples of the activation and
    relaxation phases (stimulus 1 or 0), the test set the transitions.

    Parameters
    ----------
    recording : Recording
        The recording.
    cutoff_hz : float or None, default=1.0
        Low-pass cut-off passed to :func:`preprocess`.

    Returns
    -------
    X_train : ndarray of shape (n_train, 8, 40)
    Y_train : ndarray of shape (n_train, 6)
        Stimulus of the training samples.
    labels_train : ndarray of shape (n_train,)
        Movement (expert) of each training sample's cycle; relaxation samples
        carry the movement of the cycle they end.
    X_test : ndarray of shape (n_test, 8, 40)
    Y_test : ndarray of shape (n_test, 6)

    Examples
    --------
    >>> from tme.datasets.tmg import simulate_participant, train_test_split
    >>> rec = simulate_participant(0, rate_hz=10.0, random_state=0)
    >>> X_tr, Y_tr, lab, X_te, Y_te = train_test_split(rec)
    >>> X_tr.shape, X_te.shape   # 10 s of 20 s per cycle in each
    ((1800, 8, 40), (1800, 8, 40))
    >>> sorted(set(Y_tr.ravel().tolist()))
    [0.0, 1.0]
    """
    x = preprocess(recording, cutoff_hz=cutoff_hz)
    train = recording.phase != "transition"
    test = ~train
    return (
        x[train],
        recording.stimulus[train],
        recording.movement[train],
        x[test],
        recording.stimulus[test],
    )
