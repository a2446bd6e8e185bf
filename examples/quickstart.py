"""Quick start: fit the three tme models on simulated 8 x 40 bracelet-like data,
save one model file, load it back and check the predictions agree.

Run with ``python examples/quickstart.py`` (a few seconds). This stands in for
``tme demo`` until the command line exists.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np
import tme


def simulate(rng: np.random.Generator, n: int = 1200, movements: int = 3):
    """Each movement presses its own rank-1 pattern around and along the forearm."""
    around = np.linspace(0, 2 * np.pi, 8, endpoint=False)
    along = np.linspace(0, 1, 40)
    patterns = np.stack(
        [
            np.outer(
                1 + np.cos(around - 2 * np.pi * k / movements),
                np.exp(-((along - 0.3 - 0.2 * k) ** 2) / 0.02),
            )
            for k in range(movements)
        ]
    )
    labels = rng.integers(movements, size=n)
    activation = rng.uniform(0, 1, size=n)
    X = activation[:, None, None] * patterns[labels] + 0.05 * rng.normal(
        size=(n, 8, 40)
    )
    Y = np.zeros((n, movements))
    Y[np.arange(n), labels] = activation
    return X, Y, labels


def main() -> None:
    rng = np.random.default_rng(0)
    X, Y, labels = simulate(rng)
    train, test = slice(0, 900), slice(900, None)

    t0 = time.perf_counter()
    trr = tme.TensorRidge(rank=2, random_state=0).fit(X[train], Y[train])
    t1 = time.perf_counter()
    model = tme.TensorMixtureOfExperts(
        n_experts=3, gate_rank=1, expert_rank=1, random_state=0
    )
    model.fit(X[train], Y[train], init_labels=labels[train])
    t2 = time.perf_counter()
    gate = tme.TensorLogisticRegression(rank=1, random_state=0).fit(
        X[train], labels[train]
    )

    def rmse(pred: np.ndarray) -> float:
        return float(np.sqrt(np.mean((pred - Y[test]) ** 2)))

    print(
        f"TensorRidge (rank 2):        test RMSE {rmse(trr.predict(X[test])):.4f}"
        f"  fit {t1 - t0:.2f} s"
    )
    print(
        f"TensorMixtureOfExperts (3):  test RMSE {rmse(model.predict(X[test])):.4f}"
        f"  fit {t2 - t1:.2f} s, "
        f"{model.n_iter_} EM iterations, converged={model.converged_}"
    )
    print(
        "TensorLogisticRegression:    test accuracy "
        f"{gate.score(X[test], labels[test]):.3f}"
    )

    path = Path(tempfile.mkdtemp()) / "tme-quickstart.tme"
    model.save(path)
    loaded = tme.load(path)
    same = np.array_equal(loaded.predict(X[test]), model.predict(X[test]))
    ref = np.abs(tme.reference_predict(path, X[test]) - model.predict(X[test])).max()
    print(
        f"saved {path} ({path.stat().st_size} bytes); "
        f"reloaded predictions identical: {same}; "
        f"NumPy reference forward pass max difference {ref:.2e}"
    )


if __name__ == "__main__":
    main()
