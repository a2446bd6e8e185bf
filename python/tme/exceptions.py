"""Exceptions and warnings of tme.

One root, :class:`TmeError`; errors caused by what the caller passed also subclass
ValueError, so ``except ValueError`` keeps working.
"""

from __future__ import annotations

__all__ = [
    "CollapsedExpertWarning",
    "ConfigError",
    "InputError",
    "ModelFileNotFoundError",
    "ModelFormatError",
    "PathError",
    "TmeError",
    "UnsupportedOperationError",
]


class TmeError(Exception):
    """Root of every error raised by tme itself."""


class ModelFormatError(TmeError, ValueError):
    """A model file (or its bytes) is not a valid tme model file, format v1.

    The message names the tensor or metadata key, what was expected and what was
    found. Raised by the reader (the Rust core), it also carries ``kind``, which
    check failed (``"invalid_metadata"``, ``"covariance"``, ``"too_large"``, ...:
    docs/format.md lists them), and ``subject``, the tensor or key concerned (or
    None).
    """

    kind: str | None = None
    subject: str | None = None


class ModelFileNotFoundError(TmeError, FileNotFoundError):
    """A model file path does not exist."""


class PathError(TmeError, OSError):
    """A path names something tme cannot read or write there: not a regular file
    (a directory, a FIFO, a device) where a file is read or replaced, an output
    that is one of the inputs, or an output whose directory does not exist.

    Nothing was read from it or written to it. The message names the path and
    what it is.
    """


class InputError(TmeError, ValueError):
    """A sample or output buffer handed to a predictor has the wrong shape, dtype
    or layout, or holds a NaN or an infinite value; the message says what was
    expected and what was found."""


class ConfigError(TmeError, ValueError):
    """A control configuration (:mod:`tme.control`) is not valid: not JSON, a
    missing or unknown key, a value of the wrong type or out of its range, two
    channels on one output, or an output the model does not have.

    The message names the key (as a dotted path such as ``arm.forward.gain``),
    what was expected and what was found.
    """


class UnsupportedOperationError(TmeError, TypeError):
    """The model's kind does not offer this operation, e.g. the predictive
    covariance of a tlr model, or class probabilities of a regression model."""


class CollapsedExpertWarning(UserWarning):
    """An expert of a mixture received (almost) no responsibility during EM.

    The expert is kept: its weights shrink towards the penalty's minimum and its
    covariance widens, so it stays finite and rarely wins the gate.
    """
