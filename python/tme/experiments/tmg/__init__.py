"""The tactile-myography comparison of the TME paper (Tables I and II, Figure 6):
RR, ME, GP, TRR and TME on simulated participants (docs/reproduction.md)."""

from __future__ import annotations

# Each module's __all__ is its public API; the package exports their union.
from . import methods, report, settings, study
from .methods import *  # noqa: F403
from .report import *  # noqa: F403
from .settings import *  # noqa: F403
from .study import *  # noqa: F403

__all__ = [
    *methods.__all__,
    *report.__all__,
    *settings.__all__,
    *study.__all__,
]
