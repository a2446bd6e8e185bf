"""The 2-D shapes experiment of the TME paper (arXiv 1902.11104, Figures 3 and 4):
recovery of known gate and expert weights by ME and TME (docs/reproduction.md)."""

from __future__ import annotations

from .recovery import (
    ModelFit,
    ShapesData,
    ShapesResult,
    dense_weights,
    fit_one,
    run_shapes,
    true_weights,
)
from .report import (
    TABLE_COLUMNS,
    describe,
    plot_sweeps,
    plot_weights,
    reproduce,
    results_table,
    table_rows,
    write_csv,
)
from .settings import (
    DATA_DRIVEN_INITS,
    EXPERT_SHAPES,
    GATE_SHAPE,
    MATCHINGS,
    PROTOCOLS,
    QUICK,
    SWEEP_SIZES,
    ShapesSettings,
)
from .sweeps import SweepPoint, SweepResult, run_sweeps

__all__ = [
    "DATA_DRIVEN_INITS",
    "EXPERT_SHAPES",
    "GATE_SHAPE",
    "MATCHINGS",
    "PROTOCOLS",
    "QUICK",
    "SWEEP_SIZES",
    "TABLE_COLUMNS",
    "ModelFit",
    "ShapesData",
    "ShapesResult",
    "ShapesSettings",
    "SweepPoint",
    "SweepResult",
    "dense_weights",
    "describe",
    "fit_one",
    "plot_sweeps",
    "plot_weights",
    "reproduce",
    "results_table",
    "run_shapes",
    "run_sweeps",
    "table_rows",
    "true_weights",
    "write_csv",
]
