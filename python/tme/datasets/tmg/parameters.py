"""The settings of the bracelet simulator: one parameter per modelled effect, with
what it models and its default (the table of docs/data.md)."""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

__all__ = ["TMGParameters"]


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
