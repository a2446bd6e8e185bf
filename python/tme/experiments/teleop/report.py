"""What the teleoperation study reports: the tables of successes, failure causes,
times and models, the CSV of the trials, the plot of one trial, and ``tme teleop``."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from ...datasets.tmg import TELEOP_MOVEMENTS, describe_simulator
from ..common import (
    markdown_table,
    progress_lines,
    pyplot,
    report_writer,
    save_figure,
    write_rows_csv,
    write_tables,
)
from .study import TeleopResult, TeleopSettings, run_teleop
from .trial import TrialResult
from .world import CAUSES, OBJECTS, WorldConfig

__all__ = [
    "CSV_COLUMNS",
    "describe",
    "failure_counts",
    "plot_trial",
    "reproduce",
    "table_failures",
    "table_rows",
    "table_success",
    "table_times",
    "table_training",
    "write_csv",
]


def _tasks_in(result: TeleopResult) -> list[str]:
    seen: list[str] = []
    for t in result.trials:
        if t.task not in seen:
            seen.append(t.task)
    return seen


def _trials(
    result: TeleopResult,
    method: str | None = None,
    task: str | None = None,
    holding: bool | None = None,
) -> list[TrialResult]:
    """The trials of ``result`` (in order) of this method, task and assistance
    (each when given)."""
    return [
        t
        for t in result.trials
        if (method is None or t.method == method)
        and (task is None or t.task == task)
        and (holding is None or t.holding is holding)
    ]


def _method_cells(
    result: TeleopResult, cell: Callable[[list[TrialResult]], str], **where: Any
) -> list[str]:
    """``cell`` of the trials of each method (in table order) selected by ``where``
    (see :func:`_trials`)."""
    return [cell(_trials(result, m, **where)) for m in result.settings.methods]


def table_success(result: TeleopResult) -> str:
    """Table III: successes / trials per task (object, location, assistance).

    Parameters
    ----------
    result : TeleopResult

    Returns
    -------
    str
        Markdown, one row per task and a total row, one column per method.
    """
    methods = result.settings.methods
    rows: list[list[str]] = []

    def cell(trials: list[TrialResult]) -> str:
        n = len(trials)
        k = sum(t.success for t in trials)
        return f"{k}/{n} ({100.0 * k / n:.0f} %)" if n else "-"

    for name in _tasks_in(result):
        first = next(t for t in result.trials if t.task == name)
        label = next(o.label for o in OBJECTS if o.name == first.obj)
        cells = _method_cells(result, cell, task=name)
        holds = "yes" if first.holding else "no"
        rows.append([name, label, first.location, holds, *cells])
    for holding in (True, False):
        cells = _method_cells(result, cell, holding=holding)
        name = f"all, {'with' if holding else 'without'} assistance"
        rows.append([name, "", "", "", *cells])
    rows.append(["**all**", "", "", "", *_method_cells(result, cell)])
    header = ["task", "object", "location", "holding assistance", *methods]
    return markdown_table(header, rows)


def failure_counts(result: TeleopResult) -> list[dict[str, Any]]:
    """Per method and assistance: trials, successes and failures by cause."""
    rows = []
    for m in result.settings.methods:
        for holding in (True, False):
            trials = _trials(result, m, holding=holding)
            if not trials:
                continue
            row: dict[str, Any] = {
                "method": m,
                "holding": holding,
                "trials": len(trials),
                "successes": sum(t.success for t in trials),
            }
            for c in CAUSES:
                row[c] = sum(t.cause == c for t in trials)
            rows.append(row)
    return rows


def table_failures(result: TeleopResult) -> str:
    """Table IV: failures by cause (grasping, moving, releasing) per method.

    Parameters
    ----------
    result : TeleopResult

    Returns
    -------
    str
        Markdown; per method and holding assistance the trials, the successes and
        the failures per cause (successes + failures = trials).
    """
    rows = [
        [
            row["method"],
            "yes" if row["holding"] else "no",
            row["trials"],
            row["successes"],
            *(row[c] for c in CAUSES),
        ]
        for row in failure_counts(result)
    ]
    header = ["method", "holding assistance", "trials", "successes", *CAUSES]
    return markdown_table(header, rows)


def table_times(result: TeleopResult) -> str:
    """Task completion times (s) of the successful trials, per task and method.

    Parameters
    ----------
    result : TeleopResult

    Returns
    -------
    str
        Markdown; mean +- std (ddof 0) and the number of successes per cell.
    """
    methods = result.settings.methods
    rows: list[list[str]] = []

    def cell(trials: list[TrialResult]) -> str:
        times = np.array([t.completion_s for t in trials if t.success])
        if not times.size:
            return "-"
        return f"{times.mean():.1f} +- {times.std():.1f} (n={times.size})"

    for name in _tasks_in(result):
        rows.append([name, *_method_cells(result, cell, task=name)])
    rows.append(["**all**", *_method_cells(result, cell)])
    return markdown_table(["task", *methods], rows)


def table_training(result: TeleopResult) -> str:
    """Per-method training summary: offline RMSE on the transitions, time, choices."""
    trained = [m for m in result.settings.methods if m != "oracle"]
    rows: list[list[str]] = []
    for m in result.settings.methods:
        dec = np.array([t.decoding_rmse for t in _trials(result, m)], dtype=float)
        dec_s = f"{np.nanmean(dec):.3f}" if np.isfinite(dec).any() else "-"
        if m not in trained:
            rows.append([m, "-", "-", "true activations", dec_s, "-"])
            continue
        rmse = np.array([tr["offline_rmse"][m] for tr in result.training])
        secs = np.array([tr["train_time"][m] for tr in result.training])
        hp = sorted({json.dumps(tr["hyperparameters"][m]) for tr in result.training})
        warned = sorted({w for tr in result.training for w in tr["warnings"][m]})
        rows.append(
            [
                m,
                f"{rmse.mean():.4f} +- {rmse.std():.4f}",
                f"{secs.mean():.1f} +- {secs.std():.1f}",
                "; ".join(hp),
                dec_s,
                ", ".join(warned) or "none",
            ]
        )
    header = [
        "method",
        "offline RMSE (transitions, mean +- std)",
        "training time (s)",
        "hyperparameters",
        "closed-loop decoding RMSE",
        "fit warnings",
    ]
    return markdown_table(header, rows)


def describe(result: TeleopResult) -> str:
    """Settings of a run, as a few markdown lines."""
    s = result.settings
    w = s.world
    used = "all" if s.max_train is None else f"at most {s.max_train}"
    return "\n".join(
        [
            "Simulated teleoperation (virtual participants of tme.datasets.tmg, NOT "
            f"the paper's): {s.n_participants} participant"
            f"{'s' if s.n_participants != 1 else ''} x "
            f"{len(_tasks_in(result))} tasks x {len(s.methods)} controllers "
            f"({', '.join(s.methods)}); {s.rate_hz:g} Hz control, "
            f"{s.task_s:g} s per task; seed {s.seed}. "
            + describe_simulator(s.parameters),
            f"World: start {w.start_m} m, objects at {w.object_m} m, A at "
            f"{w.location_a_m} m, B at {w.location_b_m} m (zone +-"
            f"{w.place_tolerance_m} m); objects "
            + ", ".join(f"{o.label} {100 * o.diameter_m:g} cm" for o in OBJECTS)
            + ".",
            "Training: teleoperation protocol (4 movements x 3, 2 s transitions), "
            f"activation and relaxation samples ({used}); TME 4 "
            f"experts from the movement labels, ranks {list(s.tme_ranks)}; RR "
            f"alpha in {list(s.rr_alphas)} (grouped CV when > 1).",
            f"Total time {result.total_time:.1f} s.",
        ]
    )


#: Columns of :func:`table_rows` and :func:`write_csv`.
CSV_COLUMNS = (
    "participant",
    "method",
    "task",
    "object",
    "location",
    "holding",
    "success",
    "cause",
    "completion_s",
    "lift_s",
    "grasp_attempts",
    "duration_s",
    "steps",
    "invalid_inputs",
    "failed_predictions",
    "decoding_rmse",
)


def table_rows(result: TeleopResult) -> list[dict[str, Any]]:
    """One dict per trial, keys :data:`CSV_COLUMNS`."""
    return [
        {
            "participant": t.participant,
            "method": t.method,
            "task": t.task,
            "object": t.obj,
            "location": t.location,
            "holding": t.holding,
            "success": t.success,
            "cause": t.cause,
            "completion_s": float(t.completion_s),
            "lift_s": float(t.lift_s),
            "grasp_attempts": t.grasp_attempts,
            "duration_s": float(t.duration_s),
            "steps": t.steps,
            "invalid_inputs": t.invalid_inputs,
            "failed_predictions": t.failed_predictions,
            "decoding_rmse": float(t.decoding_rmse),
        }
        for t in result.trials
    ]


def write_csv(result: TeleopResult, path: str | Path) -> Path:
    """Write :func:`table_rows` as CSV (floats in full precision).

    Parameters
    ----------
    result : TeleopResult
    path : str or path-like

    Returns
    -------
    pathlib.Path
    """
    return write_rows_csv(table_rows(result), CSV_COLUMNS, path)


def plot_trial(
    traces: dict[str, dict[str, Any]], path: str | Path, title: str = ""
) -> Path:
    """One trial per method: activations (true vs decoded), arm and hand.

    Parameters
    ----------
    traces : dict
        Method -> trace of :func:`run_trial` (``record=True``).
    path : str or path-like
        Output PNG.
    title : str
        Figure title.

    Returns
    -------
    pathlib.Path

    Raises
    ------
    ValueError
        When ``traces`` is empty.
    """
    traces = {m: tr for m, tr in traces.items() if tr}
    if not traces:
        raise ValueError("no trace to plot")
    plt = pyplot()
    n_movements = len(TELEOP_MOVEMENTS)
    rows = n_movements + 2
    fig, axes = plt.subplots(
        rows,
        len(traces),
        figsize=(5 * len(traces), 11),
        sharex="col",
        squeeze=False,
        layout="constrained",
    )
    w = WorldConfig()
    for col, (method, tr) in enumerate(traces.items()):
        t = np.asarray(tr["t"])
        for j in range(n_movements):
            ax = axes[j, col]
            ax.plot(t, tr["intention"][:, j], color="0.6", lw=0.8, label="intended")
            ax.plot(t, tr["activation"][:, j], color="k", lw=1.1, label="muscle")
            dec = tr["decoded"][:, j]
            if np.isfinite(dec).any():
                ax.plot(t, dec, color="C3", lw=0.9, label="decoded")
            ax.axhline(0.2, color="C0", lw=0.5, ls=":")
            ax.set_ylim(-0.3, 1.5)
            ax.grid(True, alpha=0.3)
            if col == 0:
                ax.set_ylabel(TELEOP_MOVEMENTS[j].replace("_", "\n"), fontsize=8)
        axes[0, col].set_title(method, fontsize=10)
        axes[0, col].legend(fontsize=7, loc="upper right", ncol=3)
        ax = axes[n_movements, col]
        ax.plot(t, tr["x"], color="k", lw=1.1)
        for y, name in (
            (w.object_m, "object"),
            (w.location_a_m, "A"),
            (w.location_b_m, "B"),
        ):
            ax.axhline(y, color="C2", lw=0.6, ls="--")
            ax.text(t[0], y, f" {name}", fontsize=7, va="bottom", color="C2")
        held = np.asarray(tr["held"], dtype=bool)
        if held.any():
            ax.fill_between(
                t, -0.1, 0.7, where=held, color="C1", alpha=0.15, label="held"
            )
            ax.legend(fontsize=7, loc="upper right")
        ax.set_ylim(-0.1, 0.7)
        ax.grid(True, alpha=0.3)
        if col == 0:
            ax.set_ylabel("arm (m)", fontsize=8)
        ax = axes[n_movements + 1, col]
        ax.plot(t, tr["posture"], color="k", lw=1.1, label="posture")
        holding = np.asarray(tr["hold"]) == "holding"
        if holding.any():
            ax.fill_between(
                t, 0, 1, where=holding, color="C0", alpha=0.15, label="holding"
            )
        ax.set_ylim(-0.05, 1.05)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7, loc="upper right")
        ax.set_xlabel("time (s)")
        if col == 0:
            ax.set_ylabel("hand posture\n(0 open, 1 closed)", fontsize=8)
    if title:
        fig.suptitle(title, fontsize=10)
    return save_figure(fig, path, dpi=90)


def reproduce(
    settings: TeleopSettings,
    out: str | Path | None = None,
    quiet: bool = False,
    stream: TextIO | None = None,
) -> TeleopResult:
    """What ``tme teleop`` does: run the study, print the tables, write the files.

    Parameters
    ----------
    settings : TeleopSettings
    out : path, optional
        Folder for ``teleop_trials.csv`` and ``teleop_trial.png`` (created first).
    quiet : bool, default=False
        No progress bar, no printed tables.
    stream : file-like, optional
        Where the tables go (default: standard output).

    Returns
    -------
    TeleopResult
    """
    folder = None if out is None else Path(out)
    if folder is not None:
        folder.mkdir(parents=True, exist_ok=True)
    with progress_lines(
        settings.n_participants, "teleop participants", quiet
    ) as progress:
        result = run_teleop(settings, progress=progress)
    write = report_writer(quiet, stream)
    write_tables(
        write,
        describe(result),
        [
            ("Success per task (Table III-like)", table_success(result)),
            ("Failure causes (Table IV-like)", table_failures(result)),
            ("Completion time of the successful tasks (s)", table_times(result)),
            ("Models", table_training(result)),
        ],
    )
    if folder is not None:
        write()
        write("wrote", write_csv(result, folder / "teleop_trials.csv"))
        try:
            title = (
                f"participant 0, {result.plot_task}: activations, arm and hand "
                "(simulated)"
            )
            write(
                "wrote", plot_trial(result.traces, folder / "teleop_trial.png", title)
            )
        except (ImportError, ValueError) as exc:
            write(f"figure skipped: {exc}")
    return result
