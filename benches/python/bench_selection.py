#!/usr/bin/env python
"""The automatic choices of the TME, measured against the truth (issue 11).

a. ``n_experts="auto"`` on random CP mixtures (``tme.datasets.make_cp_mixture``):
   16 x 16 inputs, N = 2000, 2, 3 and 4 experts of rank 2, gate rank 1, noise 5 %,
   data seeds 0, 1, 2; the fit knows the ranks and chooses the number of experts
   (``max_experts=6``, one data-driven start per candidate). Prints the number
   chosen against the truth.
b. ``expert_rank="auto"`` and ``gate_rank="auto"`` (``max_rank=3``) on the 64 x 64
   shapes (gate = cross, experts = disk and T-shape, N = 1000, noise 10 %, lambda
   0.1), started from the true assignments so that only the ranks are chosen; then
   one fit at the chosen ranks with the same start. Prints the chosen ranks and the
   ratio of the two fit times (target: at most 3).

BLAS is pinned to one thread (set before NumPy is imported). Usage::

    python benches/python/bench_selection.py [--part a|b] [--seeds 0 1 2]
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402

import tme  # noqa: E402
from tme.datasets import make_cp_mixture, make_tme_data  # noqa: E402
from tme.experiments.shapes import true_weights  # noqa: E402


def part_a(seeds: list[int]) -> None:
    print("a. n_experts='auto', 16 x 16, N = 2000, expert rank 2, gate rank 1")
    print("| true K | seed | chosen K | held-out per K | seconds |")
    print("| --- | --- | --- | --- | --- |")
    hits = 0
    for k in (2, 3, 4):
        for seed in seeds:
            X, y, _ = make_cp_mixture(2000, (16, 16), [2] * k, 1, 0.05, seed)
            model = tme.TensorMixtureOfExperts(
                "auto", 1, 2, max_experts=6, random_state=seed
            )
            t0 = time.perf_counter()
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                model.fit(X, y)
            seconds = time.perf_counter() - t0
            scores = ", ".join(
                f"{r['n_experts']}: {r['held_out']:.3f}"
                for r in model.selection_
                if r["step"] == "experts"
            )
            hits += model.n_experts_ == k
            print(f"| {k} | {seed} | {model.n_experts_} | {scores} | {seconds:.1f} |")
    print(f"recovered: {hits} of {3 * len(seeds)}")


def part_b(seeds: list[int]) -> None:
    print("b. ranks 'auto' (max_rank 3) on the 64 x 64 shapes, true-assignment start")
    print("| seed | gate rank | expert ranks (disk, T) | auto s | fixed s | ratio |")
    print("| --- | --- | --- | --- | --- | --- |")
    gate, experts = true_weights(64)
    for seed in seeds:
        X, y, labels = make_tme_data(gate, experts, 500, 0.1, random_state=seed)
        kw = dict(gate_alpha=0.1, expert_alpha=0.1, random_state=seed)
        auto = tme.TensorMixtureOfExperts(2, "auto", "auto", max_rank=3, **kw)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            t0 = time.perf_counter()
            auto.fit(X, y, init_labels=labels)
            t_auto = time.perf_counter() - t0
            fixed = tme.TensorMixtureOfExperts(
                2, auto.gate_rank_, auto.expert_rank_, **kw
            )
            t0 = time.perf_counter()
            fixed.fit(X, y, init_labels=labels)
            t_fixed = time.perf_counter() - t0
        # labels 0 = disk, 1 = T: expert k started from label k
        print(
            f"| {seed} | {auto.gate_rank_} | {auto.expert_rank_} | {t_auto:.1f} | "
            f"{t_fixed:.1f} | {t_auto / t_fixed:.2f} |"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument("--part", choices=("a", "b"), default=None)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    args = parser.parse_args()
    print(f"machine: {platform.processor() or platform.machine()}, one BLAS thread")
    if args.part in (None, "a"):
        part_a(args.seeds)
    if args.part in (None, "b"):
        part_b(args.seeds)


if __name__ == "__main__":
    main()
