"""The settings of the bracelet simulator: one parameter per modelled effect, with
what it models and its default (the table of docs/data.md)."""

from __future__ import annotations

import json
from dataclasses import dataclass, fields, replace

import numpy as np

__all__ = [
    "CALIBRATED",
    "MECHANISM_GROUPS",
    "SIMULATORS",
    "SPREAD_FIELDS",
    "TMGParameters",
    "describe_simulator",
    "nearest_simulator",
]

#: The switchable mechanisms (all off by default), by group: ``without(group)``
#: switches a whole group off, for ablations. Modules: ``effort`` (effort),
#: ``deformation`` (deformation, rotation), ``sensor`` (nonstationarity, sensor).
MECHANISM_GROUPS: dict[str, tuple[str, ...]] = {
    "effort": ("effort_gain_sd", "timing_jitter_s", "ramp_shape_sd"),
    "deformation": (
        "pattern_shift_taxels",
        "pattern_widen",
        "recruitment_components",
        "negative_loading",
    ),
    "rotation": ("supination_taxels",),
    "nonstationarity": (
        "drift_counts_per_min",
        "creep_fraction",
        "creep_tau_s",
        "hysteresis",
        "fatigue_per_min",
    ),
    "sensor": (
        "power_law_exponent",
        "taxel_gain_sd",
        "dead_taxels",
        "stuck_taxels",
        "pink_noise_counts",
        "spike_rate_hz",
        "spike_counts",
    ),
}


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

    The fields below switch on extra mechanisms; every one is 0 (off) by default,
    and with all of them at 0 the simulator's output is bit-identical to the one
    without them. All are *assumed*, their strengths to be calibrated
    (docs/data.md). :data:`MECHANISM_GROUPS` groups them; :meth:`without` switches a
    group off. Effort (group ``effort``, what the muscles do; the stimulus stays the
    ground truth):

    effort_gain_sd : float, default=0.0
        Log-normal s.d. of a gain per cycle (repetition and movement) on the
        participant's response; the activation is clipped to [0, 1.5].
    timing_jitter_s : float, default=0.0
        S.d. (s) of a per-cycle onset shift of the participant's response.
    ramp_shape_sd : float, default=0.0
        S.d. of ``log gamma`` of a per-cycle exponent: the response is ``level **
        gamma``, so the ramps are not the cue's shape.

    Deformation (group ``deformation``) and rotation (group ``rotation``):

    pattern_shift_taxels : float, default=0.0
        Taxels around the forearm by which a movement's bump centre moves, times
        its activation.
    pattern_widen : float, default=0.0
        A bump's width grows by the factor ``1 + pattern_widen * activation``.
    recruitment_components : float, default=0.0
        Integer number of smaller sub-bumps per movement, each recruited only above
        its own activation threshold (drawn in (0.2, 0.8)); 0 is off.
    negative_loading : float, default=0.0
        Relative size of a pressure drop of each movement on the opposite side of
        the forearm (half a turn around, the antagonist side).
    supination_taxels : float, default=0.0
        Slip of the whole pattern around the forearm (taxels) times the activation
        of the rotating movement(s): ``wrist_supination``, or, in a movement set
        without it, one movement drawn per participant.

    Non-stationarity (group ``nonstationarity``; need the frame rate, see
    :meth:`Anatomy.with_rate`):

    drift_counts_per_min : float, default=0.0
        S.d. over taxels of a linear baseline drift (counts per minute).
    creep_fraction : float, default=0.0
        Fraction by which a sustained pressure rise relaxes (creep); on only
        together with ``creep_tau_s > 0``.
    creep_tau_s : float, default=0.0
        Time constant (s) of the creep.
    hysteresis : float, default=0.0
        Fraction of the pressure rise whose unloading lags the loading (an
        exponential lag of 2 s that acts only while the pressure decreases).
    fatigue_per_min : float, default=0.0
        Fractional loss of a movement's amplitude per minute of its accumulated
        activation (``exp(-fatigue_per_min * minutes)``).

    Sensor (group ``sensor``):

    power_law_exponent : float, default=0.0
        Exponent ``e`` of the force-sensing resistor's response, ``counts = 4095 *
        (pressure / 4095) ** e``; 0 is off (linear).
    taxel_gain_sd : float, default=0.0
        Log-normal s.d. of a fixed gain per taxel.
    dead_taxels : float, default=0.0
        Fraction of taxels (``round(fraction * 320)``) that read a constant 0.
    stuck_taxels : float, default=0.0
        Fraction of taxels (``round(fraction * 320)``, none of them dead) that read
        a constant value drawn uniformly in 0..4095.
    pink_noise_counts : float, default=0.0
        S.d. (counts) of a coloured noise per taxel: the sum of three AR(1)
        processes of equal variance with time constants 0.1, 1 and 10 s.
    spike_rate_hz : float, default=0.0
        Rate (events per second, Poisson) of motion spikes.
    spike_counts : float, default=0.0
        Peak (counts) of a spike: a bump of s.d. 1.5 taxels at a random place,
        decaying with a time constant of 0.1 s.

    Between participants (in no group):

    participant_spread : float, default=0.0
        Log-normal s.d. of one factor per participant that multiplies the strength
        of every mechanism and ``session_shift`` (:meth:`for_participant`; applied by
        :func:`simulate_participant`): participants differ in how well the bracelet
        fits and how steadily they follow the cue, not only in their anatomy.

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
    # Mechanisms, all off (0) by default: see MECHANISM_GROUPS.
    effort_gain_sd: float = 0.0
    timing_jitter_s: float = 0.0
    ramp_shape_sd: float = 0.0
    pattern_shift_taxels: float = 0.0
    pattern_widen: float = 0.0
    recruitment_components: float = 0.0
    negative_loading: float = 0.0
    supination_taxels: float = 0.0
    drift_counts_per_min: float = 0.0
    creep_fraction: float = 0.0
    creep_tau_s: float = 0.0
    hysteresis: float = 0.0
    fatigue_per_min: float = 0.0
    power_law_exponent: float = 0.0
    taxel_gain_sd: float = 0.0
    dead_taxels: float = 0.0
    stuck_taxels: float = 0.0
    pink_noise_counts: float = 0.0
    spike_rate_hz: float = 0.0
    spike_counts: float = 0.0
    participant_spread: float = 0.0

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if not np.isfinite(value) or value < 0:
                raise ValueError(f"{f.name} must be finite and >= 0; found {value!r}")
        if self.pattern_width == 0:
            raise ValueError("pattern_width must be > 0; found 0")
        if not float(self.recruitment_components).is_integer():
            raise ValueError(
                "recruitment_components must be an integer >= 0; found "
                f"{self.recruitment_components!r}"
            )
        for name in ("creep_fraction", "hysteresis", "dead_taxels", "stuck_taxels"):
            if getattr(self, name) > 1:
                raise ValueError(f"{name} must be <= 1; found {getattr(self, name)!r}")
        if self.dead_taxels + self.stuck_taxels > 1:
            raise ValueError(
                "dead_taxels + stuck_taxels must be <= 1; found "
                f"{self.dead_taxels + self.stuck_taxels!r}"
            )

    def without(self, group: str) -> TMGParameters:
        """A copy with the mechanisms of ``group`` switched off (set to 0).

        Parameters
        ----------
        group : str
            A key of :data:`MECHANISM_GROUPS`.

        Examples
        --------
        >>> p = TMGParameters(dead_taxels=0.1, creep_tau_s=5.0, creep_fraction=0.2)
        >>> q = p.without("sensor")
        >>> q.dead_taxels, q.creep_tau_s
        (0.0, 5.0)
        """
        if group not in MECHANISM_GROUPS:
            raise ValueError(
                f"unknown mechanism group {group!r}; known: {tuple(MECHANISM_GROUPS)}"
            )
        return replace(self, **dict.fromkeys(MECHANISM_GROUPS[group], 0.0))

    def uses(self, group: str) -> bool:
        """Whether any mechanism of ``group`` is on (see :data:`MECHANISM_GROUPS`)."""
        if group not in MECHANISM_GROUPS:
            raise ValueError(
                f"unknown mechanism group {group!r}; known: {tuple(MECHANISM_GROUPS)}"
            )
        return any(getattr(self, name) != 0 for name in MECHANISM_GROUPS[group])

    def for_participant(self, rng: np.random.Generator) -> TMGParameters:
        """The parameters of one participant: with ``participant_spread`` > 0, the
        strengths of :data:`SPREAD_FIELDS` multiplied by ``exp(N(0, spread))`` drawn
        from ``rng`` (for a fraction, its odds: the creep, the hysteresis, the
        negative loading, and the dead and stuck taxels together, which keep their
        ratio); the same parameters otherwise, and nothing drawn.

        Examples
        --------
        >>> import numpy as np
        >>> p = TMGParameters(participant_spread=0.5, drift_counts_per_min=10.0)
        >>> q = p.for_participant(np.random.default_rng(0))
        >>> bool(q.drift_counts_per_min / 10.0 == q.session_shift / 0.5 != 1.0)
        True
        """
        if self.participant_spread == 0:
            return self
        with np.errstate(over="ignore"):  # an overflow is said below, in one line
            factor = float(np.exp(rng.normal(0.0, self.participant_spread)))
        if not 0 < factor < np.inf:
            raise ValueError(
                f"participant_spread {self.participant_spread!r} drew a participant "
                f"factor of {factor!r}; expected a finite positive factor"
            )
        scaled = {
            name: getattr(self, name) * factor
            for name in SPREAD_FIELDS
            if name not in _FRACTIONS
        }
        # A fraction's odds are scaled, not the fraction: a large factor then
        # brings it near 1 but never to it (a linear scale capped at 1 made
        # every taxel dead for some participants: docs/reproduction.md).
        for name in ("creep_fraction", "hysteresis", "negative_loading"):
            scaled[name] = _scale_odds(getattr(self, name), factor)
        dead, stuck = self.dead_taxels, self.stuck_taxels
        broken = dead + stuck
        if broken > 0:
            share = _scale_odds(broken, factor) / broken
            scaled["dead_taxels"], scaled["stuck_taxels"] = dead * share, stuck * share
        return replace(self, **scaled)


