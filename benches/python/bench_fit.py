#!/usr/bin/env python
"""Training-time benchmark of the tme estimators on one core.

Two problems:

a. tactile-sized: N = 2000 samples of 8 x 40 (the bracelet), 6 outputs, synthetic
   data from a known 6-expert model (movement k activates output k); TensorRidge
   rank 2, and TensorMixtureOfExperts with 6 experts, gate rank 2, expert rank 2,
   started from the movement labels;
b. the 2-D shapes problem of the TME paper: 64 x 64 inputs, gate = cross, experts =
   disk and T-shape, N = 1000, noise 10 %, lambda = 0.1 for gate and experts, ranks
   2 / 2, started from the true labels (plus a TensorRidge rank-2 baseline).

Parts c to f of issue 12 (the order-1 mixture of experts, scaling in N, peak memory,
the stall rule) are in bench_scaling.py; the run header, the tactile data and the
timing loop are shared with it through _fit_common.py.

BLAS is pinned to one thread (environment variables set before NumPy is imported,
and threadpoolctl when installed). Every fit uses random_state=0; the time is
``time.perf_counter`` around ``fit``, best and median of ``--repeat`` runs.
Target (issue): every TME fit under 3 s on one core.

Usage::

    OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 python benches/python/bench_fit.py \
        [--repeat N] [--quick] [--out FILE] [--profile]
"""

from __future__ import annotations

import os

_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
_ENV_BEFORE = {v: os.environ.get(v) for v in _THREAD_VARS}
for _var in _THREAD_VARS:
    os.environ[_var] = "1"

import cProfile  # noqa: E402
import io  # noqa: E402
import pstats  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from dataclasses import dataclass, field  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402
from scipy.optimize import linear_sum_assignment  # type: ignore[import-untyped]  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "python"))

import _fit_common as common  # noqa: E402
import tme  # noqa: E402
import tme.em  # noqa: E402  (the fitting code's thread pools, listed by the header)
from tme.datasets import make_tme_data, shape_image  # noqa: E402

# ---------------------------------------------------------------- measurement


@dataclass
class Result:
    problem: str
    model: str
    times: list[float] = field(default_factory=list)
    n_iter: Any = None
    converged: Any = None
    loglik: float | None = None
    monotone: bool | None = None
    r2: float | None = None
    rmse_experts: str = ""
    rmse_gate: float | None = None
    gate_cos: float | None = None
    gate_acc: float | None = None
    warnings: list[str] = field(default_factory=list)


def _dense(factors: list[np.ndarray]) -> np.ndarray:
    """Dense weights (G, I_1, ..., I_D) from CP factors [(G, R, I_d), ...]."""
    out = factors[0]  # (G, R, I_1)
    for f in factors[1:]:
        g, r = f.shape[:2]
        out = out[..., None] * f.reshape(g, r, *([1] * (out.ndim - 2)), f.shape[2])
    return out.sum(axis=1)


def _tme_summary(res: Result, model: Any) -> None:
    ll = np.asarray(model.log_likelihood_)
    res.n_iter = model.n_iter_
    res.converged = model.converged_
    res.loglik = float(ll[-1])
    res.monotone = bool(np.all(np.diff(ll) >= -1e-9 * np.abs(ll[1:])))


def _match_experts(model: Any, X: np.ndarray, labels: np.ndarray) -> np.ndarray:
    """perm[k] = fitted expert serving true expert k (gate mass on label k)."""
    gate = model.gate_probabilities(X)
    k = gate.shape[1]
    mass = np.stack([gate[labels == t].sum(axis=0) for t in range(k)])
    _, perm = linear_sum_assignment(-mass)
    return perm


def _gate_accuracy(
    model: Any, X: np.ndarray, labels: np.ndarray, perm: np.ndarray
) -> float:
    """Fraction of samples whose gate argmax is the expert matched to their label."""
    return float(
        np.mean(np.argmax(model.gate_probabilities(X), axis=1) == perm[labels])
    )


def _rmse(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.sqrt(np.mean((a - b) ** 2)))


