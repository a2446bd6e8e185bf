"""The tactile-myography comparison of the TME paper (Tables I and II, Figure 6):
RR, ME, GP, TRR and TME on simulated participants (docs/reproduction.md)."""

from __future__ import annotations

from .methods import MethodRun, ParticipantData, cv_groups, fit_method
from .report import (
    CSV_COLUMNS,
    describe,
    plot_predictions,
    read_csv,
    reproduce,
    table_rmse,
    table_rows,
    table_times,
    write_csv,
)
from .settings import METHODS, QUICK, TmgSettings, parameters_from_json
from .study import MethodFit, TmgResult, activation_rmse, run_tmg

__all__ = [
    "CSV_COLUMNS",
    "METHODS",
    "QUICK",
    "MethodFit",
    "MethodRun",
    "ParticipantData",
    "TmgResult",
    "TmgSettings",
    "activation_rmse",
    "cv_groups",
    "describe",
    "fit_method",
    "parameters_from_json",
    "plot_predictions",
    "read_csv",
    "reproduce",
    "run_tmg",
    "table_rmse",
    "table_rows",
    "table_times",
    "write_csv",
]