def _scale_odds(fraction: float, factor: float) -> float:
    """The fraction whose odds are ``factor`` times those of ``fraction``: about
    ``fraction * factor`` while small, below 1 always (1 stays 1)."""
    if fraction >= 1:
        return 1.0
    return fraction * factor / (1 - fraction + fraction * factor)


#: What ``participant_spread`` scales: every mechanism's strength but the time
#: constant of creep, the number of recruited components and the power law's
#: exponent (a shape, not a strength), and the bracelet's shift between sessions.
_SHAPES = ("creep_tau_s", "recruitment_components", "power_law_exponent")
_FRACTIONS = (
    "creep_fraction",
    "hysteresis",
    "negative_loading",
    "dead_taxels",
    "stuck_taxels",
)
SPREAD_FIELDS: tuple[str, ...] = (
    *(n for group in MECHANISM_GROUPS.values() for n in group if n not in _SHAPES),
    "session_shift",
)

#: The calibrated set: the best of the third blind calibration search (tuned on
#: ridge regression and a Gaussian process only; docs/reproduction.md,
#: "Calibration, third search", and docs/calibration/search-3.json). Every
#: mechanism group is on; it is the default of the studies (``tme reproduce tmg``,
#: ``tme teleop``), while ``TMGParameters()`` stays the original simulator with no
#: mechanism. Written out field by field so that the package does not read its
#: docs; a test checks it against the search file.
CALIBRATED = TMGParameters(
    amplitude_counts=600.0,
    session_shift=1.0,
    noise_counts=8.0,
    effort_gain_sd=0.075,
    timing_jitter_s=0.075,
    ramp_shape_sd=0.075,
    pattern_shift_taxels=8.0,
    pattern_widen=2.4,
    recruitment_components=2.0,
    negative_loading=1.0,
    supination_taxels=4.0,
    drift_counts_per_min=5.0,
    creep_fraction=0.05,
    creep_tau_s=5.0,
    hysteresis=0.05,
    fatigue_per_min=0.0125,
    power_law_exponent=0.7,
    taxel_gain_sd=0.05,
    dead_taxels=0.005,
    stuck_taxels=0.0025,
    pink_noise_counts=5.0,
    spike_rate_hz=0.0125,
    spike_counts=50.0,
    participant_spread=1.0,
)
#: The parameter sets the studies' ``--simulator`` names.
SIMULATORS: dict[str, TMGParameters] = {
    "calibrated": CALIBRATED,
    "original": TMGParameters(),
}