def run_tactile(n: int, repeat: int, profile: list) -> list[Result]:
    X, Y, labels, _ = common.make_tactile(n, seed=0)
    problem = f"tactile {n} x 8 x 40, 6 outputs"
    results = []

    model, times, caught = common.time_fit(
        lambda: tme.TensorRidge(rank=2, random_state=0),
        lambda m: m.fit(X, Y),
        repeat,
    )
    res = Result(
        problem, "TRR rank 2", times, model.n_iter_, "ConvergenceWarning" not in caught
    )
    res.r2 = float(model.score(X, Y))
    res.warnings = caught
    results.append(res)

    def make() -> Any:
        return tme.TensorMixtureOfExperts(
            n_experts=6, gate_rank=2, expert_rank=2, random_state=0
        )

    def fit(m: Any) -> Any:
        return m.fit(X, Y, init_labels=labels)

    model, times, caught = common.time_fit(make, fit, repeat)
    res = Result(problem, "TME K=6, ranks 2/2, init labels", times)
    _tme_summary(res, model)
    res.r2 = float(model.score(X, Y))
    perm = _match_experts(model, X, labels)
    res.gate_acc = _gate_accuracy(model, X, labels, perm)
    res.warnings = caught
    results.append(res)
    profile.append((res.problem + " / " + res.model, make, fit))
    return results


def shapes_tme(**overrides: Any) -> Any:
    """The TME of the shape problem: 2 experts, ranks 2/2, lambda = 0.1."""
    params = dict(
        n_experts=2,
        gate_rank=2,
        expert_rank=2,
        gate_alpha=0.1,
        expert_alpha=0.1,
        random_state=0,
    )
    return tme.TensorMixtureOfExperts(**{**params, **overrides})


def run_shapes(
    size: int, n_per_expert: int, repeat: int, profile: list
) -> list[Result]:
    gate_true = shape_image("cross", size)
    experts_true = np.stack([shape_image("disk", size), shape_image("t_shape", size)])
    X, y, labels = make_tme_data(
        gate_true, experts_true, n_per_expert, noise=0.1, random_state=0
    )
    problem = f"shapes {2 * n_per_expert} x {size} x {size}, noise 10 %"
    results = []

    model, times, caught = common.time_fit(
        lambda: tme.TensorRidge(rank=2, alpha=0.1, random_state=0),
        lambda m: m.fit(X, y),
        repeat,
    )
    res = Result(
        problem,
        "TRR rank 2, alpha 0.1",
        times,
        model.n_iter_,
        "ConvergenceWarning" not in caught,
    )
    res.r2 = float(model.score(X, y))
    coef = model.coef_
    res.rmse_experts = (
        f"vs disk {_rmse(coef, experts_true[0]):.3f} / "
        f"vs T {_rmse(coef, experts_true[1]):.3f}"
    )
    res.warnings = caught
    results.append(res)

    def fit(m: Any) -> Any:
        return m.fit(X, y, init_labels=labels)

    make = shapes_tme
    model, times, caught = common.time_fit(make, fit, repeat)
    res = Result(problem, "TME K=2, ranks 2/2, lambda 0.1, init labels", times)
    _tme_summary(res, model)
    res.r2 = float(model.score(X, y))
    perm = _match_experts(model, X, labels)
    experts_hat = np.stack([_dense(f)[0] for f in model.expert_factors_])[perm]
    gate_hat = _dense(model.gate_factors_)[perm]
    diff = gate_hat[1] - gate_hat[0]
    res.rmse_experts = (
        " / ".join(
            f"{name} {_rmse(experts_hat[t], experts_true[t]):.3f}"
            for t, name in enumerate(("disk", "T"))
        )
        + f" (pooled {_rmse(experts_hat, experts_true):.3f})"
    )
    res.gate_acc = _gate_accuracy(model, X, labels, perm)
    res.rmse_gate = _rmse(diff, gate_true)
    res.gate_cos = float(
        np.sum(diff * gate_true) / (np.linalg.norm(diff) * np.linalg.norm(gate_true))
    )
    res.warnings = caught
    results.append(res)
    profile.append((res.problem + " / " + res.model, make, fit))
    return results


# -------------------------------------------------------------------- output


def table(results: list[Result]) -> str:
    head = (
        "| problem | model | best (s) | median (s) | n_iter_ | converged_ | "
        "final pen. logL | logL monotone | train R^2 | expert RMSE | "
        "gate accuracy | gate RMSE (V1-V0 vs cross) | gate cosine | warnings |"
    )
    lines = [head, "|" + "|".join([" --- "] * (head.count("|") - 1)) + "|"]
    for r in results:
        lines.append(
            "| "
            + " | ".join(
                [
                    r.problem,
                    r.model,
                    f"{min(r.times):.3f}",
                    f"{float(np.median(r.times)):.3f}",
                    common.fmt(r.n_iter),
                    common.fmt(r.converged),
                    common.fmt(r.loglik, ".2f"),
                    common.fmt(r.monotone),
                    common.fmt(r.r2, ".4f"),
                    r.rmse_experts or "n/a",
                    common.fmt(r.gate_acc, ".3f"),
                    common.fmt(r.rmse_gate, ".3f"),
                    common.fmt(r.gate_cos, ".3f"),
                    ", ".join(r.warnings) or "none",
                ]
            )
            + " |"
        )
    return "\n".join(lines)


