"""The README's Python example runs and does what it says."""

import re
from pathlib import Path

import numpy as np
from _tolerance import forward_bounds

README = Path(__file__).resolve().parents[1] / "README.md"


def test_readme_example_runs(tmp_path, monkeypatch):
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)
    assert blocks, "README.md has no python example"
    monkeypatch.chdir(tmp_path)
    scope: dict = {}
    exec(compile(blocks[0], "README.md", "exec"), scope)
    assert (tmp_path / "model.tme").exists()
    np.testing.assert_array_equal(scope["same"], scope["model"].predict(scope["X"]))
    assert scope["model"].score(scope["X"], scope["y"]) > 0.9
    # the Rust core against NumPy: two orders of the same sums (forward_bounds)
    model, x = scope["model"], scope["X"][:1]
    err = np.abs(scope["out"] - model.predict(x)[0])
    assert np.all(err <= forward_bounds(model.to_bytes(), x)["prediction"][0])


def test_readme_control_loop_runs(tmp_path, monkeypatch):
    """The README's control-loop sketch, with a 4-output model, a JSON
    configuration and a stand-in for the robot."""
    import json

    import tme

    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)
    block = next(b for b in blocks if "tme.control" in b)
    monkeypatch.chdir(tmp_path)
    rng = np.random.default_rng(1)
    X = rng.normal(size=(200, 8, 40))
    Y = rng.uniform(0, 1, size=(200, 4))
    tme.TensorRidge(rank=1, random_state=0).fit(X, Y).save("model.tme")
    channel = {"threshold": 0.2, "gain": 0.5}
    config = {
        "rate_hz": 1000.0,
        "filter": {"cutoff_hz": 1.0},
        "arm": {
            "forward": {"output": 0, **channel},
            "backward": {"output": 1, **channel},
            "max_velocity": 0.25,
        },
        "hand": {
            "close": {"output": 2, **channel},
            "open": {"output": 3, **channel},
            "max_rate": 1.0,
        },
        "holding": {"enabled": True},
    }
    (tmp_path / "control.json").write_text(json.dumps(config))

    sent = []

    class Robot:
        def send(self, velocity, posture):
            sent.append((velocity, posture))

    scope = {"frame": X[0], "robot": Robot()}
    exec(compile(block, "README.md", "exec"), scope)
    assert scope["command"].valid
    assert len(sent) == 1 and all(np.isfinite(sent[0]))
    assert abs(sent[0][0]) <= 0.25 and 0.0 <= sent[0][1] <= 1.0