def nearest_simulator(parameters: TMGParameters) -> tuple[str, dict[str, float]]:
    """The name of the set of :data:`SIMULATORS` that ``parameters`` differ from in
    the fewest fields (the calibrated one on a tie), and those fields' values:
    how a run's simulator is reported.

    Examples
    --------
    >>> nearest_simulator(TMGParameters(noise_counts=32.0))
    ('original', {'noise_counts': 32.0})
    >>> nearest_simulator(CALIBRATED)
    ('calibrated', {})
    """
    changes = {
        name: {
            f.name: getattr(parameters, f.name)
            for f in fields(TMGParameters)
            if getattr(parameters, f.name) != getattr(base, f.name)
        }
        for name, base in SIMULATORS.items()
    }
    name = min(changes, key=lambda n: len(changes[n]))
    return name, changes[name]


def describe_simulator(parameters: TMGParameters) -> str:
    """One sentence naming the set of :data:`SIMULATORS` that ``parameters`` are
    (or are nearest to) and what differs, for a run's report.

    Examples
    --------
    >>> describe_simulator(CALIBRATED)
    'Simulator: the calibrated parameter set.'
    >>> describe_simulator(TMGParameters(noise_counts=32.0))
    'Simulator: the original parameter set, changed: {"noise_counts": 32.0}.'
    """
    name, changed = nearest_simulator(parameters)
    if not changed:
        return f"Simulator: the {name} parameter set."
    return f"Simulator: the {name} parameter set, changed: {json.dumps(changed)}."
