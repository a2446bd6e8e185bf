"""Real-time control with a fitted model: filter -> predictor -> command mapping.

The classes are those of the Rust core (``tme._core``), so a loop written in
Python gives exactly the commands of the same loop written in Rust
(``tme_core::control``):

- :class:`ControlConfig`: the validated configuration (JSON, or a dict of the
  same structure): loop rate, input filter, input scale, the arm and hand
  channels (model output, threshold, gain), limits, holding assistance. Errors
  raise :class:`tme.ConfigError` (a ``ValueError``) naming the key, the expected
  and the found value.
- :class:`LowPassFilter`: the online first-order Butterworth low-pass filter,
  the same as ``scipy.signal.butter(1, cutoff_hz, fs=rate_hz)`` applied with
  ``lfilter`` from the steady state of the first frame.
- :class:`CommandMapper`: activations to a :class:`Command` (arm velocity, hand
  rate and posture, holding-assistance state).
- :class:`Controller`: the three in one ``step(frame, contact)``. A frame of the
  wrong size or with NaN/Inf, or a failed prediction, gives the safe command
  (``valid=False``: zero velocity and rate, posture and hold state kept) and is
  counted in :attr:`Controller.stats`; it never raises for a bad value.
- :class:`Command`: one step's result.

See ``docs/control.md`` for the equations, every configuration key and the
measured latencies.

Examples
--------
A model whose four outputs follow its first four inputs, so that the commands
are easy to read:

>>> import numpy as np, tme
>>> from tme.control import ControlConfig, Controller, LowPassFilter
>>> rng = np.random.default_rng(0)
>>> X = rng.uniform(size=(200, 2, 3))
>>> Y = X.reshape(200, -1)[:, :4]
>>> est = tme.TensorRidge(rank=2, alpha=1e-8).fit(X, Y)
>>> config = ControlConfig.from_dict({
...     "rate_hz": 100.0,
...     "filter": None,
...     "arm": {
...         "forward": {"output": 0, "threshold": 0.2, "gain": 0.5},
...         "backward": {"output": 1, "threshold": 0.2, "gain": 0.5},
...         "max_velocity": 0.25,
...     },
...     "hand": {
...         "close": {"output": 2, "threshold": 0.2, "gain": 1.5},
...         "open": {"output": 3, "threshold": 0.2, "gain": 1.5},
...         "max_rate": 1.0,
...     },
...     "holding": {"enabled": True, "release_threshold": 0.3},
... })
>>> ctrl = Controller(est.to_bytes(), config)
>>> cmd = ctrl.step(np.array([0.6, 0.0, 0.0, 0.0, 0.5, 0.5]))
>>> cmd.valid, round(cmd.arm_velocity, 6), cmd.hold
(True, 0.2, 'free')

Closing with contact reported: the grasp is held, a weak opening command does
not open the hand, a clear one releases it:

>>> cmd = ctrl.step(np.array([0.0, 0.0, 1.0, 0.0, 0.5, 0.5]), contact=True)
>>> cmd.hold, round(cmd.hand_rate, 6)
('holding', 1.0)
>>> cmd = ctrl.step(np.array([0.0, 0.0, 0.0, 0.25, 0.5, 0.5]), contact=True)
>>> cmd.hold, cmd.hand_rate
('holding', 0.0)
>>> cmd = ctrl.step(np.array([0.0, 0.0, 0.0, 0.9, 0.5, 0.5]), contact=True)
>>> cmd.hold, round(cmd.hand_rate, 6)
('releasing', -1.0)

A bad frame does not raise: it gives the safe command and is counted:

>>> cmd = ctrl.step(np.full(6, np.nan))
>>> cmd.valid, cmd.arm_velocity, cmd.hand_rate
(False, 0.0, 0.0)
>>> ctrl.stats
{'steps': 5, 'invalid_inputs': 1, 'failed_predictions': 0}

Configuration errors name the key, the expected and the found value:

>>> bad = config.to_dict()
>>> bad["arm"]["forward"]["gain"] = -1.0
>>> try:
...     ControlConfig.from_dict(bad)
... except tme.ConfigError as e:
...     print(e)
control configuration `arm.forward.gain`: expected a number in [0, 1000000], found -1

The filter is scipy's first-order Butterworth filter:

>>> from scipy import signal
>>> filt = LowPassFilter(n_channels=2, cutoff_hz=1.0, rate_hz=100.0)
>>> b, a = signal.butter(1, 1.0, fs=100.0)
>>> bool(np.allclose(filt.b, b, rtol=1e-14) and np.allclose(filt.a, a, rtol=1e-14))
True
>>> filt.step(np.array([1.0, 2.0]))  # the first frame sets the steady state
array([1., 2.])
"""

