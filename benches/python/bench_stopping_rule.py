#!/usr/bin/env python
"""How the EM stopping rule trades time for quality on the paper's shape problem.

Fits the shapes TME of ``bench_fit.py`` (64 x 64, N = 1000, noise 10 %, lambda 0.1,
ranks 2/2, true labels as start) with increasing ``max_iter`` and prints a markdown
table: EM iterations, fit time, penalised log-likelihood, expert weight RMSE and the
cosine between the fitted gate difference V_1 - V_0 and the true cross.

Usage::

    OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 \
        python benches/python/bench_stopping_rule.py
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import sys  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "python"))

import bench_fit  # noqa: E402
from tme.datasets.shapes import make_tme_data, shape_image  # noqa: E402


def main() -> None:
    gate = shape_image("cross")
    experts = np.stack([shape_image("disk"), shape_image("t_shape")])
    X, y, labels = make_tme_data(gate, experts, 500, noise=0.1, random_state=0)
    columns = ["max_iter", "n_iter_", "fit (s)", "pen. logL"]
    columns += ["disk RMSE", "T RMSE", "gate cosine"]
    print("| " + " | ".join(columns) + " |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for max_iter in (1, 3, 5, 10, 20, 40, 100):
        model = bench_fit.shapes_tme(max_iter=max_iter)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the short runs stop on max_iter
            start = time.perf_counter()
            model.fit(X, y, init_labels=labels)
            seconds = time.perf_counter() - start
        perm = bench_fit._match_experts(model, X, labels)
        fitted = np.stack([bench_fit._dense(f)[0] for f in model.expert_factors_])
        fitted = fitted[perm]
        gates = bench_fit._dense(model.gate_factors_)[perm]
        diff = gates[1] - gates[0]
        cosine = np.sum(diff * gate) / (np.linalg.norm(diff) * np.linalg.norm(gate))
        print(
            f"| {max_iter} | {model.n_iter_} | {seconds:.2f} | "
            f"{model.log_likelihood_[-1]:.1f} | "
            f"{bench_fit._rmse(fitted[0], experts[0]):.4f} | "
            f"{bench_fit._rmse(fitted[1], experts[1]):.4f} | {cosine:.3f} |"
        )


if __name__ == "__main__":
    main()
