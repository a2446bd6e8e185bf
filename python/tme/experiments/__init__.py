"""Reproductions of the experiments of the TME paper on simulated data: ``shapes``,
``tmg`` and ``teleop``, and the helpers they share (``common``)."""

from __future__ import annotations

import importlib
from types import ModuleType

__all__ = ["common", "shapes", "teleop", "tmg"]


def __getattr__(name: str) -> ModuleType:
    # Lazy: importing the package (or one experiment) does not import the others.
    if name in __all__:
        return importlib.import_module(f"{__name__}.{name}")
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
