"""What the tactile-myography comparison reports: Tables I and II, the CSV of the
fits, the Figure 6-like plot and ``tme reproduce tmg``, which prints and writes them."""

from __future__ import annotations

import csv
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ...datasets.tmg import MOVEMENTS, N_REPETITIONS, describe_simulator
from ..common import (
    markdown_table,
    progress_lines,
    pyplot,
    save_figure,
    write_rows_csv,
    write_tables,
)
from .settings import TmgSettings
from .study import TmgResult, run_tmg

__all__ = [
    "CSV_COLUMNS",
    "describe",
    "plot_predictions",
    "read_csv",
    "reproduce",
    "table_rmse",
    "table_rows",
    "table_times",
    "write_csv",
]

#: Columns of :func:`table_rows`, :func:`write_csv` and :func:`read_csv`.
CSV_COLUMNS = (
    "participant",
    "method",
    "rmse",
    "hyperparameters",
    "train_time_s",
    "test_time_ms",
    "timed_with_predictor",
    "n_train",
    "n_train_used",
    "cv",
    "warnings",
)


def _mean_std(values: NDArray) -> str:
    return f"{np.mean(values):.4f} +- {np.std(values):.4f}" if values.size else "-"


def table_rmse(result: TmgResult) -> str:
    """Table I: test RMSE mean +- std over participants, and wins, per method.

    Parameters
    ----------
    result : TmgResult

    Returns
    -------
    str
        Markdown: a header, a separator and one line per method; the standard
        deviation is over participants (ddof 0); ``wins`` counts the participants
        on which the method has the lowest RMSE.
    """
    wins = result.wins()
    n = len({f.participant for f in result.fits})
    rows = []
    for m in result.settings.methods:
        fits = result.fits_of(m)
        chosen = sorted({json.dumps(f.hyperparameters) for f in fits})
        hp = "; ".join(chosen) if m != "GP" else "optimised (marginal likelihood)"
        rows.append([m, _mean_std(result.rmse(m)), wins[m], n, hp.replace("|", "/")])
    header = ["method", "test RMSE (mean +- std)", "wins", "participants"]
    return markdown_table([*header, "hyperparameters"], rows)


def table_times(result: TmgResult) -> str:
    """Table II: training time and test time per sample, per method.

    Parameters
    ----------
    result : TmgResult

    Returns
    -------
    str
        Markdown: training time (s, CV included; mean +- std over participants),
        test time per sample (ms; mean +- std) and how it was measured.
    """
    rows = []
    for m in result.settings.methods:
        fits = result.fits_of(m)
        train = np.array([f.train_time for f in fits])
        test = np.array([f.test_time_ms for f in fits])
        how = (
            "Rust Predictor.predict_one"
            if all(f.timed_with_predictor for f in fits)
            else "estimator.predict, one sample"
        )
        rows.append(
            [
                m,
                f"{np.mean(train):.2f} +- {np.std(train):.2f}",
                f"{np.mean(test):.4f} +- {np.std(test):.4f}",
                how,
            ]
        )
    header = ["method", "training time (s)", "test time per sample (ms)", "timed with"]
    return markdown_table(header, rows)


_SPLIT_TEXT = {
    "paper": "train on rest and full activation, test on the transitions",
    "repetition": "train on rest and full activation of the first "
    f"{N_REPETITIONS - 1} repetitions, test on the transitions of the last "
    "(centred with the training repetitions' mean)",
    "redonned": "train on rest and full activation of one session, test on the "
    "transitions of a second session with the bracelet re-donned (centred with "
    "the first session's mean)",
}


def describe(result: TmgResult) -> str:
    """Settings and notes of a run, as a few markdown lines."""
    s = result.settings
    gp = (
        f" GP trained on at most {s.max_train_gp} training samples taken "
        "evenly in time (exact GP is cubic in N)."
        if "GP" in s.methods
        else ""
    )
    unit = "repetition" if s.cv_folds <= N_REPETITIONS else "stimulus cycle"
    params = " " + describe_simulator(s.parameters)
    return "\n".join(
        [
            f"Simulated tactile myography (tme.datasets.tmg, NOT the paper's data): "
            f"{s.n_participants} virtual participants, {s.rate_hz:g} Hz, "
            f"seed {s.seed}; {_SPLIT_TEXT[s.split]}; frames low-passed (1 Hz), "
            f"centred and divided by their training std.{params}",
            "Reference: the participants' own activation, low-passed like the "
            "frames, is at RMSE "
            f"{_mean_std(np.asarray(result.activation_rmse))} from the "
            "stimulus on the test samples (the lag of the participant and of the "
            "filter); a method that recovered it exactly would score this.",
            f"Hyperparameters by GroupKFold({s.cv_folds}) by {unit} (negative "
            f"RMSE): RR alpha in {list(s.rr_alphas)}, ME alpha in "
            f"{list(s.me_alphas)}, TRR rank in {list(s.trr_ranks)}, TME "
            f"(gate, expert) rank in {[list(r) for r in s.tme_ranks]}; 6 "
            f"experts started from the movement labels.{gp}",
            "Test time: TRR and TME with the Rust Predictor (predict_one over the "
            f"test stream), others with their own predict on one sample (first "
            f"{s.n_timing} test samples). Training time includes CV.",
            f"Total time {result.total_time:.1f} s "
            f"({np.mean(result.participant_times or [0.0]):.1f} s per participant).",
        ]
    )


