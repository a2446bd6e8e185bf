"""What the 2-D shapes experiment reports: its table (markdown and CSV), its
figures and ``tme reproduce shapes``, which prints and writes them."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from ..common import markdown_table, progress_lines, pyplot, save_figure, write_rows_csv
from .recovery import ShapesResult, run_shapes
from .settings import ShapesSettings
from .sweeps import SweepResult, run_sweeps

__all__ = [
    "TABLE_COLUMNS",
    "describe",
    "plot_sweeps",
    "plot_weights",
    "reproduce",
    "results_table",
    "table_rows",
    "write_csv",
]

#: Columns of :func:`results_table`, :func:`table_rows` and :func:`write_csv`.
TABLE_COLUMNS = (
    "protocol",
    "model",
    "gate rank",
    "expert rank",
    "start used",
    "RMSE disk",
    "RMSE T",
    "expert RMSE (pooled)",
    "gate RMSE (V1-V0 vs cross)",
    "gate cosine",
    "all-weights RMSE",
    "BIC",
    "n_iter",
    "converged",
    "fit time (s)",
    "warnings",
)
#: Format of the numeric columns in the markdown table (CSV keeps full precision).
_FORMATS = {
    "RMSE disk": ".4f",
    "RMSE T": ".4f",
    "expert RMSE (pooled)": ".4f",
    "gate RMSE (V1-V0 vs cross)": ".4f",
    "gate cosine": ".3f",
    "all-weights RMSE": ".4f",
    "BIC": ".1f",
    "fit time (s)": ".2f",
}


def table_rows(result: ShapesResult) -> list[dict[str, Any]]:
    """One dict per fit, keyed by :data:`TABLE_COLUMNS`, with unformatted values.

    Ranks are ``""`` for ME; warnings are joined with ``"; "`` (``""`` if none).
    """
    return [
        {
            "protocol": f.protocol,
            "model": f.model,
            "gate rank": "" if f.gate_rank is None else f.gate_rank,
            "expert rank": "" if f.expert_rank is None else f.expert_rank,
            "start used": f.init_used,
            "RMSE disk": f.rmse_experts[0],
            "RMSE T": f.rmse_experts[1],
            "expert RMSE (pooled)": f.rmse_experts_pooled,
            "gate RMSE (V1-V0 vs cross)": f.rmse_gate,
            "gate cosine": f.gate_cosine,
            "all-weights RMSE": f.rmse_all,
            "BIC": f.bic,
            "n_iter": f.n_iter,
            "converged": f.converged,
            "fit time (s)": f.fit_time,
            "warnings": "; ".join(f.warnings),
        }
        for f in result.fits
    ]


def _cell(column: str, value: Any) -> str:
    if column in _FORMATS:
        return format(value, _FORMATS[column])
    if isinstance(value, bool):
        return "yes" if value else "no"
    return str(value)


def results_table(result: ShapesResult) -> str:
    """Markdown table of a :func:`run_shapes` result, one row per fit.

    Parameters
    ----------
    result : ShapesResult

    Returns
    -------
    str
        A header line, a separator line and one line per (protocol, model);
        columns :data:`TABLE_COLUMNS`, RMSE to 4 decimals.
    """
    rows = [
        [_cell(c, row[c]).replace("|", "/") or "-" for c in TABLE_COLUMNS]
        for row in table_rows(result)
    ]
    return markdown_table(TABLE_COLUMNS, rows)


def describe(result: ShapesResult) -> str:
    """The settings and conventions of a result, as a few markdown lines."""
    s = result.settings
    return "\n".join(
        [
            f"2-D shapes: {s.size} x {s.size} inputs, "
            f"N = {2 * s.n_per_expert} ({s.n_per_expert} per expert), "
            f"noise {s.noise:g}, alpha {s.alpha:g}, "
            f"seed {s.seed}; gate = cross, experts = disk, T-shape.",
            "Protocol true-assignments: EM started from the TRUE expert of every "
            "sample (init_labels), as the authors' code does. Protocol trr-start: "
            f"init='trr' (the paper's start), n_init={s.n_init}. Protocol "
            f"data-driven: init={s.data_driven_init!r}, n_init={s.n_init}. "
            "Several starts are chosen on held-out samples.",
            f"Experts matched to the truth by {s.matching}; gate compared "
            "through V1 - V0 (data logits (0, <cross, X>), so V1 - V0 should be "
            "the cross). RMSE per pixel.",
            f"Total time {result.total_time:.1f} s "
            f"(data {result.data_time:.2f} s, fits "
            f"{sum(f.fit_time for f in result.fits):.1f} s).",
        ]
    )


def write_csv(result: ShapesResult, path: str | Path) -> Path:
    """Write :func:`table_rows` as CSV (header :data:`TABLE_COLUMNS`).

    Floats are written with ``repr`` (full precision), booleans as ``True`` /
    ``False``, missing ranks as empty fields.

    Parameters
    ----------
    result : ShapesResult
    path : str or path-like

    Returns
    -------
    pathlib.Path
        The path written.
    """
    return write_rows_csv(table_rows(result), TABLE_COLUMNS, path)


def plot_weights(
    result: ShapesResult, path: str | Path, protocol: str | None = None
) -> Path:
    """Figure 3-like grid of true and recovered weight images, written as PNG.

    Rows: gate (``V_1 - V_0``), disk expert, T-shape expert. Columns: the truth,
    ME, then every TME rank pair of ``result``. Each row shares one colour scale
    (the truth's range, widened to the 1st-99th percentiles of the recovered
    images).

    Parameters
    ----------
    result : ShapesResult
    path : str or path-like
        Output PNG file.
    protocol : str, optional
        The protocol shown; default ``"true-assignments"`` when it was run, else
        the first protocol of ``result``.

    Returns
    -------
    pathlib.Path
        The path written.
    """
    plt = pyplot()
    s = result.settings
    if protocol is None:
        run = s.protocols
        protocol = "true-assignments" if "true-assignments" in run else run[0]
    fits = [f for f in result.fits if f.protocol == protocol]
    if not fits:
        raise ValueError(f"result has no fit for protocol {protocol!r}")
    columns = [("truth", result.true_gate, result.true_experts)]
    columns += [(f.label, f.gate_image, f.expert_images) for f in fits]
    row_names = ["gate V1 - V0", "disk", "T-shape"]
    ncol = len(columns)
    fig, axes = plt.subplots(
        3, ncol, figsize=(1.5 * ncol + 0.6, 4.9), squeeze=False, layout="constrained"
    )
    for r in range(3):
        images = [c[1] if r == 0 else c[2][r - 1] for c in columns]
        rec = np.concatenate([im.ravel() for im in images[1:]])
        lo = min(float(images[0].min()), float(np.percentile(rec, 1)))
        hi = max(float(images[0].max()), float(np.percentile(rec, 99)))
        for c, image in enumerate(images):
            ax = axes[r, c]
            shown = ax.imshow(image, cmap="viridis", vmin=lo, vmax=hi)
            ax.set_xticks([])
            ax.set_yticks([])
            if r == 0:
                ax.set_title(columns[c][0], fontsize=9)
            if c == 0:
                ax.set_ylabel(row_names[r], fontsize=9)
        fig.colorbar(shown, ax=axes[r, :].tolist(), shrink=0.8)
    fig.suptitle(
        f"2-D shapes, {s.size} x {s.size}, N = {2 * s.n_per_expert}, "
        f"noise {s.noise:g}, protocol {protocol}",
        fontsize=10,
    )
    return save_figure(fig, path, dpi=100)


def plot_sweeps(
    result: SweepResult, path: str | Path, metric: str = "rmse_experts_pooled"
) -> Path:
    """Figure 4-like plot of :func:`run_sweeps`: RMSE against N and noise, as PNG.

    Parameters
    ----------
    result : SweepResult
    path : str or path-like
        Output PNG file.
    metric : {"rmse_experts_pooled", "rmse_gate", "rmse_all"}
        The RMSE plotted; error bars are the standard deviation over seeds.

    Returns
    -------
    pathlib.Path
        The path written.
    """
    if metric not in ("rmse_experts_pooled", "rmse_gate", "rmse_all"):
        raise ValueError(f"unknown metric {metric!r}")
    plt = pyplot()
    s = result.settings
    labels = sorted({p.label for p in result.points}, key=lambda t: (t != "ME", t))
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.6), layout="constrained")
    for ax, variable, xlabel in (
        (axes[0], "n_per_expert", "samples per expert"),
        (axes[1], "noise", "noise (fraction of output std)"),
    ):
        ticks: set[float] = set()
        for label in labels:
            x, mean, std = result.curve(variable, label, metric)
            if x.size:
                ax.errorbar(x, mean, yerr=std, marker="o", capsize=3, label=label)
                ticks.update(x.tolist())
        ax.set_xscale("log")
        ax.minorticks_off()
        ax.set_xticks(sorted(ticks), [f"{t:g}" for t in sorted(ticks)])
        ax.set_xlabel(xlabel)
        ax.set_ylabel(metric.replace("_", " "))
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    axes[0].set_title(f"noise {s.noise:g}", fontsize=9)
    axes[1].set_title(f"{s.n_per_expert} samples per expert", fontsize=9)
    fig.suptitle(
        f"2-D shapes {s.size} x {s.size}, protocol {s.sweep_protocol}", fontsize=10
    )
    return save_figure(fig, path, dpi=100)


def reproduce(
    settings: ShapesSettings,
    out: str | Path | None = None,
    quiet: bool = False,
    sweeps: bool = False,
) -> ShapesResult:
    """What ``tme reproduce shapes`` does: run, print the table, write CSV, figures.

    Parameters
    ----------
    settings : ShapesSettings
    out : path, optional
        Folder for ``shapes.csv`` and the figures (created when the run is done).
    quiet : bool, default=False
        No progress bar and no per-fit lines (the table is printed all the same).
    sweeps : bool, default=False
        Also run the sweeps (and write ``shapes_sweeps.png``).

    Returns
    -------
    ShapesResult
    """
    with progress_lines(settings.n_fits, "shapes fits", quiet) as progress:
        result = run_shapes(settings, progress)
    print()
    print(describe(result))
    print()
    print(results_table(result))
    swept = None
    if sweeps:
        with progress_lines(settings.n_sweep_fits, "sweep fits", quiet) as progress:
            swept = run_sweeps(settings, progress)
        print(f"sweeps: {swept.total_time:.1f} s")
    if out is not None:
        folder = Path(out)
        folder.mkdir(parents=True, exist_ok=True)
        print("wrote", write_csv(result, folder / "shapes.csv"))
        try:
            print("wrote", plot_weights(result, folder / "shapes_weights.png"))
            if swept is not None:
                print("wrote", plot_sweeps(swept, folder / "shapes_sweeps.png"))
        except ImportError as exc:
            print(f"figures skipped: {exc}")
    return result
