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

from ._core import Command, CommandMapper, ControlConfig, Controller, LowPassFilter

__all__ = [
    "Command",
    "CommandMapper",
    "ControlConfig",
    "Controller",
    "LowPassFilter",
]
