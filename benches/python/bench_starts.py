#!/usr/bin/env python
"""Data-driven starts of the TME on the 64 x 64 shapes at ranks (2, 2), against the
start from the true assignments (issue 11; docs/reproduction.md, "Where we differ").

a. rank continuation: a rank-(1, 1) fit (``init="auto"``, 5 starts), then EM at
   (2, 2) (and (1, 2), (2, 3)) from its posterior assignments, beside the same ranks
   from the true assignments.
b. many subspace starts: 12 fits of ``init="subspace"``, one start each, different
   seeds.
c. what the subspace basin is: per-expert RMSE, the gate's cosine with the cross,
   the share of samples assigned right, the experts' noise s.d., against the same
   figures from the true assignments.
d. hard alternating fits from the subspace fit: a rank-2 TRR per group, each
   sample moved to the expert of the smaller residual, until nothing moves; with
   ``--keep F < 1``, each expert fitted on the share F of its group with the
   smallest residuals (30 rounds).
e. how wide the true assignments' basin is: EM at (2, 2) from the true assignments
   with a share of them (5 % to 30 %) flipped at random.
f. cross-fitted reassignment: each sample moved to the expert whose rank-2 TRR,
   fitted on the other folds' members of its group (5 folds), predicts it better
   (10 rounds at most), from the true assignments, from 20 % of them flipped, and
   from the subspace fit; then EM at (2, 2) from the groups.

Pooled expert RMSE: the better of the two matchings of fitted to true experts.
BLAS is pinned to one thread (set before NumPy is imported). Usage::

    python benches/python/bench_starts.py --part a|b|c|d|e|f --seed S [--keep F]
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402

import numpy as np  # noqa: E402
from scipy.stats import norm  # noqa: E402
from tme import TensorMixtureOfExperts, TensorRidge  # noqa: E402
from tme.datasets import make_tme_data  # noqa: E402
from tme.experiments.shapes.recovery import dense_weights, true_weights  # noqa: E402

SIZE = 64


def _model(gate_rank: int, expert_rank: int, **kw: object) -> TensorMixtureOfExperts:
    return TensorMixtureOfExperts(
        2,
        gate_rank,
        expert_rank,
        gate_alpha=0.1,
        expert_alpha=0.1,
        input_shape=None,
        max_iter=200,
        random_state=kw.pop("random_state", 0),
        **kw,  # type: ignore[arg-type]
    )


def _experts(est: TensorMixtureOfExperts) -> np.ndarray:
    images = [dense_weights(f)[0] for f in est.expert_factors_]
    return np.stack(images).reshape(-1, SIZE, SIZE)


def _matching(est: TensorMixtureOfExperts, truth: np.ndarray) -> list[int]:
    w = _experts(est)
    same = np.mean((w[[0, 1]] - truth) ** 2)
    return [0, 1] if same <= np.mean((w[[1, 0]] - truth) ** 2) else [1, 0]


def _pooled(est: TensorMixtureOfExperts, truth: np.ndarray) -> float:
    w = _experts(est)[_matching(est, truth)]
    return float(np.sqrt(np.mean((w - truth) ** 2)))


def _log_joint(est: TensorMixtureOfExperts, X: np.ndarray, y: np.ndarray) -> np.ndarray:
    gate = est.gate_probabilities(X)
    means = est.predict_experts(X).reshape(len(y), 2)
    sd = np.sqrt(np.asarray(est.covariances_).reshape(2))
    return np.log(gate + 1e-300) + norm.logpdf(y[:, None], means, sd)


def _right(found: np.ndarray, labels: np.ndarray) -> float:
    share = float(np.mean(found == labels))
    return max(share, 1.0 - share)


def part_a(X: np.ndarray, y: np.ndarray, labels: np.ndarray, truth: np.ndarray) -> None:
    t0 = time.perf_counter()
    first = _model(1, 1, init="auto", n_init=5).fit(X, y)
    assigned = _log_joint(first, X, y).argmax(axis=1)
    print(
        f"(1, 1) auto: RMSE {_pooled(first, truth):.3f}, "
        f"assigned right {_right(assigned, labels):.3f} "
        f"({time.perf_counter() - t0:.0f} s)"
    )
    for g, e in ((2, 2), (1, 2), (2, 3)):
        grown = _model(g, e, init="labels").fit(X, y, init_labels=assigned)
        known = _model(g, e, init="labels").fit(X, y, init_labels=labels)
        print(
            f"({g}, {e}) from the (1, 1) assignments: "
            f"RMSE {_pooled(grown, truth):.3f}, "
            f"log-lik {grown.log_likelihood_[-1]:.1f}; from the true ones: "
            f"{_pooled(known, truth):.3f}, {known.log_likelihood_[-1]:.1f}"
        )


def part_b(X: np.ndarray, y: np.ndarray, truth: np.ndarray) -> None:
    for start in range(12):
        est = _model(2, 2, init="subspace", random_state=100 + start).fit(X, y)
        print(
            f"subspace start {start}: RMSE {_pooled(est, truth):.3f}, "
            f"log-lik {est.log_likelihood_[-1]:.1f}, {est.n_iter_} iterations"
        )


def part_c(
    X: np.ndarray,
    y: np.ndarray,
    labels: np.ndarray,
    gate: np.ndarray,
    truth: np.ndarray,
) -> None:
    for name, kw in (("true", {"init": "labels"}), ("subspace", {"init": "subspace"})):
        est = _model(2, 2, **kw).fit(
            X, y, init_labels=labels if name == "true" else None
        )
        order = _matching(est, truth)
        w = _experts(est)[order]
        v = dense_weights(est.gate_factors_).reshape(-1, SIZE, SIZE)[order]
        diff = v[1] - v[0]
        cosine = float(
            np.sum(diff * gate) / np.linalg.norm(diff) / np.linalg.norm(gate)
        )
        assigned = _log_joint(est, X, y)[:, order].argmax(axis=1)
        sd = np.sqrt(np.asarray(est.covariances_).ravel())[order]
        print(
            f"{name}: disk {np.sqrt(np.mean((w[0] - truth[0]) ** 2)):.3f}, "
            f"T {np.sqrt(np.mean((w[1] - truth[1]) ** 2)):.3f}, gate cosine "
            f"{cosine:.3f}, assigned right {np.mean(assigned == labels):.3f}, "
            f"noise s.d. {np.round(sd, 2)}, log-lik {est.log_likelihood_[-1]:.1f}"
        )


def part_d(
    X: np.ndarray, y: np.ndarray, labels: np.ndarray, truth: np.ndarray, keep: float
) -> None:
    start = _model(2, 2, init="subspace").fit(X, y)
    means = start.predict_experts(X).reshape(len(y), 2)
    group = np.argmin(np.abs(y[:, None] - means), axis=1)
    print(f"start: assigned right {_right(group, labels):.3f}")
    for round_ in range(30):
        residual = np.abs(y - means[np.arange(len(y)), group])
        fitted = []
        for k in range(2):
            members = np.flatnonzero(group == k)
            members = members[np.argsort(residual[members])]
            members = members[: int(keep * len(members))]
            fitted.append(TensorRidge(rank=2, alpha=0.1).fit(X[members], y[members]))
        means = np.stack([m.predict(X) for m in fitted], axis=1)
        moved = np.argmin(np.abs(y[:, None] - means), axis=1)
        changed = int(np.sum(moved != group))
        group = moved
        print(
            f"round {round_}: assigned right {_right(group, labels):.3f}, "
            f"moved {changed}"
        )
        if changed == 0:
            break
    final = _model(2, 2, init="labels").fit(X, y, init_labels=group)
    print(f"EM from there: RMSE {_pooled(final, truth):.3f}")


def _flipped(labels: np.ndarray, share: float, rng: np.random.Generator) -> np.ndarray:
    out = labels.copy()
    flip = rng.random(len(out)) < share
    out[flip] = 1 - out[flip]
    return out


def _em_from(
    X: np.ndarray,
    y: np.ndarray,
    group: np.ndarray,
    labels: np.ndarray,
    truth: np.ndarray,
) -> str:
    """EM at (2, 2) from the assignments ``group``: what it ends at."""
    est = _model(2, 2, init="labels").fit(X, y, init_labels=group)
    right = _right(_log_joint(est, X, y).argmax(axis=1), labels)
    return (
        f"RMSE {_pooled(est, truth):.3f}, "
        f"log-lik {est.log_likelihood_[-1]:.1f}, assigned right {right:.3f}"
    )


def part_e(X: np.ndarray, y: np.ndarray, labels: np.ndarray, truth: np.ndarray) -> None:
    rng = np.random.default_rng(1)
    for share in (0.0, 0.05, 0.1, 0.15, 0.2, 0.3):
        group = _flipped(labels, share, rng)
        print(
            f"{share:.0%} flipped ({_right(group, labels):.3f} right): "
            f"EM {_em_from(X, y, group, labels, truth)}"
        )


def part_f(
    X: np.ndarray, y: np.ndarray, labels: np.ndarray, truth: np.ndarray, folds: int = 5
) -> None:
    rng = np.random.default_rng(1)
    subspace = _model(2, 2, init="subspace").fit(X, y)
    starts = {
        "true assignments": labels,
        "20 % flipped": _flipped(labels, 0.2, rng),
        "subspace fit": _log_joint(subspace, X, y).argmax(axis=1),
    }
    fold = rng.integers(folds, size=len(y))
    for name, group in starts.items():
        rounds = [f"{_right(group, labels):.3f}"]
        for _ in range(10):
            out_of_fold = np.zeros((len(y), 2))
            for f in range(folds):
                fitted, held = fold != f, fold == f
                for k in range(2):
                    members = fitted & (group == k)
                    ridge = TensorRidge(rank=2, alpha=0.1).fit(X[members], y[members])
                    out_of_fold[held, k] = ridge.predict(X[held])
            moved = np.argmin(np.abs(y[:, None] - out_of_fold), axis=1)
            changed = int(np.sum(moved != group))
            group = moved
            rounds.append(f"{_right(group, labels):.3f}")
            if changed == 0:
                break
        print(
            f"from the {name}: assigned right per round {' '.join(rounds)}; "
            f"EM {_em_from(X, y, group, labels, truth)}"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument("--part", choices=("a", "b", "c", "d", "e", "f"), required=True)
    parser.add_argument("--seed", type=int, default=0, help="data seed")
    parser.add_argument("--keep", type=float, default=1.0, help="part d's share")
    args = parser.parse_args()
    gate, truth = true_weights(SIZE)
    X, y, labels = make_tme_data(gate, truth, 500, 0.1, random_state=args.seed)
    warnings.simplefilter("ignore")
    print(f"data seed {args.seed}, part {args.part}, one BLAS thread")
    if args.part == "a":
        part_a(X, y, labels, truth)
    elif args.part == "b":
        part_b(X, y, truth)
    elif args.part == "c":
        part_c(X, y, labels, gate, truth)
    elif args.part == "d":
        part_d(X, y, labels, truth, args.keep)
    elif args.part == "e":
        part_e(X, y, labels, truth)
    else:
        part_f(X, y, labels, truth)


if __name__ == "__main__":
    main()
