"""A recording of one participant: raw frames, timestamps, the stimulus followed,
phase labels and the movement of each sample's cycle, checked for consistency."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from ..checks import check_rate
from .bracelet import N_ALONG, N_AROUND
from .movements import MOVEMENTS
from .protocol import PHASES

__all__ = ["Recording"]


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
    activation : ndarray of shape (n, len(movements)), optional
        The participant's muscle activation that the frames were made from, when
        known (a simulated recording; the effort mechanisms make it differ from the
        stimulus). A simulation detail: not compared by ``==``, not saved.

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
    activation: NDArray[np.float64] | None = None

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
        if self.activation is not None:
            self.activation = np.asarray(self.activation, dtype=np.float64)
            expected["activation"] = expected["stimulus"]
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
        if self.activation is not None and not np.all(np.isfinite(self.activation)):
            raise ValueError("activation must be finite")
        rate_hz = check_rate(self.rate_hz)
        self.participant = int(self.participant)
        self.rate_hz = rate_hz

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
