"""One participant's forearm under the bracelet (pressure patterns, strap baseline)
and its forward model: frames for any muscle activation, one frame or a block."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..checks import check_participant
from ..seeding import participant_rng
from .bracelet import ADC_MAX, N_ALONG, N_AROUND, torus_bumps
from .movements import MOVEMENTS, NOMINAL_CENTRES, check_movements
from .parameters import TMGParameters

__all__ = ["Anatomy"]

# Mean spacing of the offline six bumps (rows along, columns around): the unit of the
# participant's centre shifts (``anatomy_variability``) for every movement set.
_CENTRE_SHIFT_UNIT = np.array([N_ALONG / 4, N_AROUND / len(MOVEMENTS)])


@dataclass(frozen=True, eq=False)
class Anatomy:
    """One participant's forearm under the bracelet: the forward model of the frames.

    Holds what :func:`simulate_participant` draws per participant (one pressure
    pattern per movement, the strap's baseline) and applies the model of
    docs/data.md to any activation: crosstalk, saturation, sensor noise and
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
        participant = check_participant(participant)
        movements = check_movements(movements)
        p = TMGParameters() if parameters is None else parameters
        rng = participant_rng(random_state, participant)
        n_mov = len(movements)
        nominal = np.array([NOMINAL_CENTRES[m] for m in movements])
        # The order of the draws is part of the seeding contract: recordings of the
        # offline protocol must not change for a given seed.
        v = p.anatomy_variability
        rotation = rng.uniform(0, N_AROUND)
        centres = nominal + rng.normal(0, v, (n_mov, 2)) * _CENTRE_SHIFT_UNIT
        centres[:, 1] += rotation
        centres[:, 0] = np.clip(centres[:, 0], 0, N_ALONG - 1)
        widths = p.pattern_width * np.exp(rng.normal(0, v, n_mov))
        amplitudes = p.amplitude_counts * np.exp(rng.normal(0, v, n_mov))
        # Static strap pressure: smooth over the torus (a few random wide bumps).
        base_centres = np.column_stack(
            [rng.uniform(0, N_ALONG - 1, 4), rng.uniform(0, N_AROUND, 4)]
        )
        base_bumps = torus_bumps(base_centres, np.full(4, 2 * p.pattern_width))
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
        bumps = torus_bumps(self.centres, self.widths) * self.amplitudes[:, None, None]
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
