"""The 2-D shapes experiment of the TME paper (arXiv 1902.11104, Figures 3 and 4):
recovery of known gate and expert weights by ME and TME (docs/reproduction.md)."""

from __future__ import annotations

# Each module's __all__ is its public API; the package exports their union.
from . import recovery, report, settings, sweeps
from .recovery import *  # noqa: F403
from .report import *  # noqa: F403
from .settings import *  # noqa: F403
from .sweeps import *  # noqa: F403

__all__ = [
    *recovery.__all__,
    *report.__all__,
    *settings.__all__,
    *sweeps.__all__,
]