from __future__ import annotations

import operator
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import _core
from ._core import Command, CommandMapper, ControlConfig, Controller
from .exceptions import ConfigError

#: Most channels a filter may have: tme_core's ``limits::MAX_INPUTS`` (a model's
#: largest input), which the Rust constructor also checks.
MAX_CHANNELS = 2**24


def _channel_count(value: Any) -> Any:
    """``n_channels`` checked before it reaches the Rust constructor.

    The binding converts it to an unsigned machine integer, so a negative count,
    or one of 2**64 or more, would raise OverflowError there instead of the
    ConfigError that 0 gets. Values that are no integer at all are passed on
    unchanged for the binding's own TypeError.
    """
    try:
        count = operator.index(value)
    except TypeError:
        return value
    if not 1 <= count <= MAX_CHANNELS:
        raise ConfigError(
            f"control configuration `n_channels`: expected an integer in "
            f"[1, {MAX_CHANNELS}], found {count}"
        )
    return count


class LowPassFilter:
    """First-order Butterworth low-pass filter, one per channel.

    The same discrete filter as ``scipy.signal.butter(1, cutoff_hz, fs=rate_hz)``
    run with ``scipy.signal.lfilter``, with the state set to the steady state of
    the first frame (``lfilter_zi(b, a) * x[0]``): a constant input passes
    unchanged. A thin wrapper of the Rust filter (``tme._core.LowPassFilter``),
    which it runs; thread-safe (a mutex guards the state).

    Parameters
    ----------
    n_channels : int
        Number of channels, in ``[1, MAX_CHANNELS]``.
    cutoff_hz : float
        Cut-off frequency, in ``(0, rate_hz / 2)``.
    rate_hz : float
        Sampling rate in Hz, in ``[0.001, 1e6]``.

    Raises
    ------
    tme.ConfigError
        For an argument out of its range (a negative ``n_channels`` too); the
        message names it.
    TypeError
        For an argument of the wrong type.

    Examples
    --------
    >>> import numpy as np
    >>> from tme.control import LowPassFilter
    >>> filt = LowPassFilter(3, cutoff_hz=1.0, rate_hz=100.0)
    >>> filt.step(np.zeros(3))
    array([0., 0., 0.])
    >>> y = filt.step(np.ones(3))  # a unit step: y = b0 on the first sample
    >>> bool(np.allclose(y, filt.b[0], rtol=1e-15))
    True
    """

    __slots__ = ("_inner",)

    def __init__(self, n_channels: int, cutoff_hz: float, rate_hz: float) -> None:
        self._inner = _core.LowPassFilter(
            _channel_count(n_channels), cutoff_hz, rate_hz
        )

    def step(self, x: ArrayLike) -> NDArray[np.float64]:
        """Filter one frame.

        Parameters
        ----------
        x : array_like of n_channels real numbers, any shape

        Returns
        -------
        ndarray of the shape of ``x``

        Raises
        ------
        TypeError
            If ``x`` is not an array-like of real numbers.
        tme.InputError
            If ``x`` has the wrong number of values or holds a NaN or an
            infinity (the state is then left unchanged).
        """
        return self._inner.step(x)

    def reset(self) -> None:
        """Forget the state: the next frame sets it to its own steady state."""
        self._inner.reset()

    @property
    def n_channels(self) -> int:
        """Number of channels."""
        return self._inner.n_channels

    @property
    def cutoff_hz(self) -> float:
        """Cut-off frequency in Hz."""
        return self._inner.cutoff_hz

    @property
    def rate_hz(self) -> float:
        """Sampling rate in Hz."""
        return self._inner.rate_hz

    @property
    def b(self) -> NDArray[np.float64]:
        """Numerator ``[b0, b1]``, as ``scipy.signal.butter`` returns it."""
        return self._inner.b

    @property
    def a(self) -> NDArray[np.float64]:
        """Denominator ``[1, a1]``, as ``scipy.signal.butter`` returns it."""
        return self._inner.a

    def __repr__(self) -> str:
        return repr(self._inner)


__all__ = [
    "MAX_CHANNELS",
    "Command",
    "CommandMapper",
    "ControlConfig",
    "Controller",
    "LowPassFilter",
]
