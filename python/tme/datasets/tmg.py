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
follows this profile; the other five stay at 0. This is :data:`OFFLINE_PROTOCOL`.

The teleoperation study of the paper trains on a second movement set,
:data:`TELEOP_MOVEMENTS` (wrist flexion, wrist extension, power grasp, fingers
extension), with 2 s transitions: :data:`TELEOP_PROTOCOL` (14 s per cycle, 168 s per
recording). Any :class:`Protocol` can be simulated.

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

The participant's forearm under the bracelet (patterns, baseline, crosstalk,
saturation, noise) is an :class:`Anatomy`. Its forward model
(:meth:`Anatomy.frames`) turns **any** activation trajectory into frames, one frame
at a time or in blocks, e.g. in a closed control loop; :func:`simulate_participant`
is this forward model fed with the protocol's activations.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, fields
from functools import cached_property
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import signal

__all__ = [
    "CYCLE_S",
    "MOVEMENTS",
    "NOMINAL_CENTRES",
    "N_ALONG",
    "N_AROUND",
    "N_REPETITIONS",
    "OFFLINE_PROTOCOL",
    "PHASES",
    "TELEOP_MOVEMENTS",
    "TELEOP_PROTOCOL",
    "Anatomy",
    "Protocol",
    "Recording",
    "TMGParameters",
    "cycle_profile",
    "lowpass",
    "participant_activation",
    "preprocess",
    "simulate_participant",
    "simulate_recording",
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
#: Movements of the teleoperation study (docs/sources.md#teleoperation), in the
#: order of the stimulus columns and of the model outputs: wrist flexion / extension
#: drive the arm forward / backward, power grasp / fingers extension close / open
#: the hand.
TELEOP_MOVEMENTS = (
    "wrist_flexion",
    "wrist_extension",
    "power_grasp",
    "fingers_extension",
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

#: Nominal pattern centre (row along, column around) of every known movement.
#: Illustrative placement only: the offline six are spread around the circumference
#: and along the forearm so that they overlap partly, as muscle groups do; no anatomy
#: is claimed. The two hand movements of the teleoperation set sit 2 rows distal of
#: the wrist movement on the same side of the forearm and 5 columns towards the other
#: side: the finger flexors share the flexor (volar) side with the wrist flexors, the
#: finger extensors the extensor (dorsal) side with the wrist extensors (assumed;
#: symmetric, so neither direction of the arm is favoured by construction).
NOMINAL_CENTRES: dict[str, tuple[float, float]] = {
    "wrist_flexion": (2.5, 6.0),
    "wrist_extension": (2.5, 26.0),
    "wrist_supination": (1.5, 16.0),
    "thumb_flexion": (5.0, 10.0),
    "index_flexion": (4.5, 2.0),
    "little_finger_flexion": (4.0, 34.0),
    "power_grasp": (4.5, 11.0),
    "fingers_extension": (4.5, 21.0),
}
# Mean spacing of the offline six bumps (rows along, columns around): the unit of the
# participant's centre shifts (``anatomy_variability``) for every movement set.
_CENTRE_SPACING = np.array([N_ALONG / 4, N_AROUND / len(MOVEMENTS)])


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
        Fraction of each movement's activation that also drives the other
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


@dataclass(frozen=True)
class Protocol:
    """A stimulus protocol: a movement sequence of cycles, repeated.

    One cycle per movement, in the order of ``movements``: a raised-cosine ramp
    0 -> 1 (``transition_s``), ``activation_s`` at 1, a ramp 1 -> 0 and
    ``relaxation_s`` at 0. The sequence is repeated ``n_repetitions`` times.

    Parameters
    ----------
    movements : tuple of str
        Movement names, one stimulus column (and one model output) each; every name
        must be a key of :data:`NOMINAL_CENTRES`.
    transition_s, activation_s, relaxation_s : float
        Phase durations (s), > 0.
    n_repetitions : int, default=3
        Repetitions of the sequence (the paper: 3).

    Examples
    --------
    >>> from tme.datasets.tmg import OFFLINE_PROTOCOL, TELEOP_PROTOCOL
    >>> OFFLINE_PROTOCOL.cycle_s, OFFLINE_PROTOCOL.duration_s
    (20.0, 360.0)
    >>> TELEOP_PROTOCOL.movements[2], TELEOP_PROTOCOL.cycle_s
    ('power_grasp', 14.0)
    """

    movements: tuple[str, ...]
    transition_s: float
    activation_s: float
    relaxation_s: float
    n_repetitions: int = 3

    def __post_init__(self) -> None:
        movements = tuple(self.movements)
        object.__setattr__(self, "movements", movements)
        unknown = [m for m in movements if m not in NOMINAL_CENTRES]
        if not movements or unknown or len(set(movements)) != len(movements):
            raise ValueError(
                "movements must be distinct names from "
                f"{tuple(NOMINAL_CENTRES)}; found {movements!r}"
            )
        for name in ("transition_s", "activation_s", "relaxation_s"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be > 0; found {value!r}")
        n = self.n_repetitions
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise ValueError(f"n_repetitions must be an integer >= 1; found {n!r}")

    @property
    def cycle_s(self) -> float:
        """Duration of one cycle (s)."""
        return 2 * self.transition_s + self.activation_s + self.relaxation_s

    @property
    def n_cycles(self) -> int:
        """Cycles of a recording (movements x repetitions)."""
        return int(self.n_repetitions) * len(self.movements)

    @property
    def duration_s(self) -> float:
        """Duration of a recording (s)."""
        return self.n_cycles * self.cycle_s

    def profile(
        self, t: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
        """Stimulus level and phase index at times ``t`` (s) in one cycle.

        See :func:`cycle_profile`, which is this method of
        :data:`OFFLINE_PROTOCOL`.
        """
        t = np.asarray(t, dtype=np.float64)
        up_end = self.transition_s
        act_end = up_end + self.activation_s
        down_end = act_end + self.transition_s
        level = np.zeros_like(t)
        phase = np.full(t.shape, 2, dtype=np.int64)
        up = (t >= 0) & (t < up_end)
        act = (t >= up_end) & (t < act_end)
        down = (t >= act_end) & (t < down_end)
        # Raised cosine: a smooth ramp with zero slope at both ends.
        level[up] = 0.5 * (1 - np.cos(np.pi * t[up] / self.transition_s))
        level[act] = 1.0
        level[down] = 0.5 * (
            1 + np.cos(np.pi * (t[down] - act_end) / self.transition_s)
        )
        phase[up | down] = 0
        phase[act] = 1
        return level, phase

    def stimulus(self, t: NDArray[np.float64]) -> NDArray[np.float64]:
        """Stimulus ``(len(t), n_movements)`` at absolute times ``t`` (s); 0 outside
        the recording.

        Examples
        --------
        >>> import numpy as np
        >>> from tme.datasets.tmg import TELEOP_PROTOCOL
        >>> TELEOP_PROTOCOL.stimulus(np.array([5.0, 19.0, -1.0])).tolist()
        [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0]]
        """
        t = np.asarray(t, dtype=np.float64)
        n_mov = len(self.movements)
        cycle = np.floor(t / self.cycle_s).astype(np.int64)
        inside = (t >= 0) & (cycle < self.n_cycles)
        level, _ = self.profile(t - cycle * self.cycle_s)
        out = np.zeros((t.size, n_mov))
        rows = np.flatnonzero(inside)
        out[rows, cycle[rows] % n_mov] = level[rows]
        return out


#: The offline data set's protocol: the six :data:`MOVEMENTS`, 5 s transitions.
OFFLINE_PROTOCOL = Protocol(
    MOVEMENTS, TRANSITION_S, ACTIVATION_S, RELAXATION_S, N_REPETITIONS
)
#: The teleoperation training protocol (docs/sources.md#teleoperation): the four
#: :data:`TELEOP_MOVEMENTS`, 2 s transitions, 6 s activation, 4 s relaxation.
TELEOP_PROTOCOL = Protocol(TELEOP_MOVEMENTS, 2.0, ACTIVATION_S, RELAXATION_S, 3)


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
        Index (0..5) of the movement of the current cycle (int64), into
        ``movements``.
    participant : int
        Participant identifier.
    rate_hz : float
        Sampling rate (Hz).
    movements : tuple of str, default=MOVEMENTS
        Names of the stimulus columns; :data:`TELEOP_MOVEMENTS` for the
        teleoperation protocol. ``stimulus`` has one column per name.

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
    movements: tuple[str, ...] = field(default=MOVEMENTS)

    def __post_init__(self) -> None:
        self.movements = tuple(str(m) for m in self.movements)
        if not self.movements or len(set(self.movements)) != len(self.movements):
            raise ValueError(
                f"movements must be distinct names; found {self.movements!r}"
            )
        self.frames = np.asarray(self.frames, dtype=np.float64)
        self.timestamps = np.asarray(self.timestamps, dtype=np.float64)
        self.stimulus = np.asarray(self.stimulus, dtype=np.float64)
        self.phase = np.asarray(self.phase, dtype=str)
        self.movement = np.asarray(self.movement, dtype=np.int64)
        n = self.frames.shape[0] if self.frames.ndim else 0
        expected = {
            "frames": (n, N_ALONG, N_AROUND),
            "timestamps": (n,),
            "stimulus": (n, len(self.movements)),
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
        n_mov = len(self.movements)
        if n and (self.movement.min() < 0 or self.movement.max() >= n_mov):
            raise ValueError(
                f"movement must be in 0..{n_mov - 1}; found "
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
            and self.movements == other.movements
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
    return OFFLINE_PROTOCOL.profile(t)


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


def _check_participant(participant: Any) -> int:
    if isinstance(participant, bool) or not isinstance(participant, (int, np.integer)):
        raise ValueError(f"participant must be an integer; found {participant!r}")
    if participant < 0:
        raise ValueError(f"participant must be >= 0; found {participant}")
    return int(participant)


def _check_rate(rate_hz: Any) -> float:
    if not (np.isfinite(rate_hz) and rate_hz > 0):
        raise ValueError(f"rate_hz must be > 0; found {rate_hz!r}")
    return float(rate_hz)


@dataclass(frozen=True, eq=False)
class Anatomy:
    """One participant's forearm under the bracelet: the forward model of the frames.

    Holds what :func:`simulate_participant` draws per participant (one pressure
    pattern per movement, the strap's baseline) and applies the physics of the
    module docstring to any activation: crosstalk, saturation, sensor noise and
    12-bit quantisation. Build one with :meth:`draw`; move the bracelet with
    :meth:`shifted`.

    Parameters
    ----------
    movements : tuple of str
        Movement of each pattern (the columns of an activation).
    centres : ndarray of shape (n_movements, 2)
        Bump centres (row along, column around; taxels), bracelet rotation and
        displacement included.
    widths : ndarray of shape (n_movements,)
        Bump standard deviations (taxels).
    amplitudes : ndarray of shape (n_movements,)
        Bump peaks (counts) at full activation.
    baseline : ndarray of shape (8, 40)
        Static strap pressure (counts).
    parameters : TMGParameters
        Crosstalk, saturation and noise (and the rest of the simulator's settings).
    participant : int, default=0
        Identifier, for the recordings made with this anatomy.

    Examples
    --------
    >>> import numpy as np
    >>> from tme.datasets.tmg import TELEOP_MOVEMENTS, Anatomy
    >>> anatomy = Anatomy.draw(0, random_state=0, movements=TELEOP_MOVEMENTS)
    >>> anatomy.patterns.shape
    (4, 8, 40)
    >>> rest = anatomy.frames(np.zeros(4))          # one frame, no noise
    >>> grasp = anatomy.frames(np.array([0.0, 0.0, 1.0, 0.0]))
    >>> rest.shape, bool(np.all(grasp >= rest)), bool(grasp.max() > rest.max())
    ((8, 40), True, True)
    >>> rng = np.random.default_rng(1)
    >>> anatomy.frames(np.zeros((5, 4)), random_state=rng).shape  # a noisy block
    (5, 8, 40)
    """

    movements: tuple[str, ...]
    centres: NDArray[np.float64]
    widths: NDArray[np.float64]
    amplitudes: NDArray[np.float64]
    baseline: NDArray[np.float64]
    parameters: TMGParameters = field(default_factory=TMGParameters)
    participant: int = 0

    def __post_init__(self) -> None:
        m = len(self.movements)
        expected = {
            "centres": (m, 2),
            "widths": (m,),
            "amplitudes": (m,),
            "baseline": (N_ALONG, N_AROUND),
        }
        for name, shape in expected.items():
            value = np.asarray(getattr(self, name), dtype=np.float64)
            if value.shape != shape or not np.all(np.isfinite(value)):
                raise ValueError(
                    f"{name} must be a finite array of shape {shape}; found "
                    f"{value.shape}"
                )
            object.__setattr__(self, name, value)
        if not np.all(self.widths > 0):
            raise ValueError("widths must be > 0")
        object.__setattr__(self, "movements", tuple(self.movements))

    @classmethod
    def draw(
        cls,
        participant: int = 0,
        random_state: Any = None,
        parameters: TMGParameters | None = None,
        movements: Sequence[str] = MOVEMENTS,
    ) -> Anatomy:
        """Draw a participant's anatomy (what :func:`simulate_participant` draws).

        Parameters
        ----------
        participant : int, default=0
            Identifier (>= 0); with an integer ``random_state`` it keys the stream
            (``SeedSequence(random_state, spawn_key=(participant,))``).
        random_state : int, numpy Generator or RandomState, or None, default=None
            Seed; a Generator is used as is (and advanced).
        parameters : TMGParameters, optional
            Simulator parameters (defaults if omitted).
        movements : sequence of str, default=MOVEMENTS
            Movements, one pattern each, nominally at :data:`NOMINAL_CENTRES`.

        Returns
        -------
        Anatomy

        Examples
        --------
        >>> from tme.datasets.tmg import Anatomy
        >>> a = Anatomy.draw(2, random_state=0)
        >>> b = Anatomy.draw(2, random_state=0)
        >>> bool((a.centres == b.centres).all()), a.movements[0]
        (True, 'wrist_flexion')
        """
        participant = _check_participant(participant)
        movements = tuple(movements)
        unknown = [m for m in movements if m not in NOMINAL_CENTRES]
        if not movements or unknown or len(set(movements)) != len(movements):
            raise ValueError(
                f"movements must be distinct names from {tuple(NOMINAL_CENTRES)}; "
                f"found {movements!r}"
            )
        p = TMGParameters() if parameters is None else parameters
        rng = _rng(random_state, participant)
        n_mov = len(movements)
        nominal = np.array([NOMINAL_CENTRES[m] for m in movements])
        # The order of the draws is part of the seeding contract: recordings of the
        # offline protocol must not change for a given seed.
        v = p.anatomy_variability
        rotation = rng.uniform(0, N_AROUND)
        centres = nominal + rng.normal(0, v, (n_mov, 2)) * _CENTRE_SPACING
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
        return cls(movements, centres, widths, amplitudes, baseline, p, participant)

    def shifted(self, shift: Sequence[float] | NDArray[np.float64]) -> Anatomy:
        """The same forearm with the bracelet displaced by ``shift`` taxels.

        Parameters
        ----------
        shift : (float, float)
            Displacement along (rows) and around (columns, circular) the forearm.

        Returns
        -------
        Anatomy
            Same baseline (the strap's own pressure), bumps moved by ``shift``.
        """
        shift = np.asarray(shift, dtype=np.float64)
        if shift.shape != (2,) or not np.all(np.isfinite(shift)):
            raise ValueError(f"shift must be 2 finite numbers; found {shift!r}")
        return Anatomy(
            self.movements,
            self.centres + shift,
            self.widths,
            self.amplitudes,
            self.baseline,
            self.parameters,
            self.participant,
        )

    @cached_property
    def _flat_patterns(self) -> NDArray[np.float64]:
        bumps = _bumps(self.centres, self.widths) * self.amplitudes[:, None, None]
        return bumps.reshape(len(self.movements), -1)

    @cached_property
    def _flat_baseline(self) -> NDArray[np.float64]:
        return self.baseline.reshape(1, -1)

    @property
    def patterns(self) -> NDArray[np.float64]:
        """Pressure rise of each movement at full drive, shape (n_movements, 8, 40)."""
        return self._flat_patterns.reshape(-1, N_ALONG, N_AROUND).copy()

    def response(self, activation: NDArray[np.float64]) -> NDArray[np.float64]:
        """Pattern drives after crosstalk and saturation, same shape as
        ``activation`` (..., n_movements)."""
        p = self.parameters
        a = np.asarray(activation, dtype=np.float64)
        drive = a + p.crosstalk * (a.sum(axis=-1, keepdims=True) - a)
        if p.saturation > 0:
            return np.tanh(p.saturation * drive) / np.tanh(p.saturation)
        return drive

    def frames(
        self,
        activation: NDArray[np.float64],
        random_state: np.random.Generator | None = None,
    ) -> NDArray[np.float64]:
        """Frames for muscle activations: the forward model of the bracelet.

        Parameters
        ----------
        activation : array of shape (n_movements,) or (n, n_movements)
            Activation of each movement (0 rest, 1 full), one frame or a block.
        random_state : numpy Generator, optional
            Source of the sensor noise (``noise_counts``); None gives noise-free
            (but still quantised) frames. Frames drawn one at a time from a
            Generator equal the same frames drawn as one block.

        Returns
        -------
        ndarray of shape (8, 40) or (n, 8, 40)
            12-bit counts (float64 integers in [0, 4095]).
        """
        a = np.asarray(activation, dtype=np.float64)
        m = len(self.movements)
        if a.ndim not in (1, 2) or a.shape[-1] != m:
            raise ValueError(
                f"activation must have shape ({m},) or (n, {m}); found {a.shape}"
            )
        single = a.ndim == 1
        a2 = a[None, :] if single else a
        # Same operations, in the same order, as the original simulator: the
        # offline recordings stay bit-identical for a seed.
        pressure = self.response(a2) @ self._flat_patterns
        pressure += self._flat_baseline
        noise = self.parameters.noise_counts
        if random_state is not None and noise > 0:
            pressure += random_state.normal(0, noise, pressure.shape)
        frames = np.clip(np.round(pressure), 0, ADC_MAX)
        shape = (N_ALONG, N_AROUND) if single else (len(a2), N_ALONG, N_AROUND)
        return frames.reshape(shape)


def participant_activation(
    protocol: Protocol,
    timestamps: NDArray[np.float64],
    rate_hz: float,
    parameters: TMGParameters | None = None,
) -> NDArray[np.float64]:
    """The participant's muscle activation while following a protocol's stimulus.

    The stimulus delayed by ``lag_s``, through a first-order response of time
    constant ``response_tau_s`` (discretised at ``rate_hz``, starting at rest).

    Parameters
    ----------
    protocol : Protocol
    timestamps : ndarray of shape (n,)
        Sample times (s), evenly spaced at ``rate_hz`` from 0.
    rate_hz : float
    parameters : TMGParameters, optional

    Returns
    -------
    ndarray of shape (n, n_movements)

    Examples
    --------
    >>> import numpy as np
    >>> from tme.datasets.tmg import TELEOP_PROTOCOL, participant_activation
    >>> t = np.arange(0, 14, 0.1)
    >>> a = participant_activation(TELEOP_PROTOCOL, t, 10.0)
    >>> a.shape, float(a[0, 0]), bool(0.95 < a[60, 0] <= 1.0)
    ((140, 4), 0.0, True)
    """
    p = TMGParameters() if parameters is None else parameters
    activation = protocol.stimulus(np.asarray(timestamps) - p.lag_s)
    if p.response_tau_s > 0:
        alpha = 1 - np.exp(-1 / (rate_hz * p.response_tau_s))
        activation = signal.lfilter([alpha], [1, -(1 - alpha)], activation, axis=0)
    return activation


def simulate_recording(
    anatomy: Anatomy,
    protocol: Protocol,
    rate_hz: float = 20.0,
    random_state: Any = None,
    shifts: NDArray[np.float64] | None = None,
) -> Recording:
    """Record one participant (an :class:`Anatomy`) following a protocol.

    Parameters
    ----------
    anatomy : Anatomy
        The participant; its movements must be the protocol's.
    protocol : Protocol
    rate_hz : float, default=20.0
        Sampling rate (Hz); ``n = round(protocol.duration_s * rate_hz)`` samples.
    random_state : int, numpy Generator or RandomState, or None, default=None
        Source of the session shifts (if not given) and of the sensor noise; an
        integer is keyed by ``anatomy.participant`` as in :func:`simulate_participant`.
    shifts : ndarray of shape (n_repetitions, 2), optional
        Bracelet displacement (taxels, along and around) in each repetition; drawn
        from N(0, ``session_shift``) per axis if omitted.

    Returns
    -------
    Recording
        With ``movements = protocol.movements``.

    Examples
    --------
    >>> import numpy as np
    >>> from tme.datasets.tmg import Anatomy, TELEOP_PROTOCOL, simulate_recording
    >>> rng = np.random.default_rng(0)
    >>> anatomy = Anatomy.draw(0, rng, movements=TELEOP_PROTOCOL.movements)
    >>> rec = simulate_recording(anatomy, TELEOP_PROTOCOL, 10.0, rng)
    >>> rec.frames.shape, rec.movements[3], len(rec) / rec.rate_hz
    ((1680, 8, 40), 'fingers_extension', 168.0)
    """
    if anatomy.movements != protocol.movements:
        raise ValueError(
            f"the anatomy's movements {anatomy.movements} differ from the "
            f"protocol's {protocol.movements}"
        )
    rate_hz = _check_rate(rate_hz)
    rng = _rng(random_state, anatomy.participant)
    p = anatomy.parameters
    n_mov = len(protocol.movements)
    n_cycles = protocol.n_cycles
    n_rep = int(protocol.n_repetitions)
    n = round(n_cycles * protocol.cycle_s * rate_hz)
    if n < 2:
        raise ValueError(f"rate_hz too low: {n} samples; need at least 2")
    t = np.arange(n) / rate_hz

    # Protocol: ground truth and labels.
    cycle = np.minimum((t // protocol.cycle_s).astype(np.int64), n_cycles - 1)
    _, phase_idx = protocol.profile(t - cycle * protocol.cycle_s)
    stimulus = protocol.stimulus(t)
    movement = cycle % n_mov
    repetition = cycle // n_mov

    # The bracelet shifts a little between sessions (repetitions).
    if shifts is None:
        shifts = np.array([rng.normal(0, p.session_shift, 2) for _ in range(n_rep)])
    shifts = np.asarray(shifts, dtype=np.float64)
    if shifts.shape != (n_rep, 2):
        raise ValueError(f"shifts must have shape ({n_rep}, 2); found {shifts.shape}")

    activation = participant_activation(protocol, t, rate_hz, p)
    frames = np.empty((n, N_ALONG, N_AROUND))
    # Repetitions are contiguous in time, so the noise drawn block by block is the
    # noise of one draw for the whole recording.
    for r in range(n_rep):
        rows = repetition == r
        frames[rows] = anatomy.shifted(shifts[r]).frames(activation[rows], rng)

    return Recording(
        frames=frames,
        timestamps=t,
        stimulus=stimulus,
        phase=np.asarray(PHASES)[phase_idx],
        movement=movement,
        participant=int(anatomy.participant),
        rate_hz=float(rate_hz),
        movements=protocol.movements,
    )


def simulate_participant(
    participant: int = 0,
    rate_hz: float = 20.0,
    random_state: Any = None,
    parameters: TMGParameters | None = None,
    protocol: Protocol | None = None,
) -> Recording:
    """Simulate one virtual participant following a stimulus protocol.

    Draws the participant's :class:`Anatomy` and records it with
    :func:`simulate_recording`, both from the participant's random stream.

    Parameters
    ----------
    participant : int, default=0
        Participant identifier (>= 0). With an integer ``random_state``, each
        identifier gets its own anatomy, reproducibly.
    rate_hz : float, default=20.0
        Sampling rate (Hz); samples are at ``t = i / rate_hz``, ``i = 0 .. n - 1``,
        with ``n = round(protocol.duration_s * rate_hz)`` (360 s offline).
    random_state : int, numpy Generator or RandomState, or None, default=None
        Seed of the draws. An integer (or None, fresh entropy) is combined with
        ``participant``; a Generator is used as is.
    parameters : TMGParameters, optional
        Simulator parameters; the defaults of :class:`TMGParameters` if omitted.
    protocol : Protocol, optional
        :data:`OFFLINE_PROTOCOL` (the six movements, 5 s transitions) if omitted;
        :data:`TELEOP_PROTOCOL` for the teleoperation training session.

    Returns
    -------
    Recording
        Raw frames (12-bit counts as float64), timestamps, stimulus, phase labels
        and the movement of each sample's cycle.

    Examples
    --------
    >>> import numpy as np
    >>> from tme.datasets.tmg import simulate_participant, PHASES, TELEOP_PROTOCOL
    >>> rec = simulate_participant(3, random_state=0)
    >>> rec.frames.shape, rec.participant, rec.rate_hz
    ((7200, 8, 40), 3, 20.0)
    >>> bool(rec.frames.min() >= 0 and rec.frames.max() <= 4095)
    True
    >>> bool(np.all(rec.frames == np.round(rec.frames)))
    True
    >>> sorted(set(rec.phase.tolist())) == sorted(PHASES)
    True
    >>> simulate_participant(3, 10.0, 0, protocol=TELEOP_PROTOCOL).stimulus.shape
    (1680, 4)
    """
    participant = _check_participant(participant)
    rate_hz = _check_rate(rate_hz)
    protocol = OFFLINE_PROTOCOL if protocol is None else protocol
    rng = _rng(random_state, participant)
    anatomy = Anatomy.draw(participant, rng, parameters, protocol.movements)
    return simulate_recording(anatomy, protocol, rate_hz, rng)


def simulate_study(
    n_participants: int = 9,
    rate_hz: float = 20.0,
    random_state: Any = None,
    parameters: TMGParameters | None = None,
    protocol: Protocol | None = None,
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
    protocol : Protocol, optional
        :data:`OFFLINE_PROTOCOL` if omitted.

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
        simulate_participant(p, rate_hz, random_state, parameters, protocol)
        for p in range(int(n_participants))
    ]


def lowpass(
    x: NDArray[np.float64], rate_hz: float, cutoff_hz: float = 1.0
) -> NDArray[np.float64]:
    """The pipeline's filter: a causal first-order Butterworth low-pass along axis 0.

    ``scipy.signal.butter(1, cutoff_hz, fs=rate_hz)`` applied with
    ``scipy.signal.lfilter``, its state starting at the steady state of ``x[0]``
    (a constant signal passes unchanged). ``tme.control`` runs the same filter
    online.

    Parameters
    ----------
    x : ndarray of shape (n, ...)
        Samples in time order.
    rate_hz : float
        Sampling rate (Hz).
    cutoff_hz : float, default=1.0
        Cut-off frequency (Hz), in (0, rate_hz / 2).

    Returns
    -------
    ndarray of the shape of ``x``

    Examples
    --------
    >>> import numpy as np
    >>> from tme.datasets.tmg import lowpass
    >>> y = lowpass(np.r_[np.zeros(5), np.ones(200)], rate_hz=20.0)
    >>> float(y[4]), bool(0.1 < y[5] < 0.2), round(float(y[-1]), 6)
    (0.0, True, 1.0)
    """
    x = np.asarray(x, dtype=np.float64)
    nyquist = rate_hz / 2
    if not (0 < cutoff_hz < nyquist):
        raise ValueError(
            f"cutoff_hz must be in (0, {nyquist}) at rate {rate_hz} Hz; "
            f"found {cutoff_hz!r}"
        )
    b, a = signal.butter(1, cutoff_hz, btype="low", fs=rate_hz)
    if not len(x):
        return x.copy()
    zi = signal.lfilter_zi(b, a).reshape((-1,) + (1,) * (x.ndim - 1)) * x[0][None]
    y, _ = signal.lfilter(b, a, x, axis=0, zi=zi)
    return y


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
        x = lowpass(x, recording.rate_hz, cutoff_hz)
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
