"""``tme demo``: the main job on simulated bracelet data, from fitting TME and ridge
regression to real-time prediction in the Rust core, timed (README.md, (a))."""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from . import TensorMixtureOfExperts, TensorRidge
from .datasets.tmg import MOVEMENTS, simulate_participant, train_test_split
from .experiments.common import iterate, pyplot, report_writer, rmse, save_figure

__all__ = ["plot_latency", "run_demo"]


def run_demo(
    out: str | Path = "tme-demo",
    n_participants: int = 3,
    seed: int = 0,
    quiet: bool = False,
    stream: TextIO | None = None,
) -> dict[str, Any]:
    """Run the demo and return its figures.

    Parameters
    ----------
    out : path, default="tme-demo"
        Folder for the model file and the plots (created if needed).
    n_participants : int, default=3
        Virtual participants to simulate and fit.
    seed : int, default=0
        Seeds the simulation and the fits: the same seed gives the same run.
    quiet : bool, default=False
        No progress bars and no printed report.
    stream : file-like, optional
        Where the report goes (default: standard output).

    Returns
    -------
    dict
        ``rmse`` (per participant, for "TME" and "RR"), ``model_path``,
        ``max_parity_error`` (Rust core vs the estimator), ``latency_us``
        (percentiles of the per-sample loop), ``plots`` (paths written).
    """
    if n_participants < 1:
        raise ValueError(f"n_participants must be >= 1; found {n_participants}")
    folder = Path(out)
    folder.mkdir(parents=True, exist_ok=True)
    write = report_writer(quiet, stream)
    write(
        f"tme demo: {n_participants} virtual participants, 8 x 40 tactile bracelet, "
        f"6 movements ({', '.join(MOVEMENTS)}); seed {seed}"
    )
    write("training on zero and full activation, testing on the transitions")
    test_rmse: dict[str, list[float]] = {"TME": [], "RR": []}
    first: dict[str, Any] = {}
    for p in iterate(range(n_participants), "participants", quiet):
        rec = simulate_participant(p, random_state=seed)
        X_train, Y_train, labels, X_test, Y_test = train_test_split(rec)
        start = time.perf_counter()
        tme_model = TensorMixtureOfExperts(
            n_experts=len(MOVEMENTS), gate_rank=2, expert_rank=2, random_state=seed
        ).fit(X_train, Y_train, init_labels=labels)
        tme_seconds = time.perf_counter() - start
        n = len(X_train)
        rr = TensorRidge(rank=1, random_state=seed).fit(X_train.reshape(n, -1), Y_train)
        pred_tme = tme_model.predict(X_test)
        pred_rr = rr.predict(X_test.reshape(len(X_test), -1))
        test_rmse["TME"].append(rmse(pred_tme, Y_test))
        test_rmse["RR"].append(rmse(pred_rr, Y_test))
        write(
            f"  participant {p}: test RMSE  TME {test_rmse['TME'][-1]:.4f}   "
            f"RR {test_rmse['RR'][-1]:.4f}   (TME fit {tme_seconds:.1f} s, "
            f"{tme_model.n_iter_} EM iterations, {n} training samples)"
        )
        if p == 0:
            first = {
                "model": tme_model,
                "X_test": X_test,
                "Y_test": Y_test,
                "pred_tme": pred_tme,
                "pred_rr": pred_rr,
                "rate": rec.rate_hz,
            }
    for name, values in test_rmse.items():
        write(f"  mean test RMSE {name}: {np.mean(values):.4f} +- {np.std(values):.4f}")

    model_path = first["model"].save(folder / "tme-participant0.tme")
    write(f"saved participant 0's TME to {model_path}")
    from . import Predictor  # the compiled core: only needed from here on

    predictor = Predictor.load(model_path)
    X_test = np.ascontiguousarray(first["X_test"])
    parity = float(np.abs(predictor.predict(X_test) - first["pred_tme"]).max())
    write(
        f"loaded it into the Rust core: {predictor!r}; largest difference from the "
        f"estimator over {len(X_test)} test samples: {parity:.2e}"
    )

    out_buf = np.empty(predictor.prediction_len)
    stream_pred = np.empty((len(X_test), predictor.prediction_len))
    latency = np.empty(len(X_test))
    clock = time.perf_counter_ns
    for i in iterate(range(len(X_test)), "real-time loop", quiet):
        frame = X_test[i]  # one preprocessed frame as it arrives
        t0 = clock()
        predictor.predict_one(frame, out=out_buf)
        latency[i] = clock() - t0
        stream_pred[i] = out_buf
    q = np.percentile(latency, [50, 99, 99.9]) / 1000.0
    latency_us = {
        "p50": float(q[0]),
        "p99": float(q[1]),
        "p99.9": float(q[2]),
        "max": float(latency.max() / 1000.0),
    }
    write(
        f"real-time style loop over participant 0's test stream ({len(X_test)} "
        f"frames, {first['rate']:g} Hz recording): per-sample latency p50 "
        f"{latency_us['p50']:.2f} us, p99 {latency_us['p99']:.2f} us, p99.9 "
        f"{latency_us['p99.9']:.2f} us, max {latency_us['max']:.1f} us"
    )
    plots = _plot(folder, first, stream_pred, latency, write)
    write(f"output folder: {folder.resolve()}")
    return {
        "rmse": test_rmse,
        "model_path": model_path,
        "max_parity_error": parity,
        "latency_us": latency_us,
        "plots": plots,
    }


