"""The simulated teleoperation study of the TME paper (Tables III and IV): virtual
participants drive an arm and a hand through tme.control (docs/control.md)."""

from __future__ import annotations

# Each module's __all__ is its public API; the package exports their union.
from . import participant, report, study, trial, world
from .participant import *  # noqa: F403
from .report import *  # noqa: F403
from .study import *  # noqa: F403
from .trial import *  # noqa: F403
from .world import *  # noqa: F403

__all__ = [
    *participant.__all__,
    *report.__all__,
    *study.__all__,
    *trial.__all__,
    *world.__all__,
]
