#!/usr/bin/env python
"""Scaling benchmark of the tme fits on one core: order 1, N, memory, the stall.

Four parts (issue 12), on the synthetic tactile data of bench_fit.py's part (a)
(8 x 40 inputs, 6 outputs, a known 6-expert model):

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

Parts a and b (the tactile-sized and the shapes fits) are in bench_fit.py; the run
header, the tactile data and the timing loop are shared with it through
_fit_common.py.

BLAS is pinned to one thread (environment variables set before NumPy is imported,
and threadpoolctl when installed). Every fit uses random_state=0; the time is
``time.perf_counter`` around ``fit``, best and median of ``--repeat`` runs (part f:
one run).

Usage::

    OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 python benches/python/bench_scaling.py \
        [--repeat N] [--quick] [--out FILE]
"""

from __future__ import annotations

import os

_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
_ENV_BEFORE = {v: os.environ.get(v) for v in _THREAD_VARS}
for _var in _THREAD_VARS:
    os.environ[_var] = "1"

import argparse  # noqa: E402
import resource  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from dataclasses import dataclass  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402
from unittest import mock  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "python"))

import _fit_common as common  # noqa: E402
import tme  # noqa: E402
import tme.em  # noqa: E402

# ------------------------------------------------------ issue 12: order 1, N


def tactile_tme(**overrides: Any) -> Any:
    """The TME of problem (a): 6 experts, gate and expert rank 2."""
    params = dict(n_experts=6, gate_rank=2, expert_rank=2, random_state=0)
    return tme.TensorMixtureOfExperts(**{**params, **overrides})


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


def run_order1(n: int, repeat: int) -> str:
    """Part (c): the vector ME against TRR rank 2 on the same (n, 320) data."""
    X, Y, labels, _ = common.make_tactile(n, seed=0)
    X2 = X.reshape(n, -1)
    trr, t_trr, _ = common.time_fit(
        lambda: tme.TensorRidge(rank=2, random_state=0), lambda m: m.fit(X, Y), repeat
    )
    clock, patch = em_clock()
    with patch:
        me, t_me, caught = common.time_fit(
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
            f"{np.median(t_me):.3f} | {me.n_iter_} EM | {common.fmt(me.converged_)} | "
            f"{clock.per_iteration():.4f} | {me.score(X2, Y):.4f} | "
            f"{common.fmt(monotone)} | {', '.join(caught) or 'none'} |",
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
        X, Y, labels, _ = common.make_tactile(n, seed=0)
        trr, t_trr, _ = common.time_fit(
            lambda: tme.TensorRidge(rank=2, random_state=0),
            lambda m, X=X, Y=Y: m.fit(X, Y),
            repeat,
        )
        clock, patch = em_clock()
        with patch:
            model, t_tme, _ = common.time_fit(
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
            f"{model.n_iter_} | {per_iter[-1]:.4f} | {common.fmt(bool(stalled))} |"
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
    X, Y, labels, _ = common.make_tactile(n, seed=0)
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
    X, Y, _, _ = common.make_tactile(n, seed=0)
    labels = np.random.default_rng(1).integers(0, 2, n)
    rows = []
    for name, factor in (("with the stall rule", tme.em.STALL_FACTOR), ("without", 0)):
        with mock.patch.object(tme.em, "STALL_FACTOR", factor):
            model, times, _ = common.time_fit(
                lambda: tme.TensorMixtureOfExperts(
                    n_experts=2, gate_rank=2, expert_rank=2, random_state=0
                ),
                lambda m: m.fit(X, Y, init_labels=labels),
                1,
            )
        rows.append(
            f"| {name} | {times[0]:.2f} | {model.n_iter_} | "
            f"{common.fmt(model.converged_)} | {model.log_likelihood_[-1]:.2f} | "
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


def main(argv: list[str] | None = None) -> int:
    parser = common.parser_with_common_options(
        __doc__.split("\n\n")[0], "one run per fit; parts c to f on N <= 1000"
    )
    parser.add_argument("--rss-child", type=int, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.rss_child is not None:
        rss_child(args.rss_child)
        return 0
    repeat = common.runs_per_fit(parser, args)

    header = common.run_header(
        "# tme training benchmark: scaling", _ENV_BEFORE, argv, repeat
    )
    print("\n".join(header), flush=True)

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
    text = "\n".join(header) + "\n" + "\n\n".join(parts) + "\n"
    common.write_report(args.out, text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
