"""The files in examples/ work as the README and docs/control.md say they do."""

import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import tme
from tme.control import ControlConfig, Controller
from tme.datasets.tmg import MOVEMENTS, preprocess, simulate_participant

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"
CONFIG = EXAMPLES / "control.json"


@pytest.fixture(scope="module")
def recording():
    """One simulated participant of the demo's bracelet, at the file's loop rate."""
    rate = json.loads(CONFIG.read_text())["rate_hz"]
    return simulate_participant(0, rate_hz=rate, random_state=0)


@pytest.fixture(scope="module")
def model_bytes(recording):
    """A small 6-output TME of the demo's movements, fitted on low-passed but
    uncentred frames: the model file keeps the input mean, so the controller takes
    the raw frames."""
    X = preprocess(recording, cutoff_hz=1.0, center=False)
    train = np.flatnonzero(recording.phase != "transition")[::4]
    est = tme.TensorMixtureOfExperts(
        n_experts=len(MOVEMENTS), gate_rank=1, expert_rank=1, tol=1e-4, random_state=0
    )
    est.fit(X[train], recording.stimulus[train], init_labels=recording.movement[train])
    assert est.converged_
    return est.to_bytes()


def test_control_json_loads_and_lists_every_key():
    config = ControlConfig.load(CONFIG)
    assert config == ControlConfig.from_json(CONFIG.read_text())
    # the file writes out every key, defaults included, so it documents them all
    assert json.loads(CONFIG.read_text()) == config.to_dict()
    outputs = [
        config.to_dict()[part][channel]["output"]
        for part, channel in [
            ("arm", "forward"),
            ("arm", "backward"),
            ("hand", "close"),
            ("hand", "open"),
        ]
    ]
    assert len(set(outputs)) == 4
    assert max(outputs) < len(MOVEMENTS)


def test_control_json_drives_a_6_output_model(recording, model_bytes):
    config = ControlConfig.load(CONFIG)
    limits = config.to_dict()
    ctrl = Controller(model_bytes, config)
    assert ctrl.n_outputs == len(MOVEMENTS)
    assert ctrl.input_shape == (8, 40)

    commands = [ctrl.step(frame, contact=False) for frame in recording.frames]
    assert ctrl.stats == {
        "steps": len(recording.frames),
        "invalid_inputs": 0,
        "failed_predictions": 0,
        "novel_inputs": 0,
        "shift_warnings": 0,
    }
    for cmd in commands:
        assert cmd.valid
        assert np.isfinite([cmd.arm_velocity, cmd.hand_rate, cmd.hand_posture]).all()
        assert abs(cmd.arm_velocity) <= limits["arm"]["max_velocity"]
        assert 0.0 <= cmd.hand_posture <= 1.0
        assert cmd.hold == "free"  # no contact reported
    assert ctrl.activations.shape == (len(MOVEMENTS),)

    # at the end of each full activation, the movement's channel is in command
    active = recording.phase == "activation"
    ends = np.flatnonzero(active[:-1] & ~active[1:])
    assert len(ends) == 3 * len(MOVEMENTS)
    for end in ends:
        movement = MOVEMENTS[recording.movement[end]]
        cmd = commands[end]
        if movement == "wrist_flexion":
            assert cmd.arm_velocity > 0.1
        elif movement == "wrist_extension":
            assert cmd.arm_velocity < -0.1
        else:
            assert abs(cmd.arm_velocity) < 0.05
        if movement == "index_flexion":
            assert cmd.hand_posture == 1.0  # closed
        elif movement == "wrist_supination":
            assert cmd.hand_posture == 0.0  # open


def test_control_json_holds_a_grasp(recording, model_bytes):
    ctrl = Controller(model_bytes, ControlConfig.load(CONFIG))
    closing = recording.movement == MOVEMENTS.index("index_flexion")
    first = np.flatnonzero(closing & (recording.phase == "activation"))[0]
    for frame in recording.frames[: first + 1]:
        cmd = ctrl.step(frame, contact=False)
    assert cmd.hand_posture == 1.0
    cmd = ctrl.step(recording.frames[first + 1], contact=True)
    assert cmd.valid and cmd.hold == "holding"


def test_readme_control_sketch_runs_with_the_example_config(
    tmp_path, monkeypatch, recording, model_bytes
):
    """The README's control sketch, with examples/control.json as its control.json
    and the 6-output model as its model.tme."""
    readme = (ROOT / "README.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", readme, flags=re.S)
    block = next(b for b in blocks if "tme.control" in b)
    assert 'ControlConfig.load("control.json")' in block
    monkeypatch.chdir(tmp_path)
    shutil.copy(CONFIG, tmp_path / "control.json")
    (tmp_path / "model.tme").write_bytes(model_bytes)

    sent = []

    class Robot:
        def send(self, velocity, posture):
            sent.append((velocity, posture))

    scope = {"frame": recording.frames[0], "robot": Robot()}
    exec(compile(block, "README.md", "exec"), scope)
    assert scope["command"].valid
    assert sent == [(scope["command"].arm_velocity, scope["command"].hand_posture)]


def test_quickstart_runs(tmp_path):
    result = subprocess.run(
        [sys.executable, str(EXAMPLES / "quickstart.py")],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 0, result.stderr
    assert "reloaded predictions identical: True" in result.stdout
