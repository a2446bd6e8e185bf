"""Reproductions of the experiments of the TME paper.

:mod:`tme.experiments.shapes`
    The 2-D shapes experiment (Jaquier, Haschke, Calinon, arXiv 1902.11104): weight
    recovery of the vector mixture of experts and the tensor mixture of experts for
    a cross gate and disk / T-shape experts, the Figure 3-like image grid and the
    Figure 4-like sample-size and noise sweeps. Figures need the optional
    ``plots`` extra (matplotlib); the numbers do not.
:mod:`tme.experiments.tmg`
    The tactile-myography comparison on simulated participants (Tables I-II,
    Figure 6): RR, ME, GP, TRR and TME, hyperparameters by grouped cross-validation,
    TRR and TME timed through the Rust Predictor.
:mod:`tme.experiments.teleop`
    The simulated teleoperation study (Tables III-IV): virtual participants drive a
    1-D arm and a hand through :class:`tme.control.Controller` with TME and RR in
    the paper's 8 tasks, with and without holding assistance.
"""

from __future__ import annotations

import importlib
from types import ModuleType

__all__ = ["shapes", "teleop", "tmg"]


def __getattr__(name: str) -> ModuleType:
    # Lazy: ``python -m tme.experiments.shapes`` must not find the module
    # already imported by its package.
    if name in __all__:
        return importlib.import_module(f"{__name__}.{name}")
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
