"""Argument checks shared by the data sets: integers, participant identifiers and
sampling rates; a bad value raises ValueError naming the argument."""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["check_participant", "check_rate", "is_integer"]


def is_integer(value: Any) -> bool:
    """Whether ``value`` is a Python or NumPy integer (a bool is not)."""
    return not isinstance(value, bool) and isinstance(value, (int, np.integer))


def check_participant(participant: Any) -> int:
    """A participant identifier: an integer >= 0."""
    if not is_integer(participant):
        raise ValueError(f"participant must be an integer; found {participant!r}")
    if participant < 0:
        raise ValueError(f"participant must be >= 0; found {participant}")
    return int(participant)


def check_rate(rate_hz: Any) -> float:
    """A sampling rate (Hz): a finite number > 0."""
    if not (np.isfinite(rate_hz) and rate_hz > 0):
        raise ValueError(f"rate_hz must be > 0; found {rate_hz!r}")
    return float(rate_hz)
