"""Simulated recordings: a participant's muscle activation following a protocol, fed
to an anatomy's forward model; one participant, or a whole study, from one seed."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..checks import check_participant, check_rate, is_integer
from ..seeding import participant_rng
from .anatomy import Anatomy
from .bracelet import N_ALONG, N_AROUND
from .effort import effort_activation, first_order_response
from .parameters import TMGParameters
from .protocol import OFFLINE_PROTOCOL, PHASES, Protocol
from .recording import Recording
from .streams import mechanism_rng, mechanism_seed

__all__ = [
    "draw_participant",
    "participant_activation",
    "simulate_participant",
    "simulate_recording",
    "simulate_study",
]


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
    activation = first_order_response(
        protocol.stimulus(np.asarray(timestamps) - p.lag_s), rate_hz, p
    )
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

    Notes
    -----
    With the ``effort`` mechanisms on (``MECHANISM_GROUPS``), the activation is
    :func:`effort_activation` (its draws from the mechanisms' own streams of
    ``random_state``); the stimulus is still the cue. With time-dependent
    mechanisms on, the anatomy is read through ``anatomy.with_rate(rate_hz)``: a
    fresh clock at the start of the recording, shared by the repetitions.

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
    rate_hz = check_rate(rate_hz)
    rng = participant_rng(random_state, anatomy.participant)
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

    if p.uses("effort"):
        root = mechanism_seed(rng, anatomy.participant)
        activation = effort_activation(protocol, t, rate_hz, p, root)
    else:
        activation = participant_activation(protocol, t, rate_hz, p)
    if anatomy.mechanisms_on:
        anatomy = anatomy.with_rate(rate_hz)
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
        activation=activation,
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
    participant = check_participant(participant)
    rate_hz = check_rate(rate_hz)
    protocol = OFFLINE_PROTOCOL if protocol is None else protocol
    rng = participant_rng(random_state, participant)
    anatomy = draw_participant(participant, rng, parameters, protocol.movements)
    return simulate_recording(anatomy, protocol, rate_hz, rng)


def draw_participant(
    participant: int,
    rng: np.random.Generator,
    parameters: TMGParameters | None,
    movements: tuple[str, ...],
) -> Anatomy:
    """The participant's anatomy, as :func:`simulate_participant` draws it from the
    participant's stream ``rng``: with ``participant_spread`` > 0, the parameters
    are first the participant's own (:meth:`TMGParameters.for_participant`, drawn
    from the mechanisms' own stream, so the main stream's draws are unchanged).

    Examples
    --------
    >>> from tme.datasets.tmg import MOVEMENTS, TMGParameters, participant_rng
    >>> from tme.datasets.tmg.simulate import draw_participant
    >>> p = TMGParameters(participant_spread=0.5, drift_counts_per_min=10.0)
    >>> a = draw_participant(1, participant_rng(0, 1), p, MOVEMENTS)
    >>> a.parameters.drift_counts_per_min != 10.0
    True
    """
    if parameters is not None and parameters.participant_spread > 0:
        spread = mechanism_rng(mechanism_seed(rng, participant), "spread")
        parameters = parameters.for_participant(spread)
    return Anatomy.draw(participant, rng, parameters, movements)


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
    if not is_integer(n_participants):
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
