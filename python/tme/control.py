"""Real-time control with a fitted model: filter -> predictor -> command mapping.

The classes run the Rust core (``tme._core``), so a loop written in Python gives
exactly the commands of the same loop written in Rust (``tme_core::control``).
This module adds what is Python's to do: a dict configuration becomes JSON text
(``json.dumps``, NumPy scalars included) before the core reads it.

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
- :class:`Command`: one step's result; its ``flags`` has the bit
  :data:`FLAG_NOVEL_INPUT` when the input scored above the model's novelty
  threshold (the configuration's ``novelty`` guard, :mod:`tme.novelty`), and
  :data:`FLAG_SHIFT_MOVING` when the online adaptation's shift estimate (the
  configuration's ``adaptation``, :attr:`Controller.shift`) moved fast.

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
>>> ctrl.stats["steps"], ctrl.stats["invalid_inputs"], ctrl.stats["failed_predictions"]
(5, 1, 0)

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

import json
import math
import operator
import os
from typing import Any

import numpy as np

from . import _core
from ._core import FLAG_NOVEL_INPUT, FLAG_SHIFT_MOVING, Command
from .exceptions import ConfigError
from .lowpass import MAX_CHANNELS, LowPassFilter

#: Nesting depth past which a dict is refused (a real configuration has 3 levels;
#: a dict that contains itself would otherwise recurse forever).
_MAX_DEPTH = 32


def _config_error(key: str, expected: str, found: str) -> ConfigError:
    """The error the Rust core raises for a configuration value (``Error::Config``)."""
    where = f" `{key}`" if key else ""
    return ConfigError(
        f"control configuration{where}: expected {expected}, found {found}"
    )


def _join(path: str, key: str) -> str:
    return f"{path}.{key}" if path else key


def _integer_text(value: Any) -> str:
    """An integer for an error message, its repr cut after 40 characters."""
    text = repr(value)
    return f"the integer {text[:40]}" + ("..." if len(text) > 40 else "")


def _float_text(x: float) -> str:
    """A non-finite float as the Rust core writes it."""
    return "NaN" if math.isnan(x) else ("inf" if x > 0 else "-inf")


def _plain(value: Any, path: str, depth: int) -> Any:
    """``value`` as plain JSON data (dict with str keys, list, str, int, finite
    float, bool, None), NumPy scalars converted; a ``ConfigError`` naming the key path
    (``arm.forward.gain``, ``x[2]``) of the first value without a JSON form.

    An int beyond 64 bits becomes the nearest float (as JSON reads ``1e30``, so that
    the core then names its range); beyond the float range it is an error.
    """
    if depth > _MAX_DEPTH:
        raise _config_error(
            path,
            f"at most {_MAX_DEPTH} levels of nesting",
            "a deeper (or self-containing) structure",
        )
    if value is None or isinstance(value, bool):
        return value
    # numpy.bool_ is not a Python bool (nor an integer with a usable __index__).
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, str):
        value.encode("utf-8")  # a lone surrogate has no JSON form: UnicodeEncodeError
        return str.__str__(value)
    if isinstance(value, dict):
        out = {}
        for key, item in dict.items(value):
            if not isinstance(key, str):
                found = f"the key {key!r} (a {type(key).__qualname__})"
                raise _config_error(path, "string keys", found)
            key.encode("utf-8")
            key = str.__str__(key)
            out[key] = _plain(item, _join(path, key), depth + 1)
        return out
    if isinstance(value, list | tuple):
        return [_plain(v, f"{path}[{i}]", depth + 1) for i, v in enumerate(value)]
    is_float = isinstance(value, float)
    # int, and anything with __index__ (NumPy integers); bool was taken above.
    if not is_float and (isinstance(value, int) or hasattr(value, "__index__")):
        try:
            number = int.__int__(operator.index(value))
        except Exception:  # as the core's binding did: any failure, try a float
            number = None
        if number is not None and -(2**63) <= number < 2**64:
            return number
        try:
            x = float(value)
        except Exception:
            raise _config_error(path, "a finite number", _integer_text(value)) from None
        if not math.isfinite(x):
            raise _config_error(path, "a finite number", _integer_text(value))
        return x
    if is_float or hasattr(value, "__float__"):
        x = float(value)
        if not math.isfinite(x):
            raise _config_error(path, "a finite number", _float_text(x))
        return x
    raise _config_error(
        path,
        "a JSON value (dict, list, str, int, float, bool or None)",
        f"a {type(value).__qualname__}",
    )


def _core_config(config: Any) -> _core.ControlConfig:
    """The ``config`` argument of :class:`CommandMapper` and :class:`Controller`."""
    if isinstance(config, ControlConfig):
        return config._inner
    if isinstance(config, _core.ControlConfig):
        return config
    if isinstance(config, dict):
        return ControlConfig.from_dict(config)._inner
    raise TypeError(
        "`config`: expected a tme.control.ControlConfig or a dict, found a "
        f"{type(config).__qualname__}"
    )


class ControlConfig:
    """A validated control configuration.

    Loop rate, input filter, input scale, the four command channels (arm
    forward and backward, hand close and open: each a model output, a
    threshold and a gain), the limits and the holding assistance. The keys,
    their defaults and their valid values are listed in ``docs/control.md``.
    The Rust core validates it (``tme._core.ControlConfig`` holds the result).

    Create one with :meth:`from_json`, :meth:`load` or :meth:`from_dict`;
    there is no public constructor. Two configurations compare equal when
    every value is equal.

    Raises
    ------
    tme.ConfigError
        From every constructor, for a document that is not JSON, a missing or
        unknown key, a value of the wrong type or out of its range, or two
        channels on one output. The message names the key path (e.g.
        ``arm.forward.gain``), the expected and the found value.

    Examples
    --------
    >>> from tme.control import ControlConfig
    >>> d = {
    ...     "rate_hz": 100.0,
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
    ... }
    >>> cfg = ControlConfig.from_dict(d)
    >>> cfg
    ControlConfig(rate_hz=100.0, filter=none, holding=off)
    >>> cfg.to_dict()["hand"]["posture_max"]  # defaults are filled in
    1.0
    >>> ControlConfig.from_json(cfg.to_json()) == cfg
    True
    """

    __slots__ = ("_inner",)
    __hash__ = None  # type: ignore[assignment]

    _inner: _core.ControlConfig

    def __init__(self) -> None:
        raise TypeError("No constructor defined for ControlConfig")

    @staticmethod
    def _of(inner: _core.ControlConfig) -> ControlConfig:
        config = object.__new__(ControlConfig)
        config._inner = inner
        return config

    @staticmethod
    def from_json(text: str) -> ControlConfig:
        """Parse and validate a JSON document.

        Parameters
        ----------
        text : str

        Returns
        -------
        ControlConfig

        Raises
        ------
        tme.ConfigError
            If the text is not valid JSON (the message gives the line and
            column) or not a valid configuration.
        """
        return ControlConfig._of(_core.ControlConfig.from_json(text))

    @staticmethod
    def load(path: str | os.PathLike[str]) -> ControlConfig:
        """Read and validate a JSON file (at most 1 MiB).

        Parameters
        ----------
        path : str or path-like

        Returns
        -------
        ControlConfig

        Raises
        ------
        FileNotFoundError
            If the path does not exist; ``OSError`` for other I/O failures.
        tme.ConfigError
            If the file is not a valid configuration.
        """
        return ControlConfig._of(_core.ControlConfig.load(path))

    @staticmethod
    def from_dict(d: dict[str, Any]) -> ControlConfig:
        """Validate a dict of the same structure as the JSON document.

        Values may be dicts (str keys), lists, str, bool, None, int and float,
        NumPy scalars included. An int beyond 64 bits is read as the nearest
        float (as JSON reads ``1e30``), and then checked against its range.
        The dict goes to the Rust core as JSON text (``json.dumps``).

        Parameters
        ----------
        d : dict

        Returns
        -------
        ControlConfig

        Raises
        ------
        TypeError
            If ``d`` is not a dict.
        tme.ConfigError
            If a value has no JSON form (e.g. NaN, an object) or the
            configuration is not valid; the message names the key.

        Examples
        --------
        >>> import tme
        >>> from tme.control import ControlConfig
        >>> try:
        ...     ControlConfig.from_dict({"rate_hz": float("nan")})
        ... except tme.ConfigError as e:
        ...     print(e)
        control configuration `rate_hz`: expected a finite number, found NaN
        """
        if not isinstance(d, dict):
            raise TypeError(f"`d`: expected a dict, found a {type(d).__qualname__}")
        text = json.dumps(_plain(d, "", 0), allow_nan=False)
        return ControlConfig.from_json(text)

    def to_json(self) -> str:
        """The configuration as a JSON document, every key written.

        Returns
        -------
        str
        """
        return self._inner.to_json()

    def to_dict(self) -> dict[str, Any]:
        """The configuration as a dict, every key written (defaults included).

        Returns
        -------
        dict
        """
        return self._inner.to_dict()

    @property
    def rate_hz(self) -> float:
        """The loop rate in Hz (one step every ``1 / rate_hz`` seconds)."""
        return self._inner.rate_hz

    def __eq__(self, other: object) -> bool:
        if isinstance(other, ControlConfig):
            return self._inner == other._inner
        return NotImplemented

    def __repr__(self) -> str:
        return repr(self._inner)


class CommandMapper(_core.CommandMapper):
    """Maps predicted activations to commands.

    Per step, with ``dt = 1 / rate_hz`` and ``u_c = gain_c * max(a[output_c]
    - threshold_c, 0)``: ``arm_velocity = clip(u_forward - u_backward,
    -max_velocity, max_velocity)``, ``hand_rate = clip(u_close - u_open,
    -max_rate, max_rate)`` (opening suppressed while holding),
    ``hand_posture = clip(hand_posture + hand_rate * dt, posture_min,
    posture_max)``. Holding assistance: ``"free"`` + contact -> ``"holding"``;
    ``"holding"`` -> ``"releasing"`` when ``a[open.output] >
    release_threshold``; ``"releasing"`` -> ``"free"`` once contact ends.
    The mapping runs in Rust (``tme._core.CommandMapper``, which this class
    extends).

    Parameters
    ----------
    config : ControlConfig or dict

    Raises
    ------
    tme.ConfigError
        For an invalid configuration.
    TypeError
        For a ``config`` of another type.

    Examples
    --------
    >>> import numpy as np
    >>> from tme.control import CommandMapper, ControlConfig
    >>> cfg = ControlConfig.from_dict({
    ...     "rate_hz": 100.0,
    ...     "arm": {"forward": {"output": 0, "threshold": 0.2, "gain": 0.5},
    ...             "backward": {"output": 1, "threshold": 0.2, "gain": 0.5},
    ...             "max_velocity": 0.25},
    ...     "hand": {"close": {"output": 2, "threshold": 0.2, "gain": 1.5},
    ...              "open": {"output": 3, "threshold": 0.2, "gain": 1.5},
    ...              "max_rate": 1.0},
    ... })
    >>> mapper = CommandMapper(cfg)
    >>> cmd = mapper.step(np.array([0.6, 0.0, 0.5, 0.0]))
    >>> [round(v, 12) for v in (cmd.arm_velocity, cmd.hand_rate, cmd.hand_posture)]
    [0.2, 0.45, 0.0045]
    >>> mapper.step(np.array([np.nan, 0.0, 0.0, 0.0])).valid
    False
    """

    __slots__ = ()

    def __new__(cls, config: ControlConfig | dict[str, Any]) -> CommandMapper:
        return super().__new__(cls, _core_config(config))


class Controller(_core.Controller):
    """Filter, predictor and mapper in one :meth:`step`.

    Per step: the frame is low-pass filtered (if the configuration has a
    filter), multiplied by ``input_scale``, predicted by the model, and the
    activations are mapped to a :class:`Command`. The step runs in Rust
    (``tme._core.Controller``, which this class extends) without allocating
    (apart from the returned Python objects) and keeps the GIL; reading a
    model file (``model`` a path) releases it. Thread-safe (a mutex guards the
    state; a frame must not be changed by another thread while :meth:`step`
    reads it).

    Parameters
    ----------
    model : str, path-like, bytes or Predictor
        A model file's path, its bytes (e.g. ``estimator.to_bytes()``), or a
        loaded :class:`tme.Predictor` (its model is shared, not copied).
    config : ControlConfig or dict

    Raises
    ------
    tme.ConfigError
        For an invalid configuration, or one whose outputs the model does not
        have (a tlr classifier has none).
    tme.ModelFormatError, tme.ModelFileNotFoundError, OSError
        As :meth:`tme.Predictor.load` and :meth:`tme.Predictor.from_bytes`.
    TypeError
        For a ``model`` or ``config`` of another type.

    Examples
    --------
    >>> import numpy as np, tme
    >>> from tme.control import Controller
    >>> rng = np.random.default_rng(0)
    >>> X, Y = rng.normal(size=(100, 2, 3)), rng.normal(size=(100, 4))
    >>> cfg = {
    ...     "rate_hz": 100.0,
    ...     "filter": {"cutoff_hz": 2.0},
    ...     "arm": {"forward": {"output": 0, "threshold": 0.2, "gain": 0.5},
    ...             "backward": {"output": 1, "threshold": 0.2, "gain": 0.5},
    ...             "max_velocity": 0.25},
    ...     "hand": {"close": {"output": 2, "threshold": 0.2, "gain": 1.5},
    ...              "open": {"output": 3, "threshold": 0.2, "gain": 1.5},
    ...              "max_rate": 1.0},
    ... }
    >>> ctrl = Controller(tme.TensorRidge().fit(X, Y).to_bytes(), cfg)
    >>> ctrl
    Controller(kind='trr', input_shape=(2, 3), n_outputs=4, rate_hz=100.0)
    >>> commands = [ctrl.step(x) for x in X[:10]]
    >>> all(c.valid for c in commands), ctrl.step(X[0, :1]).valid
    (True, False)
    >>> ctrl.stats["steps"], ctrl.stats["invalid_inputs"]
    (11, 1)
    """

    __slots__ = ()

    def __new__(
        cls,
        model: str | os.PathLike[str] | bytes | _core.Predictor,
        config: ControlConfig | dict[str, Any],
    ) -> Controller:
        return super().__new__(cls, model, _core_config(config))

    @property
    def config(self) -> ControlConfig:  # type: ignore[override]
        """The configuration."""
        return ControlConfig._of(super().config)


__all__ = [
    "FLAG_NOVEL_INPUT",
    "FLAG_SHIFT_MOVING",
    "MAX_CHANNELS",
    "Command",
    "CommandMapper",
    "ControlConfig",
    "Controller",
    "LowPassFilter",
]