def table_rows(result: TmgResult) -> list[dict[str, Any]]:
    """One dict per fit, keys :data:`CSV_COLUMNS`."""
    return [
        {
            "participant": f.participant,
            "method": f.method,
            "rmse": f.rmse,
            "hyperparameters": json.dumps(f.hyperparameters, sort_keys=True),
            "train_time_s": f.train_time,
            "test_time_ms": f.test_time_ms,
            "timed_with_predictor": f.timed_with_predictor,
            "n_train": f.n_train,
            "n_train_used": f.n_train_used,
            "cv": f.cv,
            "warnings": ";".join(f.warnings),
        }
        for f in result.fits
    ]


def write_csv(result: TmgResult, path: str | Path) -> Path:
    """Write :func:`table_rows` as CSV (floats in full precision).

    Parameters
    ----------
    result : TmgResult
    path : str or path-like

    Returns
    -------
    pathlib.Path
        The path written.
    """
    return write_rows_csv(table_rows(result), CSV_COLUMNS, path)


def read_csv(path: str | Path) -> list[dict[str, Any]]:
    """Read a file of :func:`write_csv` back into :func:`table_rows` form.

    Parameters
    ----------
    path : str or path-like

    Returns
    -------
    list of dict
        Same keys and types as :func:`table_rows`.
    """
    ints = ("participant", "n_train", "n_train_used")
    floats = ("rmse", "train_time_s", "test_time_ms")
    rows = []
    with Path(path).open(newline="") as fh:
        for raw in csv.DictReader(fh):
            row: dict[str, Any] = dict(raw)
            for k in ints:
                row[k] = int(row[k])
            for k in floats:
                row[k] = float(row[k])
            row["timed_with_predictor"] = row["timed_with_predictor"] == "True"
            rows.append(row)
    return rows


def plot_predictions(
    result_or_data: TmgResult | dict[str, Any],
    path: str | Path,
    methods: Sequence[str] = ("GP", "TME"),
) -> Path:
    """Figure 6-like plot: true and predicted activations over the test stream.

    One panel per movement (6); the test samples (the transitions, concatenated)
    of the first participant on the horizontal axis.

    Parameters
    ----------
    result_or_data : TmgResult or dict
        A result, or a dict with ``"Y_test"`` (n, 6), ``"predictions"`` (method
        -> (n, 6)) and optionally ``"rate_hz"``.
    path : str or path-like
        Output PNG file.
    methods : sequence of str, default=("GP", "TME")
        Methods drawn; those missing from the data are skipped.

    Returns
    -------
    pathlib.Path
        The path written.

    Raises
    ------
    ValueError
        When the data hold none of ``methods``.
    """
    data = (
        result_or_data.first_participant
        if isinstance(result_or_data, TmgResult)
        else result_or_data
    )
    Y = np.asarray(data["Y_test"])
    shown = [m for m in methods if m in data["predictions"]]
    if not shown:
        raise ValueError(f"none of {tuple(methods)} in the predictions")
    rate = float(data.get("rate_hz", 1.0))
    t = np.arange(len(Y)) / rate
    plt = pyplot()
    fig, axes = plt.subplots(
        len(MOVEMENTS), 1, figsize=(9, 9), sharex=True, layout="constrained"
    )
    for j, ax in enumerate(axes):
        ax.plot(t, Y[:, j], color="k", lw=1.2, label="stimulus")
        for m in shown:
            ax.plot(t, np.asarray(data["predictions"][m])[:, j], lw=0.9, label=m)
        ax.set_ylabel(MOVEMENTS[j].replace("_", " "), fontsize=7)
        ax.set_ylim(-0.3, 1.3)
        ax.grid(True, alpha=0.3)
    axes[0].legend(fontsize=7, ncol=len(shown) + 1, loc="upper right")
    axes[-1].set_xlabel("time over the test stream (s, transitions concatenated)")
    fig.suptitle("Tactile myography, participant 0: true vs predicted", fontsize=10)
    return save_figure(fig, path, dpi=100)


def reproduce(
    settings: TmgSettings, out: str | Path | None = None, quiet: bool = False
) -> TmgResult:
    """What ``tme reproduce tmg`` does: run, print Tables I and II, write CSV, figure.

    Parameters
    ----------
    settings : TmgSettings
    out : path, optional
        Folder for ``tmg.csv`` and ``tmg_predictions.png`` (created when the run
        is done).
    quiet : bool, default=False
        No progress bar and no per-fit lines (the tables are printed all the same).

    Returns
    -------
    TmgResult
    """
    n_fits = settings.n_participants * len(settings.methods)
    with progress_lines(n_fits, "tmg fits", quiet) as progress:
        result = run_tmg(settings, progress)
    print()
    write_tables(
        print,
        describe(result),
        [
            ("Table I (test RMSE)", table_rmse(result)),
            ("Table II (times)", table_times(result)),
        ],
    )
    if out is not None:
        folder = Path(out)
        folder.mkdir(parents=True, exist_ok=True)
        print("wrote", write_csv(result, folder / "tmg.csv"))
        try:
            print("wrote", plot_predictions(result, folder / "tmg_predictions.png"))
        except (ImportError, ValueError) as exc:
            print(f"figure skipped: {exc}")
    return result
