"""A second session with the bracelet taken off and put back (re-donned): the same
forearm and the same bracelet, displaced, tilted and strapped tighter or looser
(docs/data.md, "Re-donned sessions")."""

from __future__ import annotations

from dataclasses import replace
from typing import Any, NamedTuple

import numpy as np

from ..seeding import participant_rng
from .anatomy import Anatomy
from .bracelet import N_ALONG, N_AROUND
from .movements import MOVEMENTS
from .parameters import TMGParameters
from .protocol import OFFLINE_PROTOCOL, Protocol
from .recording import Recording
from .simulate import draw_participant, simulate_participant, simulate_recording
from .streams import mechanism_rng, mechanism_seed

__all__ = [
    "CALIBRATION_PROTOCOL",
    "Donning",
    "redon",
    "simulate_calibration",
    "simulate_redonned",
]

# Spawn keys of the recording streams: the second session (participant, _SESSION),
# its calibration recording (participant, _CALIBRATION) and the reference recording
# of the first session (participant, _REFERENCE); the teleoperation study keys
# (participant, 1) and (participant, 2, task).
_SESSION = 3
_CALIBRATION = 4
_REFERENCE = 5

#: A short recording after the re-donning, for recalibration: one contraction of
#: each of the six movements (0.2 s ramps, 0.9 s held, 0.35 s at rest), 9.9 s.
CALIBRATION_PROTOCOL = Protocol(MOVEMENTS, 0.2, 0.9, 0.35, n_repetitions=1)


class Donning(NamedTuple):
    """How the bracelet sits after it was taken off and put back.

    Attributes
    ----------
    along : float
        Shift along the forearm (taxel rows).
    around : float
        Rotation of the bracelet around the forearm (taxel columns).
    tilt : float
        Peak along-shift of a tilt of the ring: a pattern at column ``c`` moves
        along by ``tilt * sin(2 pi c / 40)``, so the displacement is not one
        translation of the whole image.
    pressure : float
        Gain of the strap's pressure: the static baseline and the patterns'
        amplitudes are multiplied by it (a tighter strap presses harder).
    """

    along: float
    around: float
    tilt: float
    pressure: float

    @classmethod
    def draw(
        cls,
        rng: np.random.Generator,
        shift_sd: float = 1.0,
        tilt_sd: float = 0.5,
        pressure_sd: float = 0.1,
    ) -> Donning:
        """A random donning: shifts and tilt normal with these s.d. (taxels), the
        pressure gain log-normal with log-s.d. ``pressure_sd``."""
        for name, value in (
            ("shift_sd", shift_sd),
            ("tilt_sd", tilt_sd),
            ("pressure_sd", pressure_sd),
        ):
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be finite and >= 0; found {value!r}")
        along, around, tilt, log_gain = rng.normal(0.0, 1.0, 4)
        return cls(
            float(along * shift_sd),
            float(around * shift_sd),
            float(tilt * tilt_sd),
            float(np.exp(log_gain * pressure_sd)),
        )


def redon(anatomy: Anatomy, donning: Donning) -> Anatomy:
    """The same forearm and bracelet after a re-donning.

    The patterns move by (``along``, ``around``) plus the tilt's along-shift at
    their column; the baseline and the amplitudes scale by ``pressure``. The
    bracelet's own properties (its taxels' gains, dead and stuck taxels) are kept:
    they come from the anatomy's seed, which is kept.

    Examples
    --------
    >>> from tme.datasets.tmg import Anatomy
    >>> from tme.datasets.tmg.redonning import Donning, redon
    >>> a = Anatomy.draw(0, random_state=0)
    >>> b = redon(a, Donning(along=1.0, around=0.0, tilt=0.0, pressure=1.0))
    >>> bool(((b.centres - a.centres)[:, 0] == 1.0).all())
    True
    """
    if not all(np.isfinite(donning)) or donning.pressure <= 0:
        raise ValueError(f"a donning must be finite with pressure > 0; found {donning}")
    centres = anatomy.centres.copy()
    tilt = donning.tilt * np.sin(2 * np.pi * centres[:, 1] / N_AROUND)
    centres[:, 0] = np.clip(centres[:, 0] + donning.along + tilt, 0, N_ALONG - 1)
    centres[:, 1] += donning.around
    return replace(
        anatomy,
        centres=centres,
        amplitudes=anatomy.amplitudes * donning.pressure,
        baseline=anatomy.baseline * donning.pressure,
    )