_PHASES = (
    # (label, function name, caller name or None for all callers)
    ("first M-step (start)", "start", None),
    ("  gate in start", "fit_softmax_factors", "start"),
    ("  experts in start", "fit_ridge_factors", "start"),
    ("EM M-step", "_m_step", None),
    ("  features (one data pass per mode)", "block_features_many", "_m_step"),
    ("  gate L-BFGS blocks, on features", "softmax_block", "_m_step"),
    ("  gate L-BFGS blocks, on samples", "softmax_block_samples", "_m_step"),
    ("  order 1: gate", "_gate_vector", "_m_step"),
    ("  order 1: experts", "_experts_vector", "_m_step"),
    ("  moments (N-free form)", "__init__", "_m_step"),
    ("  expert blocks, direct form", "_expert_block_direct", "_m_step"),
    ("  expert blocks, moment form", "_expert_block_moments", "_m_step"),
    ("  covariance update", "_update_covariances", "_m_step"),
    ("E-step", "e_step", None),
    ("input checks + unfoldings", "unfoldings", None),
)


def _phase_times(stats: pstats.Stats) -> list[tuple[str, float]]:
    raw = stats.stats  # type: ignore[attr-defined]
    out = []
    for label, func, caller in _PHASES:
        total = 0.0
        for key, (_cc, _nc, _tt, ct, callers) in raw.items():
            if key[2] != func or "tme" not in key[0]:
                continue
            if caller is None:
                total += ct
            else:
                total += sum(v[3] for k, v in callers.items() if k[2] == caller)
        out.append((label, total))
    return out


def profile_fits(entries: list, top: int) -> str:
    chunks = []
    for name, make, fit in entries:
        model = make()
        prof = cProfile.Profile()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            with common.one_thread():
                prof.enable()
                t0 = time.perf_counter()
                fit(model)
                wall = time.perf_counter() - t0
                prof.disable()
        stats = pstats.Stats(prof)
        lines = [f"### profile: {name} (wall {wall:.3f} s under cProfile)", ""]
        lines.append("| phase | cumulative (s) | share of fit |")
        lines.append("| --- | --- | --- |")
        for label, t in _phase_times(stats):
            lines.append(f"| {label} | {t:.3f} | {100 * t / wall:.1f} % |")
        for sort in ("tottime", "cumulative"):
            buf = io.StringIO()
            pstats.Stats(prof, stream=buf).strip_dirs().sort_stats(sort).print_stats(
                top
            )
            body = buf.getvalue()
            start = body.find("   ncalls")
            lines += ["", f"top {top} by {sort}:", "```", body[start:].rstrip(), "```"]
        chunks.append("\n".join(lines))
    return "\n\n".join(chunks)


def main(argv: list[str] | None = None) -> int:
    parser = common.parser_with_common_options(
        __doc__.split("\n\n")[0],
        "one run per fit; tactile N = 600, shapes 32 x 32 with N = 400",
    )
    parser.add_argument(
        "--profile", action="store_true", help="also profile each TME fit with cProfile"
    )
    parser.add_argument("--top", type=int, default=10, help="rows per profile listing")
    args = parser.parse_args(argv)
    repeat = common.runs_per_fit(parser, args)

    header = common.run_header("# tme training benchmark", _ENV_BEFORE, argv, repeat)
    print("\n".join(header), flush=True)

    entries: list = []
    results = run_tactile(600 if args.quick else 2000, repeat, entries)
    for r in results:
        print(f"done: {r.problem} / {r.model}: best {min(r.times):.3f} s", flush=True)
    if args.quick:
        results += run_shapes(32, 200, repeat, entries)
    else:
        results += run_shapes(64, 500, repeat, entries)
    report = table(results)
    notes = [
        "",
        "Gate sign convention: the data's gate logits are (0, <cross, X>), so the",
        "fitted identifiable difference V_1 - V_0 (experts matched to the true",
        "labels by gate mass) is compared with the cross. Expert RMSE: fitted dense",
        "weight vs the true image, per pixel. Gate accuracy: fraction of training",
        "samples whose gate argmax is the expert matched to their true label.",
    ]
    print("\n" + report + "\n".join(notes))
    text = "\n".join(header) + "\n" + report + "\n" + "\n".join(notes) + "\n"
    if args.profile:
        prof = profile_fits(entries, args.top)
        print("\n" + prof)
        text += "\n" + prof + "\n"
    common.write_report(args.out, text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
