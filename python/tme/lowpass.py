"""The online low-pass filter of the control loop: the Rust filter
(``tme._core.LowPassFilter``) with the checks of its Python arguments (docs/control.md,
"The loop"). Re-exported by :mod:`tme.control`."""

from __future__ import annotations

import operator
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import _core
from .exceptions import ConfigError

__all__ = ["MAX_CHANNELS", "LowPassFilter"]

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
