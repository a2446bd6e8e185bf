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

and three more parts (issue 12):

c. the order-1 (vector) mixture of experts: the tactile data flattened to
   2000 x 320, 6 experts, expert and gate rank 1, from the movement labels, against
   TensorRidge rank 2 on the same data (target: at most 2x its time);
d. scaling in N: the problem of (a) at N = 1k, 2k, 4k, 8k, 16k, fit time and time
   per EM iteration (the EM loop's time over its iterations), iteration counts, the
   log-log slope of the time per EM iteration for 4k to 16k (target <= 1.1);
e. peak memory: the TME of (a) on N = 100,000 samples in a child process, whose
   peak resident set (``getrusage(RUSAGE_CHILDREN).ru_maxrss``) excludes this
   process (target < 2 GB); the child also reports its peak after making the data;
f. a stall: the TME (2, 2) of (a) from random labels, which do not determine the
   regime, with and without the stall rule of ``tme.em.stopping_rule``.

BLAS is pinned to one thread (environment variables set before NumPy is imported,
and threadpoolctl when installed). Every fit uses random_state=0; the time is
``time.perf_counter`` around ``fit``, best and median of ``--repeat`` runs.
Target (issue): every TME fit under 3 s on one core.

Usage::

    OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 python benches/python/bench_fit.py \
        [--repeat N] [--quick] [--out FILE] [--profile] [--skip-scaling]
"""

from __future__ import annotations

import os

_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
_ENV_BEFORE = {v: os.environ.get(v) for v in _THREAD_VARS}
for _var in _THREAD_VARS:
    os.environ[_var] = "1"

import argparse  # noqa: E402
import cProfile  # noqa: E402
import io  # noqa: E402
import platform  # noqa: E402
import pstats  # noqa: E402
import resource  # noqa: E402
import shlex  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from collections.abc import Callable  # noqa: E402
from contextlib import AbstractContextManager, nullcontext  # noqa: E402
from dataclasses import dataclass, field  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402
from unittest import mock  # noqa: E402

import numpy as np  # noqa: E402
import scipy  # type: ignore[import-untyped]  # noqa: E402
from scipy.optimize import linear_sum_assignment  # type: ignore[import-untyped]  # noqa: E402

try:
    import threadpoolctl  # type: ignore[import-untyped]
except ImportError:  # pragma: no cover - optional
    threadpoolctl = None

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "python"))

import tme  # noqa: E402
import tme.em  # noqa: E402
from tme.datasets import make_tme_data, shape_image  # noqa: E402

# -------------------------------------------------------------------- machine


def _cpuinfo() -> dict[str, str]:
    info: dict[str, str] = {}
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return info
    processors = 0
    for line in text.splitlines():
        key, _, value = line.partition(":")
        key, value = key.strip(), value.strip()
        if key == "processor":
            processors += 1
        elif key in ("model name", "cpu cores", "flags") and key not in info:
            info[key] = value
    info["processors"] = str(processors)
    return info


def _blas_description() -> list[str]:
    lines = []
    if threadpoolctl is not None:
        for pool in threadpoolctl.threadpool_info():
            lines.append(
                f"threadpoolctl: {pool.get('internal_api')} {pool.get('version')} "
                f"({pool.get('user_api')}, architecture {pool.get('architecture')}, "
                f"num_threads={pool.get('num_threads')}, "
                f"{Path(str(pool.get('filepath'))).name})"
            )
        if not lines:
            lines.append("threadpoolctl: no thread pool found")
    else:
        lines.append("threadpoolctl: not installed")
        try:
            blas = np.show_config(mode="dicts")["Build Dependencies"]["blas"]
            lines.append(
                f"numpy BLAS: {blas.get('name')} {blas.get('version')} "
                f"({blas.get('openblas configuration', '')})"
            )
        except Exception as exc:  # pragma: no cover - old numpy
            lines.append(f"numpy BLAS: unknown ({exc})")
    return lines


def _git_revision() -> str:
    root = Path(__file__).resolve().parents[2]
    try:
        rev = subprocess.run(
            ["git", "-C", str(root), "rev-parse", "--short", "HEAD"],
            capture_output=True,
            text=True,
            check=True,
            timeout=10,
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "-C", str(root), "status", "--porcelain", "--", "python/tme"],
            capture_output=True,
            text=True,
            check=True,
            timeout=10,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "git revision: unknown"
    state = "with local changes in python/tme" if dirty else "python/tme clean"
    return f"git revision: {rev} ({state})"


def machine_description() -> list[str]:
    cpu = _cpuinfo()
    flags = set(cpu.get("flags", "").split())
    simd = [f for f in ("avx2", "fma", "avx512f") if f in flags]
    try:
        affinity = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        affinity = os.cpu_count() or 0
    lines = [
        f"CPU: {cpu.get('model name', platform.processor() or 'unknown')} "
        f"({cpu.get('processors', '?')} logical processors, "
        f"{cpu.get('cpu cores', '?')} cores per socket, {affinity} usable; "
        f"SIMD: {', '.join(simd) or 'none of avx2/fma/avx512f'})",
        f"Python {platform.python_version()}, numpy {np.__version__}, "
        f"scipy {scipy.__version__}, tme {tme.__version__}",
        _git_revision(),
        "thread variables: "
        + ", ".join(
            f"{v}={os.environ[v]} (was {_ENV_BEFORE[v]})" for v in _THREAD_VARS
        ),
    ]
    return lines + _blas_description()


def _one_thread() -> AbstractContextManager[Any]:
    if threadpoolctl is None:
        return nullcontext()
    return threadpoolctl.threadpool_limits(limits=1)


# ----------------------------------------------------------------------- data


def make_tactile(
    n: int, seed: int = 0
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Synthetic bracelet data from a 6-expert model.

    Movement k has a rank-2 pressure pattern P_k (two smooth bumps, periodic
    around the 40 columns of the forearm torus). A sample of movement k with
    activation s ~ U(0, 1) is ``X = s P_k + 0.05 noise`` and its outputs are
    ``y = s e_k + 0.01 noise``: output k only, proportional to the activation.
    Returns X (n, 8, 40), Y (n, 6), labels (n,), patterns (6, 8, 40).
    """
    rng = np.random.default_rng(seed)
    rows, cols, k = 8, 40, 6
    i = np.arange(rows)
    j = np.arange(cols)
    patterns = np.zeros((k, rows, cols))
    for m in range(k):
        for _ in range(2):
            ci, cj = rng.uniform(0, rows), rng.uniform(0, cols)
            wi, wj = rng.uniform(1.0, 2.5), rng.uniform(2.0, 5.0)
            a = np.exp(-0.5 * ((i - ci) / wi) ** 2)
            dj = np.abs(j - cj)
            b = np.exp(-0.5 * (np.minimum(dj, cols - dj) / wj) ** 2)
            patterns[m] += rng.uniform(0.5, 1.5) * np.outer(a, b)
    labels = rng.permutation(np.arange(n) % k)
    s = rng.uniform(0.0, 1.0, size=n)
    X = s[:, None, None] * patterns[labels] + 0.05 * rng.standard_normal(
        (n, rows, cols)
    )
    Y = np.zeros((n, k))
    Y[np.arange(n), labels] = s
    Y += 0.01 * rng.standard_normal((n, k))
    return X, Y, labels, patterns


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


def time_fit(
    make: Callable[[], Any], fit: Callable[[Any], Any], repeat: int
) -> tuple[Any, list[float], list[str]]:
    times, caught = [], []
    model = None
    for _ in range(repeat):
        model = make()
        with warnings.catch_warnings(record=True) as record:
            warnings.simplefilter("always")
            with _one_thread():
                t0 = time.perf_counter()
                fit(model)
                times.append(time.perf_counter() - t0)
        caught = [f"{w.category.__name__}" for w in record]
    return model, times, sorted(set(caught))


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
    X, Y, labels, _ = make_tactile(n, seed=0)
    problem = f"tactile {n} x 8 x 40, 6 outputs"
    results = []

    model, times, caught = time_fit(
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

    model, times, caught = time_fit(make, fit, repeat)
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

    model, times, caught = time_fit(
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
    model, times, caught = time_fit(make, fit, repeat)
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


# ------------------------------------------------------ issue 12: order 1, N


@dataclass
class EMClock:
    """Wall time and iterations of every ``EMProblem.run_em`` inside a block."""

    seconds: float = 0.0
    iterations: int = 0

    def per_iteration(self) -> float:
        return self.seconds / max(self.iterations, 1)


def em_clock() -> tuple[EMClock, Any]:
    """A clock and a patch of ``EMProblem.run_em`` that feeds it."""
    clock = EMClock()
    original = tme.em.EMProblem.run_em

    def timed(self: Any, s: Any, *args: Any, **kwargs: Any) -> None:
        t0 = time.perf_counter()
        original(self, s, *args, **kwargs)
        clock.seconds += time.perf_counter() - t0
        clock.iterations += len(s.history) - 1

    return clock, mock.patch.object(tme.em.EMProblem, "run_em", timed)


def tactile_tme(**overrides: Any) -> Any:
    """The TME of problem (a): 6 experts, gate and expert rank 2."""
    params = dict(n_experts=6, gate_rank=2, expert_rank=2, random_state=0)
    return tme.TensorMixtureOfExperts(**{**params, **overrides})


def run_order1(n: int, repeat: int) -> str:
    """Part (c): the vector ME against TRR rank 2 on the same (n, 320) data."""
    X, Y, labels, _ = make_tactile(n, seed=0)
    X2 = X.reshape(n, -1)
    trr, t_trr, _ = time_fit(
        lambda: tme.TensorRidge(rank=2, random_state=0), lambda m: m.fit(X, Y), repeat
    )
    clock, patch = em_clock()
    with patch:
        me, t_me, caught = time_fit(
            lambda: tme.TensorMixtureOfExperts(n_experts=6, random_state=0),
            lambda m: m.fit(X2, Y, init_labels=labels),
            repeat,
        )
    ll = np.asarray(me.log_likelihood_)
    monotone = bool(np.all(np.diff(ll) >= -1e-9 * np.abs(ll[1:])))
    ratio = min(t_me) / min(t_trr)
    return "\n".join(
        [
            f"### c. order-1 mixture of experts, {n} x 320 (flattened tactile), "
            "6 outputs",
            "",
            "| model | best (s) | median (s) | iterations | converged | "
            "s per EM iteration | train R^2 | monotone | warnings |",
            "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
            f"| TRR rank 2 (8 x 40 input) | {min(t_trr):.3f} | "
            f"{np.median(t_trr):.3f} | {trr.n_iter_} ALS sweeps | yes | n/a | "
            f"{trr.score(X, Y):.4f} | n/a | n/a |",
            f"| ME, 6 experts, input_shape=None, init labels | {min(t_me):.3f} | "
            f"{np.median(t_me):.3f} | {me.n_iter_} EM | {_fmt(me.converged_)} | "
            f"{clock.per_iteration():.4f} | {me.score(X2, Y):.4f} | "
            f"{_fmt(monotone)} | {', '.join(caught) or 'none'} |",
            "",
            f"ratio ME / TRR (best times): **{ratio:.2f}** (target <= 2)",
        ]
    )


def run_scaling(ns: list[int], repeat: int) -> str:
    """Part (d): fit time and time per EM iteration against N."""
    lines = [
        "### d. scaling in N (tactile 8 x 40, 6 outputs; TME K=6, ranks 2/2, "
        "init labels)",
        "",
        "| N | TRR fit (s) | TRR sweeps | TME fit (s) | TME EM iterations | "
        "TME s per EM iteration | TME stalled |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    per_iter = []
    for n in ns:
        X, Y, labels, _ = make_tactile(n, seed=0)
        trr, t_trr, _ = time_fit(
            lambda: tme.TensorRidge(rank=2, random_state=0),
            lambda m, X=X, Y=Y: m.fit(X, Y),
            repeat,
        )
        clock, patch = em_clock()
        with patch:
            model, t_tme, _ = time_fit(
                tactile_tme,
                lambda m, X=X, Y=Y, labels=labels: m.fit(X, Y, init_labels=labels),
                repeat,
            )
        per_iter.append(clock.per_iteration())
        stalled = model.converged_ and (
            np.diff(model.log_likelihood_)[-1] > 1e-5 * abs(model.log_likelihood_[-1])
        )
        lines.append(
            f"| {n} | {min(t_trr):.3f} | {trr.n_iter_} | {min(t_tme):.3f} | "
            f"{model.n_iter_} | {per_iter[-1]:.4f} | {_fmt(bool(stalled))} |"
        )
        print(f"done: scaling N = {n}", flush=True)
    big = [i for i, n in enumerate(ns) if 4 * n >= ns[-1]]  # the top 4x of N
    slope = np.polyfit(np.log([ns[i] for i in big]), np.log(np.take(per_iter, big)), 1)
    lines += [
        "",
        f"log-log slope of the TME time per EM iteration in N for N = "
        f"{ns[big[0]]} to {ns[big[-1]]}: **{slope[0]:.2f}** (target <= 1.1). "
        "Time per EM iteration: the EM loop's wall time (iterations and one "
        "E-step) over its iterations, summed over the fit's runs of the loop.",
    ]
    return "\n".join(lines)


def run_rss(n: int) -> str:
    """Part (e): peak RSS of a TME fit on n samples, in a child process."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    t0 = time.perf_counter()
    out = subprocess.run(
        [sys.executable, __file__, "--rss-child", str(n)],
        capture_output=True,
        text=True,
        check=True,
    ).stdout.strip()
    wall = time.perf_counter() - t0
    peak_kib = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    note = "" if peak_kib > before else " (an earlier child peaked higher)"
    return "\n".join(
        [
            f"### e. peak memory, TME fit on N = {n} tactile samples",
            "",
            f"child peak RSS (getrusage RUSAGE_CHILDREN): "
            f"**{peak_kib / 2**20:.2f} GiB**{note} (target < 2 GB); {out}; "
            f"child wall time {wall:.1f} s",
        ]
    )


def rss_child(n: int) -> None:
    """Body of the child of :func:`run_rss`: make the data, fit, report."""
    X, Y, labels, _ = make_tactile(n, seed=0)
    data_peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    data_mib = (X.nbytes + Y.nbytes) / 2**20
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        t0 = time.perf_counter()
        model = tactile_tme().fit(X, Y, init_labels=labels)
        seconds = time.perf_counter() - t0
    print(
        f"peak after making the data {data_peak / 2**20:.2f} GiB "
        f"(X and Y hold {data_mib:.0f} MiB); fit {seconds:.1f} s, "
        f"{model.n_iter_} EM iterations"
    )


def run_stall(n: int) -> str:
    """Part (f): a weakly identified TME with and without the stall rule."""
    X, Y, _, _ = make_tactile(n, seed=0)
    labels = np.random.default_rng(1).integers(0, 2, n)
    rows = []
    for name, factor in (("with the stall rule", tme.em.STALL_FACTOR), ("without", 0)):
        with mock.patch.object(tme.em, "STALL_FACTOR", factor):
            model, times, _ = time_fit(
                lambda: tme.TensorMixtureOfExperts(
                    n_experts=2, gate_rank=2, expert_rank=2, random_state=0
                ),
                lambda m: m.fit(X, Y, init_labels=labels),
                1,
            )
        rows.append(
            f"| {name} | {times[0]:.2f} | {model.n_iter_} | "
            f"{_fmt(model.converged_)} | {model.log_likelihood_[-1]:.2f} | "
            f"{model.score(X, Y):.4f} |"
        )
    return "\n".join(
        [
            f"### f. a stall: TME (2, 2) on tactile {n} x 8 x 40 from random labels",
            "",
            f"stall rule: the last {tme.em.STALL_WINDOW} iterations raised F by at "
            f"most {tme.em.STALL_FACTOR:g} x tol x |F| per iteration on average "
            "(tol = 1e-5); `without` sets the factor to 0, the old rule alone",
            "",
            "| EM | fit (s) | EM iterations | converged | final pen. logL | "
            "train R^2 |",
            "| --- | --- | --- | --- | --- | --- |",
            *rows,
        ]
    )


# -------------------------------------------------------------------- output


def _fmt(value: Any, spec: str = "") -> str:
    if value is None or value == "":
        return "n/a"
    if isinstance(value, bool):
        return "yes" if value else "no"
    return format(value, spec)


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
                    _fmt(r.n_iter),
                    _fmt(r.converged),
                    _fmt(r.loglik, ".2f"),
                    _fmt(r.monotone),
                    _fmt(r.r2, ".4f"),
                    r.rmse_experts or "n/a",
                    _fmt(r.gate_acc, ".3f"),
                    _fmt(r.rmse_gate, ".3f"),
                    _fmt(r.gate_cos, ".3f"),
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
            with _one_thread():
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
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--repeat", type=int, default=3, help="runs per fit (default 3)"
    )
    parser.add_argument(
        "--quick",
        action="store_true",
        help="one run per fit; tactile N = 600, shapes 32 x 32 with N = 400; "
        "parts c to f on N <= 1000",
    )
    parser.add_argument(
        "--out", type=Path, help="also write the report (markdown) here"
    )
    parser.add_argument(
        "--profile", action="store_true", help="also profile each TME fit with cProfile"
    )
    parser.add_argument("--top", type=int, default=10, help="rows per profile listing")
    parser.add_argument(
        "--skip-scaling",
        action="store_true",
        help="skip parts c to f (order 1, scaling in N, peak memory, stall)",
    )
    parser.add_argument("--rss-child", type=int, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.rss_child is not None:
        rss_child(args.rss_child)
        return 0
    repeat = 1 if args.quick else args.repeat
    if repeat < 1:
        parser.error("--repeat must be >= 1")

    command = " ".join(
        [f"{v}={_ENV_BEFORE[v]}" for v in _THREAD_VARS if _ENV_BEFORE[v] is not None]
        + ["python", shlex.join(sys.argv if argv is None else [sys.argv[0], *argv])]
    )
    machine = machine_description()
    header = ["# tme training benchmark", "", f"command: `{command}`", ""]
    header += [f"- {line}" for line in machine]
    header += [
        f"- {repeat} run(s) per fit, time.perf_counter around fit, random_state=0",
        "",
    ]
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
    if not args.skip_scaling:
        parts = [
            run_order1(1000 if args.quick else 2000, repeat),
            run_scaling(
                [250, 500, 1000] if args.quick else [1000, 2000, 4000, 8000, 16000],
                repeat,
            ),
            run_rss(1000 if args.quick else 100_000),
            run_stall(200 if args.quick else 2000),
        ]
        for part in parts:
            print("\n" + part, flush=True)
        text += "\n" + "\n\n".join(parts) + "\n"
    if args.profile:
        prof = profile_fits(entries, args.top)
        print("\n" + prof)
        text += "\n" + prof + "\n"
    if args.out is not None:
        args.out.write_text(text)
        print(f"\nwrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
