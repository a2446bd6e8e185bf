"""One participant's forearm under the bracelet (pressure patterns, strap baseline)
and its forward model: frames for any muscle activation, one frame or a block."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from functools import cached_property
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..checks import check_participant
from ..seeding import participant_rng
from .bracelet import ADC_MAX, N_ALONG, N_AROUND, torus_bumps
from .deformation import Deformation, deformed_rise, draw_deformation
from .movements import MOVEMENTS, NOMINAL_CENTRES, check_movements
from .parameters import TMGParameters
from .sensor import (
    TIME_FIELDS,
    SensorDraws,
    SensorState,
    draw_sensor,
    fatigue_factors,
    relax,
    sensor_counts,
)
from .streams import mechanism_seed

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
    seed : numpy SeedSequence, optional
        Root of the switchable mechanisms' own streams (``MECHANISM_GROUPS``);
        :meth:`draw` sets it from its random source. If omitted,
        ``SeedSequence(0, spawn_key=(participant,))``.
    rate_hz : float, optional
        Frame rate (Hz), needed by the time-dependent mechanisms (drift, creep,
        hysteresis, fatigue, coloured noise, spikes); see :meth:`with_rate`.

    Notes
    -----
    With every mechanism of ``MECHANISM_GROUPS`` off (the defaults) the forward
    model is the one above, bit for bit. With the deformation, rotation,
    non-stationarity or sensor mechanisms on, :meth:`frames` applies them too; all
    are causal. The time-dependent ones keep their memory (and clock) in a state
    shared by this anatomy and its :meth:`shifted` copies, so each call to
    :meth:`frames` advances time, and frames computed one at a time equal the same
    frames computed as one block. They need ``rate_hz``: build the anatomy with
    :meth:`with_rate` first (:func:`simulate_recording` does).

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
    seed: np.random.SeedSequence | None = None
    rate_hz: float | None = None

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
        if self.rate_hz is not None:
            if not (np.isfinite(self.rate_hz) and self.rate_hz > 0):
                raise ValueError(f"rate_hz must be > 0; found {self.rate_hz!r}")
            object.__setattr__(self, "rate_hz", float(self.rate_hz))
        # Memory of the time-dependent mechanisms, shared with shifted copies.
        object.__setattr__(self, "_shared", {})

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
        seed = mechanism_seed(rng, participant)
        return cls(
            movements, centres, widths, amplitudes, baseline, p, participant, seed
        )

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
        moved = replace(self, centres=self.centres + shift)
        object.__setattr__(moved, "_shared", self._shared)
        return moved

    def with_rate(self, rate_hz: float) -> Anatomy:
        """The same forearm read at ``rate_hz``, with a fresh clock and memory of the
        time-dependent mechanisms (start of a recording).

        Parameters
        ----------
        rate_hz : float
            Frame rate (Hz) of the following calls to :meth:`frames`.

        Returns
        -------
        Anatomy
        """
        return replace(self, rate_hz=rate_hz)

    @cached_property
    def _root(self) -> np.random.SeedSequence:
        if self.seed is not None:
            return self.seed
        return np.random.SeedSequence(0, spawn_key=(self.participant,))

    @cached_property
    def mechanisms_on(self) -> bool:
        """Whether a mechanism of the forward model is on (groups ``deformation``,
        ``rotation``, ``nonstationarity`` or ``sensor`` of ``MECHANISM_GROUPS``)."""
        p = self.parameters
        groups = ("deformation", "rotation", "nonstationarity", "sensor")
        return any(p.uses(g) for g in groups)

    @cached_property
    def deformation(self) -> Deformation:
        """This forearm's draws of the deformation and rotation mechanisms."""
        return draw_deformation(
            self.movements, self.widths, self.parameters, self._root
        )

    @cached_property
    def sensor_draws(self) -> SensorDraws:
        """This bracelet's draws of the drift and sensor mechanisms, per taxel."""
        return draw_sensor(self.parameters, self._root)

    def _state(self) -> SensorState:
        if "state" not in self._shared:
            self._shared["state"] = SensorState(self._root, len(self.movements))
        return self._shared["state"]

    def _mechanism_frames(
        self, a: NDArray[np.float64], random_state: np.random.Generator | None
    ) -> NDArray[np.float64]:
        """Flat frames (n, 320) with the switchable mechanisms (Notes)."""
        p = self.parameters
        rate = self.rate_hz
        timed = [name for name in TIME_FIELDS if getattr(p, name) > 0]
        if timed and rate is None:
            raise ValueError(
                f"the mechanisms {timed} depend on time and need the frame rate: "
                "use anatomy.with_rate(rate_hz) before frames()"
            )
        state = self._state()
        response = self.response(a)
        if p.fatigue_per_min > 0:
            response = response * fatigue_factors(state, a, p, float(rate))
        if p.uses("deformation") or p.uses("rotation"):
            pressure = deformed_rise(
                self.centres,
                self.widths,
                self.amplitudes,
                self.deformation,
                p,
                a,
                response,
            )
        else:
            pressure = response @ self._flat_patterns
        if rate is not None:
            pressure = relax(pressure, state, p, rate)
        pressure += self._flat_baseline
        return sensor_counts(pressure, state, self.sensor_draws, p, rate, random_state)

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

        Notes
        -----
        With mechanisms of ``MECHANISM_GROUPS`` on, see the class' Notes: the
        coloured noise and the spikes come from the mechanisms' own streams (also
        without ``random_state``), and each call advances the clock.
        """
        a = np.asarray(activation, dtype=np.float64)
        m = len(self.movements)
        if a.ndim not in (1, 2) or a.shape[-1] != m:
            raise ValueError(
                f"activation must have shape ({m},) or (n, {m}); found {a.shape}"
            )
        single = a.ndim == 1
        a2 = a[None, :] if single else a
        shape = (N_ALONG, N_AROUND) if single else (len(a2), N_ALONG, N_AROUND)
        if self.mechanisms_on:
            return self._mechanism_frames(a2, random_state).reshape(shape)
        # Same operations, in the same order, as the original simulator: the
        # offline recordings stay bit-identical for a seed.
        pressure = self.response(a2) @ self._flat_patterns
        pressure += self._flat_baseline
        noise = self.parameters.noise_counts
        if random_state is not None and noise > 0:
            pressure += random_state.normal(0, noise, pressure.shape)
        frames = np.clip(np.round(pressure), 0, ADC_MAX)
        return frames.reshape(shape)
