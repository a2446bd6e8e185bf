"""The inference-only runtime: model files into the Rust core, prediction and the
control loop, without scikit-learn or SciPy (docs/deploy.md).

``import tme.runtime`` imports NumPy, safetensors and the compiled core only, so a
process that predicts (a ROS node, a worker) starts in a fraction of the time of
``import tme`` with its estimators (``benches/python/bench_import.py``).

Examples
--------
>>> from tme import runtime
>>> runtime.load("no-such-model.tme")  # doctest: +ELLIPSIS
Traceback (most recent call last):
...
tme.exceptions.ModelFileNotFoundError: [Errno 2] cannot read model file: ...
"""

from __future__ import annotations

import os

from ._core import Predictor
from .control import (
    MAX_CHANNELS,
    Command,
    CommandMapper,
    ControlConfig,
    Controller,
    LowPassFilter,
)
from .exceptions import ConfigError, InputError, ModelFormatError, PathError, TmeError
from .io import read_model

__all__ = [
    "MAX_CHANNELS",
    "Command",
    "CommandMapper",
    "ConfigError",
    "ControlConfig",
    "Controller",
    "InputError",
    "LowPassFilter",
    "ModelFormatError",
    "PathError",
    "Predictor",
    "TmeError",
    "from_bytes",
    "load",
    "read_model",
]


def load(path: str | os.PathLike[str]) -> Predictor:
    """The model file at ``path`` loaded into the Rust core, ready to predict.

    Unlike :func:`tme.load`, which returns the fitted estimator, this returns the
    core's :class:`Predictor` and imports no estimator.

    Raises
    ------
    tme.ModelFormatError
        For a file that is not a valid model file.
    tme.PathError, tme.ModelFileNotFoundError
        For a path that is not a regular file, or none (a FileNotFoundError).
    """
    return Predictor.load(path)


def from_bytes(data: bytes) -> Predictor:
    """A model file's bytes loaded into the Rust core (see :func:`load`)."""
    return Predictor.from_bytes(data)
