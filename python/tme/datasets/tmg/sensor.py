"""Non-stationarity and the sensor (groups ``nonstationarity`` and ``sensor`` of
``MECHANISM_GROUPS``): drift, creep, hysteresis and fatigue in time; the
force-sensing resistors' power law, gains, broken taxels, coloured noise and motion
spikes (docs/data.md, "Parameters").

Every mechanism here is causal: :class:`SensorState` carries its memory from one
frame to the next, so frames computed one at a time equal the same frames computed
as a block. The time-dependent ones need the frame rate.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from .bracelet import ADC_MAX, N_ALONG, N_AROUND, N_TAXELS, torus_bumps
from .parameters import TMGParameters
from .streams import mechanism_rng

__all__ = [
    "HYSTERESIS_TAU_S",
    "PINK_TAUS_S",
    "SPIKE_TAU_S",
    "SPIKE_WIDTH",
    "TIME_FIELDS",
    "SensorDraws",
    "SensorState",
    "draw_sensor",
    "fatigue_factors",
    "relax",
    "sensor_counts",
]

#: Time constant (s) of the lag of unloading (``hysteresis``), *assumed*.
HYSTERESIS_TAU_S = 2.0
#: Time constants (s) of the three AR(1) processes of the coloured noise, *assumed*.
PINK_TAUS_S = (0.1, 1.0, 10.0)
#: Decay time constant (s) and width (s.d., taxels) of a motion spike, *assumed*.
SPIKE_TAU_S = 0.1
SPIKE_WIDTH = 1.5
#: Parameters whose mechanisms depend on time, so need the frame rate.
TIME_FIELDS = (
    "drift_counts_per_min",
    "creep_tau_s",
    "hysteresis",
    "fatigue_per_min",
    "pink_noise_counts",
    "spike_rate_hz",
)


class SensorDraws(NamedTuple):
    """A participant's fixed draws of the sensor and drift mechanisms, per taxel
    (flattened, C order)."""

    drift: NDArray[np.float64]
    """(320,) baseline drift rate (counts per minute)."""
    gain: NDArray[np.float64]
    """(320,) taxel gain."""
    dead: NDArray[np.bool_]
    """(320,) taxels that read 0."""
    stuck: NDArray[np.bool_]
    """(320,) taxels that read their constant ``stuck_value``."""
    stuck_value: NDArray[np.float64]
    """(320,) constant reading of the stuck taxels (0 elsewhere)."""


def draw_sensor(parameters: TMGParameters, root: np.random.SeedSequence) -> SensorDraws:
    """Draw the drift rates, taxel gains and broken taxels (own streams).

    ``round(dead_taxels * 320)`` dead and ``round(stuck_taxels * 320)`` stuck taxels
    are chosen without overlap; a stuck taxel's value is uniform in 0..4095.
    """
    p = parameters
    drift = np.zeros(N_TAXELS)
    if p.drift_counts_per_min > 0:
        drift = mechanism_rng(root, "drift").normal(0, p.drift_counts_per_min, N_TAXELS)
    gain = np.ones(N_TAXELS)
    if p.taxel_gain_sd > 0:
        gain = np.exp(mechanism_rng(root, "taxel_gain").normal(0, p.taxel_gain_sd, 320))
    dead = np.zeros(N_TAXELS, dtype=bool)
    stuck = np.zeros(N_TAXELS, dtype=bool)
    stuck_value = np.zeros(N_TAXELS)
    n_dead = round(p.dead_taxels * N_TAXELS)
    n_stuck = min(round(p.stuck_taxels * N_TAXELS), N_TAXELS - n_dead)
    if n_dead or n_stuck:
        rng = mechanism_rng(root, "broken")
        order = rng.permutation(N_TAXELS)
        values = np.floor(rng.uniform(0, ADC_MAX + 1, N_TAXELS))
        dead[order[:n_dead]] = True
        stuck[order[n_dead : n_dead + n_stuck]] = True
        stuck_value[stuck] = values[stuck]
    return SensorDraws(drift, gain, dead, stuck, stuck_value)


class SensorState:
    """The clock and memory of the time-dependent mechanisms of one recording.

    Shared by an :class:`Anatomy` and its :meth:`~Anatomy.shifted` copies (one
    forearm, one bracelet, one clock); :meth:`Anatomy.with_rate` starts a new one.

    Attributes
    ----------
    frame : int
        Frames produced so far (the time is ``frame / rate_hz``).
    activity : ndarray of shape (n_movements,)
        Accumulated activation (s) of each movement, for ``fatigue_per_min``.
    envelope, creep : ndarray of shape (320,) or None
        States of the hysteresis and creep filters of the pressure rise.
    pink : ndarray of shape (3, 320) or None
        States of the coloured noise's AR(1) processes.
    spike : ndarray of shape (320,)
        Current motion-spike transient (counts).
    """

    def __init__(self, root: np.random.SeedSequence, n_movements: int) -> None:
        self.frame = 0
        self.activity = np.zeros(n_movements)
        self.envelope: NDArray[np.float64] | None = None
        self.creep: NDArray[np.float64] | None = None
        self.pink: NDArray[np.float64] | None = None
        self.spike = np.zeros(N_TAXELS)
        self.pink_rng = mechanism_rng(root, "pink")
        self.count_rng = mechanism_rng(root, "spike_count")
        self.place_rng = mechanism_rng(root, "spike_place")


def fatigue_factors(
    state: SensorState, activation: NDArray[np.float64], p: TMGParameters, rate: float
) -> NDArray[np.float64]:
    """Amplitude factor ``exp(-fatigue_per_min * minutes)`` of each frame and
    movement, where ``minutes`` is the movement's activation accumulated before the
    frame; advances ``state.activity``."""
    factors = np.empty_like(activation)
    use = np.maximum(activation, 0.0) / rate
    acc = state.activity
    for i in range(len(activation)):
        factors[i] = np.exp(-p.fatigue_per_min * acc / 60.0)
        acc = acc + use[i]
    state.activity = acc
    return factors


def relax(
    rise: NDArray[np.float64], state: SensorState, p: TMGParameters, rate: float
) -> NDArray[np.float64]:
    """Hysteresis, then creep, of the pressure rise (n, 320), in place.

    Hysteresis: an envelope follows the rise at once while it grows and with the
    lag ``HYSTERESIS_TAU_S`` while it falls; the output is ``rise + hysteresis *
    (envelope - rise)``. Creep: ``c`` is the rise low-passed with ``creep_tau_s``;
    the output is ``rise - creep_fraction * c``, so a sustained rise relaxes to
    ``1 - creep_fraction`` of itself (and undershoots when released).
    """
    hyst = p.hysteresis
    creep = p.creep_fraction > 0 and p.creep_tau_s > 0
    if hyst == 0 and not creep:
        return rise
    beta = 1.0 - np.exp(-1.0 / (rate * HYSTERESIS_TAU_S))
    alpha = 1.0 - np.exp(-1.0 / (rate * p.creep_tau_s)) if creep else 0.0
    for i in range(len(rise)):
        r = rise[i]
        if hyst > 0:
            env = r.copy() if state.envelope is None else state.envelope
            env = np.where(r >= env, r, env + beta * (r - env))
            state.envelope = env
            r = r + hyst * (env - r)
        if creep:
            c = np.zeros(N_TAXELS) if state.creep is None else state.creep
            c = c + alpha * (r - c)
            state.creep = c
            r = r - p.creep_fraction * c
        rise[i] = r
    return rise


def sensor_counts(
    pressure: NDArray[np.float64],
    state: SensorState,
    draws: SensorDraws,
    p: TMGParameters,
    rate: float | None,
    random_state: np.random.Generator | None,
) -> NDArray[np.float64]:
    """From pressure (n, 320; baseline and rise, in counts) to 12-bit counts.

    In order: the baseline drift, the power law, the taxel gains, the white noise
    (``noise_counts``, from ``random_state`` as without mechanisms), the coloured
    noise and the spikes (own streams), rounding and clipping to [0, 4095], then
    the dead and stuck taxels. Advances ``state``.
    """
    n = len(pressure)
    if p.drift_counts_per_min > 0:
        minutes = (state.frame + np.arange(n)) / (60.0 * float(rate))
        pressure += minutes[:, None] * draws.drift[None, :]
    if p.power_law_exponent > 0:
        pressure = ADC_MAX * (np.maximum(pressure, 0.0) / ADC_MAX) ** (
            p.power_law_exponent
        )
    if p.taxel_gain_sd > 0:
        pressure *= draws.gain[None, :]
    if random_state is not None and p.noise_counts > 0:
        pressure += random_state.normal(0, p.noise_counts, pressure.shape)
    pink = p.pink_noise_counts > 0
    spikes = p.spike_rate_hz > 0 and p.spike_counts > 0
    if pink or spikes:
        dt = 1.0 / float(rate)
        phi = np.exp(-dt / np.asarray(PINK_TAUS_S))[:, None]
        sd = p.pink_noise_counts / np.sqrt(len(PINK_TAUS_S))
        if pink and state.pink is None:
            state.pink = sd * state.pink_rng.normal(0, 1, (len(PINK_TAUS_S), N_TAXELS))
        innovation = sd * np.sqrt(1.0 - phi**2)
        decay = np.exp(-dt / SPIKE_TAU_S)
        lam = p.spike_rate_hz * dt
        for i in range(n):
            if pink:
                z = state.pink_rng.normal(0, 1, (len(PINK_TAUS_S), N_TAXELS))
                state.pink = phi * state.pink + innovation * z
                pressure[i] += state.pink.sum(axis=0)
            if spikes:
                state.spike = state.spike * decay
                k = int(state.count_rng.poisson(lam))
                if k:
                    place = state.place_rng.uniform(0, 1, (k, 2)) * [N_ALONG, N_AROUND]
                    bumps = torus_bumps(place, np.full(k, SPIKE_WIDTH))
                    state.spike = state.spike + p.spike_counts * bumps.sum(
                        axis=0
                    ).reshape(-1)
                pressure[i] += state.spike
    frames = np.clip(np.round(pressure), 0, ADC_MAX)
    frames[:, draws.dead] = 0.0
    frames[:, draws.stuck] = draws.stuck_value[draws.stuck]
    state.frame += n
    return frames
