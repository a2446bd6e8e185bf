"""Write the model, inputs and control configuration the C example runs on.

    python make_model.py OUT_DIR

OUT_DIR/model.tme: a TensorMixtureOfExperts (2 experts, 4 outputs) on 3 x 4 inputs;
OUT_DIR/inputs.txt: 24 samples of 12 values, one per line, two of them with NaN or inf;
OUT_DIR/control.json: a configuration driving arm and hand from the 4 outputs.
"""

from __future__ import annotations

import json
import sys
import warnings
from pathlib import Path

import numpy as np
import tme


def main(out: Path) -> None:
    rng = np.random.default_rng(0)
    X = rng.normal(size=(300, 3, 4))
    W = rng.normal(size=(4, 3, 4)) / 3.0
    side = X[:, 0, :2].sum(axis=1) > 0
    y = np.einsum("nij,kij->nk", X, W) * np.where(side, 1.0, -0.5)[:, None]
    model = tme.TensorMixtureOfExperts(
        n_experts=2, gate_rank=1, expert_rank=1, max_iter=30, random_state=0
    )
    with warnings.catch_warnings():
        # Converged or not, the fitted model is what C and Python must agree on.
        warnings.simplefilter("ignore")
        model.fit(X, y, init_labels=side.astype(int))
    model.save(out / "model.tme")

    rows = rng.normal(size=(24, 12))
    rows[7, 3] = np.nan
    rows[15, 0] = np.inf
    with open(out / "inputs.txt", "w") as f:
        for row in rows:
            f.write(" ".join(repr(float(v)) for v in row) + "\n")

    config = {
        "rate_hz": 50.0,
        "filter": {"cutoff_hz": 5.0},
        "arm": {
            "forward": {"output": 0, "threshold": 0.05, "gain": 0.5},
            "backward": {"output": 1, "threshold": 0.05, "gain": 0.5},
            "max_velocity": 0.25,
        },
        "hand": {
            "close": {"output": 2, "threshold": 0.0, "gain": 1.5},
            "open": {"output": 3, "threshold": 0.05, "gain": 1.5},
            "max_rate": 1.0,
        },
        "holding": {"enabled": True, "release_threshold": 0.6},
    }
    (out / "control.json").write_text(json.dumps(config, indent=2) + "\n")


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit(__doc__)
    main(Path(sys.argv[1]))
