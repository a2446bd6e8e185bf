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
c. ranks ``"auto"`` (``max_rank=3``) on the simulated tactile participants of
   ``tme reproduce tmg`` (8 x 40, 6 movements, started from the movement labels),
   held out by whole repetitions (``groups``), against every fixed (gate, expert)
   rank pair in 1..3: test RMSE on the transitions of each, the ratio of the chosen
   ranks' RMSE to the best fixed pair's (target: at most 1.05 for every
   participant). ``--held-out`` says what is held out: whole stimulus cycles
   (default), whole repetitions (between which the simulated bracelet moves) or
   random samples.
d. ``n_experts="auto"`` (``max_experts=8``, ranks 1, no labels, held out as in
   c) on the same participants: the number chosen (target: 6).
e. what d's choice sees, against what the test says: every number of experts
   1..8 fixed (ranks 1, no labels, the default start), fitted on the fitted part
   of a held-out split like d's (``tme.selection.held_out_split``, the same
   groups) and scored on its held-out part (log-likelihood per sample, RMSE);
   then fitted on all the training samples and scored on the test transitions.

BLAS is pinned to one thread (set before NumPy is imported). Usage::

    python benches/python/bench_selection.py [--part a|b|c|d|e] [--seeds 0 1 2] \
        [--participants 0 1 ... 8] [--held-out cycle|repetition|random] \
        [--simulator calibrated|original]
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402

import numpy as np  # noqa: E402
import tme  # noqa: E402
from tme.datasets import make_cp_mixture, make_tme_data  # noqa: E402
from tme.datasets.tmg import SIMULATORS  # noqa: E402
from tme.experiments.common import rmse  # noqa: E402
from tme.experiments.shapes import true_weights  # noqa: E402
from tme.experiments.tmg import TmgSettings  # noqa: E402
from tme.experiments.tmg.study import participant_data  # noqa: E402
from tme.selection import held_out_split  # noqa: E402

#: The fixed (gate, expert) rank pairs part c compares the choice with.
_PAIRS = [(g, e) for g in (1, 2, 3) for e in (1, 2, 3)]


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


def part_e(participants: list[int], held_out: str, settings: TmgSettings) -> None:
    """Every fixed K on part d's held-out split, from the default start only."""
    print("e. every fixed number of experts (ranks 1, no labels, the default start)")
    print(
        f"   on the tactile participants: on d's held-out split (by {held_out}), "
        "and the test"
    )
    print(
        "| participant | K | held-out log-likelihood per sample | held-out RMSE | "
        "test RMSE |"
    )
    print("| --- | --- | --- | --- | --- |")
    for p in participants:
        _, d, y_test, _ = participant_data(p, settings)
        n = len(d.Y_train)
        fitted, valid = held_out_split(
            n, 0.2, _held_out_groups(d, held_out), np.random.RandomState(0), 16, "e"
        )
        for k in range(1, 9):
            part = tme.TensorMixtureOfExperts(k, 1, 1, random_state=0)
            _quiet_fit(part, d.X_train[fitted], d.Y_train[fitted])
            xv, yv = d.X_train[valid], d.Y_train[valid]
            ll = part.log_likelihood(xv, yv) / len(valid)
            whole = tme.TensorMixtureOfExperts(k, 1, 1, random_state=0)
            _quiet_fit(whole, d.X_train, d.Y_train)
            print(
                f"| {p} | {k} | {ll:.2f} | {rmse(part.predict(xv), yv):.4f} | "
                f"{rmse(whole.predict(d.X_test), y_test):.4f} |",
                flush=True,
            )