def _plot(
    folder: Path,
    first: dict[str, Any],
    stream_pred: np.ndarray,
    latency: np.ndarray,
    write: Callable[..., None],
) -> list[Path]:
    try:
        plt = pyplot()
    except ImportError:
        write('no plots: matplotlib is not installed (pip install "tme[experiments]")')
        return []
    t = np.arange(len(first["Y_test"])) / first["rate"]
    fig, axes = plt.subplots(len(MOVEMENTS), 1, figsize=(10, 11), sharex=True)
    for j, ax in enumerate(axes):
        ax.plot(t, first["Y_test"][:, j], color="black", lw=1.2, label="true")
        ax.plot(t, stream_pred[:, j], color="tab:blue", lw=1, label="TME (Rust core)")
        ax.plot(t, first["pred_rr"][:, j], color="tab:orange", lw=0.8, label="RR")
        ax.set_ylabel(MOVEMENTS[j].replace(" ", "\n"), fontsize=8)
        ax.set_ylim(-0.3, 1.3)
    axes[0].legend(loc="upper right", fontsize=8, ncol=3)
    axes[-1].set_xlabel("time in the test stream (transition samples only), s")
    fig.suptitle("participant 0: activations on the transitions")
    fig.tight_layout()
    activations = folder / "activations.png"
    save_figure(fig, activations, 90)
    hist = plot_latency(latency, folder / "latency.png", plt)
    write(f"plots: {activations.name}, {hist.name}")
    return [activations, hist]


def plot_latency(latency_ns: np.ndarray, path: Path, plt: Any) -> Path:
    """Histogram of per-sample latencies on log axes, percentiles and maximum marked.

    On a linear axis the bulk sits in the first few bars and a rare slow call (a page
    fault, the scheduler: 4 ms against 2 us) falls off the chart or squeezes the rest
    into one bar; log-spaced bins on a log axis show both, and log counts keep the
    single slowest calls visible.

    Parameters
    ----------
    latency_ns : ndarray of shape (n,)
        Latencies in nanoseconds, all > 0.
    path : pathlib.Path
        The PNG to write.
    plt : module
        ``matplotlib.pyplot``.

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    us = np.asarray(latency_ns, dtype=float) / 1000.0
    us = np.maximum(us, 1e-3)  # a 0 ns reading (coarse clock) has no log
    low, high = us.min(), us.max()
    # At least a factor 2 of range, so that equal readings still make a bar.
    bins = np.geomspace(low / 1.2, max(high * 1.2, low * 2), 60)
    fig, ax = plt.subplots(figsize=(7, 3.8))
    ax.hist(us, bins=bins, color="tab:blue", alpha=0.8)
    ax.set_xscale("log")
    ax.set_yscale("log")
    marks = zip(
        ("p50", "p99", "p99.9"),
        np.percentile(us, [50, 99, 99.9]),
        ("tab:green", "tab:orange", "tab:red"),
        strict=True,
    )
    for name, value, colour in marks:
        ax.axvline(value, color=colour, lw=1.5, label=f"{name} {value:.2f} us")
    ax.axvline(high, color="black", lw=1.2, ls="--", label=f"max {high:.1f} us")
    ax.set_xlabel("predict_one latency, us (log scale)")
    ax.set_ylabel("frames (log scale)")
    ax.set_title(
        f"per-sample latency over {len(us)} frames: p50 "
        f"{np.percentile(us, 50):.2f} us, max {high:.1f} us",
        fontsize=10,
    )
    ax.legend(fontsize=8, loc="upper center")  # the bulk is left, the max right
    fig.tight_layout()
    return save_figure(fig, path, 90)
