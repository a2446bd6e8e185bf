"""Effort that differs from the cue (group ``effort`` of ``MECHANISM_GROUPS``): per
cycle, the participant's response has its own gain, onset and ramp shape, while the
stimulus (the ground truth) stays the cue (docs/data.md, "Parameters")."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray
from scipy import signal

from .parameters import TMGParameters
from .protocol import Protocol
from .streams import mechanism_rng

__all__ = ["EFFORT_MAX", "EffortDraws", "draw_effort", "effort_activation"]

#: Upper clip of the activation under a gain (1 is the cue's full activation).
EFFORT_MAX = 1.5


class EffortDraws(NamedTuple):
    """The per-cycle draws of the effort mechanisms, each of shape (n_cycles,)."""

    gain: NDArray[np.float64]
    """Gain on the response, ``exp(N(0, effort_gain_sd))``."""
    onset_s: NDArray[np.float64]
    """Onset shift (s) of the response, ``N(0, timing_jitter_s)``."""
    gamma: NDArray[np.float64]
    """Exponent of the ramp, ``exp(N(0, ramp_shape_sd))``."""


def draw_effort(
    protocol: Protocol, parameters: TMGParameters, root: np.random.SeedSequence
) -> EffortDraws:
    """Per-cycle gain, onset shift and ramp exponent (each from its own stream).

    A mechanism that is off gives its neutral value (gain 1, shift 0, exponent 1)
    without drawing.
    """
    p = parameters
    n = protocol.n_cycles

    def draw(tag: str, sd: float) -> NDArray[np.float64]:
        if sd == 0:
            return np.zeros(n)
        return mechanism_rng(root, tag).normal(0.0, sd, n)

    return EffortDraws(
        gain=np.exp(draw("gain", p.effort_gain_sd)),
        onset_s=draw("jitter", p.timing_jitter_s),
        gamma=np.exp(draw("ramp", p.ramp_shape_sd)),
    )


def effort_activation(
    protocol: Protocol,
    timestamps: NDArray[np.float64],
    rate_hz: float,
    parameters: TMGParameters,
    root: np.random.SeedSequence,
) -> NDArray[np.float64]:
    """The participant's muscle activation with the effort mechanisms.

    Cycle ``c`` of movement ``j`` contributes ``clip(gain_c * level(t - lag_s -
    start_c - onset_c) ** gamma_c, 0, 1.5)`` to column ``j``, where ``level`` is
    the protocol's cycle profile (:meth:`Protocol.profile`). The sum then goes
    through the first-order response (``response_tau_s``), as in
    :func:`participant_activation`. The draws are one per cycle of the protocol;
    the forward model (:class:`Anatomy`) is not involved, so its frame-by-frame use
    is unaffected.

    Parameters
    ----------
    protocol : Protocol
    timestamps : ndarray of shape (n,)
        Sample times (s), evenly spaced at ``rate_hz`` from 0.
    rate_hz : float
    parameters : TMGParameters
    root : numpy SeedSequence
        Root of the mechanisms' streams (:func:`mechanism_seed`).

    Returns
    -------
    ndarray of shape (n, n_movements), in [0, 1.5]
    """
    p = parameters
    t = np.asarray(timestamps, dtype=np.float64)
    n_mov = len(protocol.movements)
    draws = draw_effort(protocol, p, root)
    level = np.zeros((t.size, n_mov))
    for c in range(protocol.n_cycles):
        local = t - p.lag_s - c * protocol.cycle_s - draws.onset_s[c]
        inside = (local >= 0) & (local < protocol.cycle_s)
        cue, _ = protocol.profile(local[inside])
        level[inside, c % n_mov] += draws.gain[c] * cue ** draws.gamma[c]
    return first_order_response(np.clip(level, 0.0, EFFORT_MAX), rate_hz, p)


def first_order_response(
    drive: NDArray[np.float64], rate_hz: float, parameters: TMGParameters
) -> NDArray[np.float64]:
    """The participant's first-order response (time constant ``response_tau_s``,
    discretised at ``rate_hz``, starting at rest) to ``drive``, column by column;
    ``drive`` itself when the time constant is 0."""
    if parameters.response_tau_s <= 0:
        return drive
    alpha = 1 - np.exp(-1 / (rate_hz * parameters.response_tau_s))
    return signal.lfilter([alpha], [1, -(1 - alpha)], drive, axis=0)
