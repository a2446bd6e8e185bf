"""Stimulus protocols: a movement sequence of transition, activation, transition and
relaxation cycles, repeated; the offline and teleoperation protocols of the paper."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..checks import is_integer
from .movements import MOVEMENTS, TELEOP_MOVEMENTS, check_movements

__all__ = [
    "ACTIVATION_S",
    "CYCLE_S",
    "N_REPETITIONS",
    "OFFLINE_PROTOCOL",
    "PHASES",
    "RELAXATION_S",
    "TELEOP_PROTOCOL",
    "TRANSITION_S",
    "Protocol",
    "cycle_profile",
]

#: Phase labels of a stimulus cycle.
PHASES = ("transition", "activation", "relaxation")
#: Repetitions of the 6-movement sequence.
N_REPETITIONS = 3
#: Phase durations of one cycle (s), offline protocol of the paper.
TRANSITION_S = 5.0
ACTIVATION_S = 6.0
RELAXATION_S = 4.0
#: Duration of one stimulus cycle (s).
CYCLE_S = 2 * TRANSITION_S + ACTIVATION_S + RELAXATION_S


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
        object.__setattr__(self, "movements", check_movements(self.movements))
        for name in ("transition_s", "activation_s", "relaxation_s"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be > 0; found {value!r}")
        n = self.n_repetitions
        if not is_integer(n) or n < 1:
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