def _quiet_fit(model: tme.TensorMixtureOfExperts, *args, **kw) -> float:
    """Fit with warnings silenced; the seconds it took."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        t0 = time.perf_counter()
        model.fit(*args, **kw)
        return time.perf_counter() - t0


def _held_out_groups(d, held_out: str):
    """The ``groups`` of a fit: whole repetitions, whole stimulus cycles (a
    movement in one repetition), or None (random samples)."""
    if held_out == "repetition":
        return d.groups
    if held_out == "cycle":
        return d.groups * (int(d.labels.max()) + 1) + d.labels
    return None


def part_c(participants: list[int], held_out: str, settings: TmgSettings) -> None:
    print("c. ranks 'auto' (max_rank 3) on the tactile participants, labels start,")
    print(f"   held out by {held_out}, against the fixed (gate, expert) rank pairs")
    print(
        "| participant | chosen (gate; experts) | chosen RMSE | best fixed pair | "
        "best fixed RMSE | ratio | auto s | RMSE per fixed pair |"
    )
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    worst = 0.0
    for p in participants:
        _, d, y_test, _ = participant_data(p, settings)
        fixed = {}
        for g, e in _PAIRS:
            model = tme.TensorMixtureOfExperts(6, g, e, random_state=0)
            _quiet_fit(model, d.X_train, d.Y_train, init_labels=d.labels)
            fixed[g, e] = rmse(model.predict(d.X_test), y_test)
        auto = tme.TensorMixtureOfExperts(6, "auto", "auto", max_rank=3, random_state=0)
        seconds = _quiet_fit(
            auto,
            d.X_train,
            d.Y_train,
            init_labels=d.labels,
            groups=_held_out_groups(d, held_out),
        )
        chosen = rmse(auto.predict(d.X_test), y_test)
        best = min(fixed, key=fixed.get)
        ratio = chosen / fixed[best]
        worst = max(worst, ratio)
        per_pair = ", ".join(f"{g}/{e}: {v:.4f}" for (g, e), v in fixed.items())
        ranks = ",".join(map(str, auto.expert_rank_))
        print(
            f"| {p} | {auto.gate_rank_}; {ranks} | {chosen:.4f} | {best} | "
            f"{fixed[best]:.4f} | {ratio:.3f} | {seconds:.1f} | {per_pair} |"
        )
    print(f"worst ratio: {worst:.3f} (target: at most 1.05)")


def part_d(participants: list[int], held_out: str, settings: TmgSettings) -> None:
    print("d. n_experts='auto' (max_experts 8, ranks 1, no labels) on the tactile")
    print(f"   participants, held out by {held_out}")
    print("| participant | chosen K | held-out per K | seconds |")
    print("| --- | --- | --- | --- |")
    hits = 0
    for p in participants:
        _, d, _, _ = participant_data(p, settings)
        model = tme.TensorMixtureOfExperts("auto", 1, 1, max_experts=8, random_state=0)
        seconds = _quiet_fit(
            model, d.X_train, d.Y_train, groups=_held_out_groups(d, held_out)
        )
        scores = ", ".join(
            f"{r['n_experts']}: {r['held_out']:.3f}"
            for r in model.selection_
            if r["step"] == "experts"
        )
        hits += model.n_experts_ == 6
        print(f"| {p} | {model.n_experts_} | {scores} | {seconds:.1f} |")
    print(f"chose 6: {hits} of {len(participants)}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument("--part", choices=("a", "b", "c", "d", "e"), default=None)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--participants", type=int, nargs="+", default=list(range(9)))
    parser.add_argument(
        "--held-out", choices=("repetition", "cycle", "random"), default="cycle"
    )
    parser.add_argument("--simulator", choices=tuple(SIMULATORS), default="calibrated")
    args = parser.parse_args()
    settings = TmgSettings(parameters=SIMULATORS[args.simulator])
    print(f"machine: {platform.processor() or platform.machine()}, one BLAS thread")
    if args.part in (None, "a"):
        part_a(args.seeds)
    if args.part in (None, "b"):
        part_b(args.seeds)
    if args.part in (None, "c"):
        part_c(args.participants, args.held_out, settings)
    if args.part in (None, "d"):
        part_d(args.participants, args.held_out, settings)
    if args.part in (None, "e"):
        part_e(args.participants, args.held_out, settings)


if __name__ == "__main__":
    main()
