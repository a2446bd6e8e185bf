"""Quick start: fit the three tme models on simulated 8 x 40 bracelet data,
save one model file, load it back and check the predictions agree.

Run with ``python examples/quickstart.py``. It took 7 to 14 s in three runs on a
2-vCPU AMD EPYC VM shared with other jobs. ``tme demo`` is the longer walk through the
same steps: three participants, the Rust core in a real-time style loop, and plots.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np
import tme
from tme.datasets import simulate_participant, train_test_split


def main() -> None:
    # one virtual participant of the bracelet simulator (docs/data.md), at 5 Hz
    rec = simulate_participant(0, rate_hz=5.0, random_state=0)
    X_train, Y_train, labels_train, X_test, Y_test = train_test_split(rec)

    t0 = time.perf_counter()
    trr = tme.TensorRidge(rank=1, random_state=0).fit(X_train, Y_train)
    t1 = time.perf_counter()
    model = tme.TensorMixtureOfExperts(
        n_experts=6, gate_rank=1, expert_rank=1, random_state=0
    )
    model.fit(X_train, Y_train, init_labels=labels_train)
    t2 = time.perf_counter()
    # which movement: from the frames at full activation (at rest all look alike)
    active = Y_train.max(axis=1) > 0.5
    gate = tme.TensorLogisticRegression(rank=1, random_state=0).fit(
        X_train[active], labels_train[active]
    )

    def rmse(pred: np.ndarray) -> float:
        return float(np.sqrt(np.mean((pred - Y_test) ** 2)))

    print(
        f"TensorRidge (rank 1):        test RMSE {rmse(trr.predict(X_test)):.4f}"
        f"  fit {t1 - t0:.2f} s"
    )
    print(
        f"TensorMixtureOfExperts (6):  test RMSE {rmse(model.predict(X_test)):.4f}"
        f"  fit {t2 - t1:.2f} s, "
        f"{model.n_iter_} EM iterations, converged={model.converged_}"
    )
    print(
        "TensorLogisticRegression:    movement accuracy on the active frames "
        f"{gate.score(X_train[active], labels_train[active]):.3f}"
    )

    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "tme-quickstart.tme"
        model.save(path)
        loaded = tme.load(path)
        same = np.array_equal(loaded.predict(X_test), model.predict(X_test))
        ref = np.abs(tme.reference_predict(path, X_test) - model.predict(X_test)).max()
        print(
            f"saved {path.name} ({path.stat().st_size} bytes); "
            f"reloaded predictions identical: {same}; "
            f"NumPy reference forward pass max difference {ref:.2e}"
        )


if __name__ == "__main__":
    main()