def simulate_redonned(
    participant: int = 0,
    rate_hz: float = 20.0,
    random_state: Any = None,
    parameters: TMGParameters | None = None,
    protocol: Protocol | None = None,
    donning: Donning | None = None,
    shift_sd: float = 1.0,
    tilt_sd: float = 0.5,
    pressure_sd: float = 0.1,
) -> tuple[Recording, Recording, Donning]:
    """Two sessions of one participant: the first as :func:`simulate_participant`
    records it (bit for bit), the second with the bracelet re-donned.

    The second session follows the same protocol with the participant's own
    effort and noise drawn afresh (its own stream), the bracelet displaced by
    ``donning`` (drawn with :meth:`Donning.draw` from the participant's stream
    when omitted) on top of the small per-repetition shifts of ``session_shift``.
    The time-dependent mechanisms (drift, creep, fatigue) start afresh: the
    sessions are apart in time.

    Parameters
    ----------
    participant, rate_hz, random_state, parameters, protocol
        As in :func:`simulate_participant`.
    donning : Donning, optional
        The re-donning; drawn when omitted.
    shift_sd, tilt_sd, pressure_sd : float
        The s.d. of the draw (:meth:`Donning.draw`), taxels and log-gain.

    Returns
    -------
    first, second : Recording
    donning : Donning

    Examples
    --------
    >>> from tme.datasets.tmg import simulate_participant
    >>> from tme.datasets.tmg.redonning import simulate_redonned
    >>> first, second, how = simulate_redonned(1, rate_hz=5.0, random_state=0)
    >>> first == simulate_participant(1, rate_hz=5.0, random_state=0)
    True
    >>> second.frames.shape == first.frames.shape, first == second
    (True, False)
    """
    protocol = OFFLINE_PROTOCOL if protocol is None else protocol
    args = (participant, rate_hz, random_state, parameters, protocol)
    first = simulate_participant(*args)
    anatomy, root = _forearm(participant, random_state, parameters, protocol.movements)
    if donning is None:
        donning = Donning.draw(
            mechanism_rng(root, "donning"), shift_sd, tilt_sd, pressure_sd
        )
    session = _stream(root, participant, _SESSION)
    second = simulate_recording(redon(anatomy, donning), protocol, rate_hz, session)
    return first, second, donning


def simulate_calibration(
    participant: int,
    donning: Donning | None,
    rate_hz: float = 20.0,
    random_state: Any = None,
    parameters: TMGParameters | None = None,
    protocol: Protocol = CALIBRATION_PROTOCOL,
) -> Recording:
    """A short recording of the re-donned bracelet (the second session of
    :func:`simulate_redonned` with the same arguments and ``donning``), for
    recalibration: :data:`CALIBRATION_PROTOCOL` by default, from its own stream.

    With ``donning=None``, the same protocol in the first session, the bracelet
    where the training recording had it: the reference that a model keeps
    (:func:`tme.recalibration.with_reference`), from a stream of its own.

    Examples
    --------
    >>> from tme.datasets.tmg.redonning import simulate_calibration, simulate_redonned
    >>> _, _, how = simulate_redonned(0, rate_hz=5.0, random_state=0)
    >>> rec = simulate_calibration(0, how, rate_hz=20.0, random_state=0)
    >>> round(len(rec) / rec.rate_hz, 1), rec.stimulus.shape[1]
    (9.9, 6)
    """
    anatomy, root = _forearm(participant, random_state, parameters, protocol.movements)
    if donning is None:
        stream = _stream(root, participant, _REFERENCE)
        return simulate_recording(anatomy, protocol, rate_hz, stream)
    stream = _stream(root, participant, _CALIBRATION)
    return simulate_recording(redon(anatomy, donning), protocol, rate_hz, stream)


def _forearm(
    participant: int,
    random_state: Any,
    parameters: TMGParameters | None,
    movements: tuple[str, ...],
) -> tuple[Anatomy, np.random.SeedSequence]:
    """The participant's anatomy drawn again as :func:`simulate_participant` draws
    it (the same forearm), and the root of its mechanisms' streams."""
    rng = participant_rng(random_state, participant)
    anatomy = draw_participant(participant, rng, parameters, movements)
    return anatomy, mechanism_seed(rng, participant)


def _stream(
    root: np.random.SeedSequence, participant: int, key: int
) -> np.random.Generator:
    return np.random.default_rng(
        np.random.SeedSequence(root.entropy, spawn_key=(participant, key))
    )
