"""tme.control (the Rust control loop through tme._core): the filter against scipy,
the controller against an independent NumPy reference of the mapping, parity of the
composed classes, bad input, configuration errors."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from functools import cache

import numpy as np
import pytest
import tme
from _control_configs import base_config
from _tolerance import (
    U,
    abs_dense,
    assert_within,
    butter1_cond,
    forward_bounds,
    gamma,
    lowpass_bound,
)
from scipy import signal
from tme.control import (
    Command,
    CommandMapper,
    ControlConfig,
    Controller,
    LowPassFilter,
)
from tme.exceptions import ConfigError, InputError, ModelFileNotFoundError, TmeError

SHAPE = (2, 3)
P = 6


@cache
def identity_estimator():
    """A TensorRidge whose 4 outputs reproduce the first 4 inputs (to ~1e-9), so
    that a stream of frames drives every channel through its threshold."""
    rng = np.random.default_rng(3)
    X = rng.uniform(-0.5, 1.5, size=(300, *SHAPE))
    Y = X.reshape(len(X), -1)[:, :4]
    return tme.TensorRidge(rank=2, alpha=1e-10, random_state=0).fit(X, Y)


@cache
def model_bytes() -> bytes:
    return identity_estimator().to_bytes()


def stream(n: int, seed: int = 0) -> np.ndarray:
    """Slow sinusoids in about [-0.3, 1.3] on every channel, plus noise: every
    channel crosses its threshold many times within n steps at 100 Hz."""
    rng = np.random.default_rng(seed)
    t = np.arange(n)[:, None] / 100.0
    freq = rng.uniform(0.3, 1.5, size=P)
    phase = rng.uniform(0, 2 * np.pi, size=P)
    frames = 0.5 + 0.8 * np.sin(2 * np.pi * freq * t + phase)
    return frames + 0.05 * rng.normal(size=frames.shape)


# --------------------------------------------------------------- NumPy reference


class ReferenceMapper:
    """The mapping of the spec, written from its text with NumPy scalars only."""

    def __init__(self, cfg: dict):
        self.cfg = cfg
        self.posture = cfg["hand"]["initial_posture"]
        self.hold = "free"

    def drive(self, channel: dict, a: np.ndarray) -> float:
        return channel["gain"] * max(a[channel["output"]] - channel["threshold"], 0.0)

    def step(self, a: np.ndarray, contact: bool):
        arm, hand, holding = self.cfg["arm"], self.cfg["hand"], self.cfg["holding"]
        v = np.clip(
            self.drive(arm["forward"], a) - self.drive(arm["backward"], a),
            -arm["max_velocity"],
            arm["max_velocity"],
        )
        rate = np.clip(
            self.drive(hand["close"], a) - self.drive(hand["open"], a),
            -hand["max_rate"],
            hand["max_rate"],
        )
        if holding["enabled"]:
            if self.hold == "free" and contact:
                self.hold = "holding"
            if self.hold == "holding":
                if a[hand["open"]["output"]] > holding["release_threshold"]:
                    self.hold = "releasing"
                elif rate < 0:
                    rate = 0.0
            elif self.hold == "releasing" and not contact:
                self.hold = "free"
        dt = 1.0 / self.cfg["rate_hz"]
        self.posture = float(
            np.clip(self.posture + rate * dt, hand["posture_min"], hand["posture_max"])
        )
        return float(v), float(rate), self.posture, self.hold

    def held(self):
        return 0.0, 0.0, self.posture, self.hold


def reference_filter(cfg: dict, frames: np.ndarray) -> np.ndarray:
    """scipy's lfilter from the steady state of the first frame, then the scale."""
    if cfg["filter"] is None:
        out = frames.copy()
    else:
        b, a = signal.butter(1, cfg["filter"]["cutoff_hz"], fs=cfg["rate_hz"])
        zi = signal.lfilter_zi(b, a)[:, None] * frames[0]
        out, _ = signal.lfilter(b, a, frames, axis=0, zi=zi)
    return cfg["input_scale"] * out


def contact_rule(posture: float) -> bool:
    """The simulated object: the fingertips touch it when the hand is half closed."""
    return posture > 0.4


# ------------------------------------------------------------------------- filter


@pytest.mark.parametrize(
    ("cutoff_hz", "rate_hz", "n_channels"),
    [(1.0, 100.0, 1), (1.0, 1000.0, 320), (10.0, 100.0, 3), (40.0, 100.0, 5)],
)
def test_filter_matches_scipy_lfilter(cutoff_hz, rate_hz, n_channels):
    rng = np.random.default_rng(int(cutoff_hz * rate_hz) + n_channels)
    X = np.cumsum(rng.normal(size=(400, n_channels)), axis=0) + 100.0
    b, a = signal.butter(1, cutoff_hz, fs=rate_hz)
    filt = LowPassFilter(n_channels, cutoff_hz, rate_hz)
    # scipy (buttap, bilinear_zpk, zpk2tf) and the core (K / (1 + K), 2 b0 - 1) each
    # round fewer than 32 times from pi * cutoff / rate, amplified by butter1_cond
    cond_b, cond_a = butter1_cond(cutoff_hz, rate_hz)
    np.testing.assert_allclose(filt.b, b, rtol=2 * gamma(32) * cond_b)
    np.testing.assert_allclose(filt.a, a, rtol=2 * gamma(32) * cond_a)
    db, da = np.abs(filt.b - b).max(), np.abs(filt.a - a).max()
    zi = signal.lfilter_zi(b, a)[:, None] * X[0]
    expected, _ = signal.lfilter(b, a, X, axis=0, zi=zi)
    got = np.stack([filt.step(x) for x in X])
    tol = lowpass_bound(b[0], a[1], X, expected, db, da)
    np.testing.assert_allclose(got, expected, rtol=0, atol=tol)
    # the same after a reset, from a new first frame
    filt.reset()
    zi = signal.lfilter_zi(b, a)[:, None] * X[200]
    expected, _ = signal.lfilter(b, a, X[200:], axis=0, zi=zi)
    got = np.stack([filt.step(x) for x in X[200:]])
    tol = lowpass_bound(b[0], a[1], X[200:], expected, db, da)
    np.testing.assert_allclose(got, expected, rtol=0, atol=tol)


def test_filter_keeps_the_shape_and_passes_a_constant():
    filt = LowPassFilter(6, 2.0, 100.0)
    x = np.arange(6.0).reshape(SHAPE) - 2.5
    for _ in range(1000):
        y = filt.step(x)
    assert y.shape == SHAPE
    np.testing.assert_array_equal(y, x)  # exactly
    assert filt.n_channels == 6
    assert (filt.cutoff_hz, filt.rate_hz) == (2.0, 100.0)
    assert repr(filt) == "LowPassFilter(n_channels=6, cutoff_hz=2.0, rate_hz=100.0)"


def test_filter_refuses_bad_frames_and_keeps_its_state():
    filt, fresh = LowPassFilter(3, 1.0, 100.0), LowPassFilter(3, 1.0, 100.0)
    frames = np.cumsum(np.ones((5, 3)), axis=0)
    for x in frames[:3]:
        filt.step(x)
        fresh.step(x)
    with pytest.raises(InputError, match=r"found NaN at x\[1\]"):
        filt.step(np.array([1.0, np.nan, 2.0]))
    with pytest.raises(InputError, match="expected length 3, found length 2"):
        filt.step(np.array([1.0, 2.0]))
    with pytest.raises(TypeError, match="array-like of real numbers"):
        filt.step("abc")
    np.testing.assert_array_equal(filt.step(frames[3]), fresh.step(frames[3]))


@pytest.mark.parametrize(
    ("args", "key", "found"),
    [
        ((0, 1.0, 100.0), "n_channels", "found 0"),
        ((3, 50.0, 100.0), "cutoff_hz", "found 50"),
        ((3, -1.0, 100.0), "cutoff_hz", "found -1"),
        ((3, 1.0, 0.0), "rate_hz", "found 0"),
        ((3, 1.0, float("inf")), "rate_hz", "found inf"),
    ],
)
def test_filter_arguments_are_checked(args, key, found):
    with pytest.raises(ConfigError) as info:
        LowPassFilter(*args)
    message = str(info.value)
    assert f"`{key}`: expected" in message
    assert found in message


# ------------------------------------------------------- controller vs reference


@pytest.mark.parametrize(
    "cfg",
    [
        base_config(),
        base_config(holding={"enabled": False, "release_threshold": 0.3}),
        base_config(filter=None, input_scale=0.9),
        base_config(filter={"cutoff_hz": 20.0}, rate_hz=250.0),
    ],
    ids=["holding", "no-holding", "no-filter", "fast"],
)
def test_controller_matches_the_reference_on_a_stream(cfg):
    n = 3000
    frames = stream(n)
    bad = {50: "nan", 51: "inf", 400: "short", 1500: "long", 2222: "-inf"}
    ctrl = Controller(model_bytes(), cfg)
    predictor = tme.Predictor.from_bytes(model_bytes())
    # The reference sees the valid frames only: a bad frame must not move the filter.
    valid_rows = [i for i in range(n) if i not in bad]
    filtered = reference_filter(cfg, frames[valid_rows])
    activations = predictor.predict(filtered)
    # The core (its filter, one GEMV a frame) against lfilter and the batch GEMM:
    # activations within forward_bounds of the filtered frames plus |W| times the
    # filters' difference (lowpass_bound, scaled). drive() is 1-Lipschitz, so the
    # velocity and rate are off by their gains times that (plus 8 roundings of
    # numbers <= their limits); the posture adds each step's rate error / rate_hz
    # and a rounding of a number in [0, 1].
    act_tol = forward_bounds(model_bytes(), filtered)["prediction"]
    if cfg["filter"] is not None:
        cutoff, rate = cfg["filter"]["cutoff_hz"], cfg["rate_hz"]
        b, a = signal.butter(1, cutoff, fs=rate)
        core = LowPassFilter(P, cutoff, rate)
        drift = lowpass_bound(
            b[0],
            a[1],
            frames[valid_rows],
            filtered / cfg["input_scale"],
            abs(core.b - b).max(),
            abs(core.a - a).max(),
        )
        weights = abs_dense(tme.read_model(model_bytes()).factors("expert.0"))
        act_tol = act_tol + abs(cfg["input_scale"]) * drift * weights.sum(axis=1)
    worst = float(act_tol.max())
    arm, hand = cfg["arm"], cfg["hand"]
    arm_gain = arm["forward"]["gain"] + arm["backward"]["gain"]
    hand_gain = hand["close"]["gain"] + hand["open"]["gain"]
    limits = arm["max_velocity"] + hand["max_rate"] + 1.0
    per_step = hand_gain * worst / cfg["rate_hz"] + 2 * U
    ref = ReferenceMapper(cfg)
    contact = False
    holds = set()
    j = 0
    for i in range(n):
        frame = frames[i].copy()
        kind = bad.get(i)
        if kind == "nan":
            frame[2] = np.nan
        elif kind == "inf":
            frame[0] = np.inf
        elif kind == "-inf":
            frame[5] = -np.inf
        elif kind == "short":
            frame = frame[:5]
        elif kind == "long":
            frame = np.append(frame, 0.0)
        cmd = ctrl.step(frame, contact)
        if kind is None:
            want = ref.step(activations[j], contact)
            assert_within(ctrl.activations, activations[j], act_tol[j], f"{i}")
            j += 1
            assert cmd.valid
        else:
            want = ref.held()
            assert not cmd.valid
        got = (cmd.arm_velocity, cmd.hand_rate, cmd.hand_posture)
        tol = (arm_gain + hand_gain) * worst + gamma(8) * limits + (i + 1) * per_step
        np.testing.assert_allclose(got, want[:3], rtol=0, atol=tol, err_msg=f"{i}")
        assert cmd.hold == want[3], i
        holds.add(cmd.hold)
        contact = contact_rule(cmd.hand_posture)
    assert ctrl.stats == {
        "steps": n,
        "invalid_inputs": len(bad),
        "failed_predictions": 0,
        "novel_inputs": 0,
        "shift_warnings": 0,
    }
    # the stream exercised what it was meant to
    if cfg["holding"]["enabled"]:
        assert holds == {"free", "holding", "releasing"}
    else:
        assert holds == {"free"}


def test_controller_equals_its_parts():
    """Controller.step is LowPassFilter -> scale -> Predictor -> CommandMapper,
    to the last bit."""
    cfg = base_config(input_scale=2.0)
    ctrl = Controller(model_bytes(), cfg)
    predictor = tme.Predictor.from_bytes(model_bytes())
    filt = LowPassFilter(P, cfg["filter"]["cutoff_hz"], cfg["rate_hz"])
    mapper = CommandMapper(ControlConfig.from_dict(cfg))
    contact = False
    for frame in stream(1500, seed=4) / 2.0:
        x = cfg["input_scale"] * filt.step(frame)
        expected = mapper.step(predictor.predict_one(x), contact)
        got = ctrl.step(frame, contact)
        assert got == expected
        assert isinstance(got, Command)
        np.testing.assert_array_equal(ctrl.activations, predictor.predict_one(x))
        contact = contact_rule(got.hand_posture)
    assert ctrl.state == mapper.state
    assert ctrl.hand_posture == mapper.hand_posture


def test_controller_from_bytes_path_and_predictor_agree(tmp_path):
    est = identity_estimator()
    path = tmp_path / "model.tme"
    est.save(path)
    cfg = ControlConfig.from_dict(base_config())
    controllers = [
        Controller(est.to_bytes(), cfg),
        Controller(path, cfg),
        Controller(str(path), cfg),
        Controller(est.to_predictor(), cfg),
        Controller(est.to_bytes(), base_config()),  # a dict works too
    ]
    frames = stream(300, seed=9)
    for frame in frames:
        commands = [c.step(frame, False) for c in controllers]
        assert all(c == commands[0] for c in commands)
    c = controllers[0]
    assert (c.n_inputs, c.n_outputs, c.input_shape) == (P, 4, SHAPE)
    assert c.config == cfg
    assert repr(c) == (
        "Controller(kind='trr', input_shape=(2, 3), n_outputs=4, rate_hz=100.0)"
    )


def test_controller_from_a_fitted_mixture():
    rng = np.random.default_rng(5)
    X = rng.normal(size=(200, *SHAPE))
    labels = (X[:, 0, 0] > 0).astype(int)
    Y = np.where(labels[:, None] == 1, 1.0, 0.0) * np.array([1.0, 0.0, 1.0, 0.0])
    est = tme.TensorMixtureOfExperts(n_experts=2, random_state=0)
    est.fit(X, Y + 0.01 * rng.normal(size=Y.shape), init_labels=labels)
    ctrl = Controller(est.to_bytes(), base_config(filter=None))
    predictor = est.to_predictor()
    for x in X[:50]:
        cmd = ctrl.step(x)
        assert cmd.valid
        np.testing.assert_array_equal(ctrl.activations, predictor.predict(x))
    assert ctrl.stats["steps"] == 50


# ------------------------------------------------------------------ bad input


@pytest.mark.parametrize(
    "make_bad",
    [
        lambda x: np.where(np.arange(P) == 3, np.nan, x),
        lambda x: np.where(np.arange(P) == 0, np.inf, x),
        lambda x: np.where(np.arange(P) == 5, -np.inf, x),
        lambda x: x[:5],
        lambda x: np.append(x, 1.0),
        lambda x: np.zeros(0),
        lambda x: np.zeros((3, 3)),
        lambda x: [1.0, 2.0],
    ],
    ids=["nan", "inf", "-inf", "short", "long", "empty", "2d-wrong-size", "list"],
)
def test_bad_frames_give_the_safe_command_and_are_counted(make_bad):
    frames = stream(200, seed=2)
    ctrl, fresh = Controller(model_bytes(), base_config()), None
    fresh = Controller(model_bytes(), base_config())
    contact = False
    for frame in frames[:150]:
        cmd = ctrl.step(frame, contact)
        assert fresh.step(frame, contact) == cmd
        contact = contact_rule(cmd.hand_posture)
    before = ctrl.step(frames[150], contact)
    fresh.step(frames[150], contact)
    activations = ctrl.activations
    for _ in range(3):
        cmd = ctrl.step(make_bad(frames[151]), contact=True)
        assert not cmd.valid
        assert (cmd.arm_velocity, cmd.hand_rate) == (0.0, 0.0)
        assert cmd.hand_posture == before.hand_posture
        assert cmd.hold == before.hold
        np.testing.assert_array_equal(ctrl.activations, activations)
    assert ctrl.stats == {
        "steps": 154,
        "invalid_inputs": 3,
        "failed_predictions": 0,
        "novel_inputs": 0,
        "shift_warnings": 0,
    }
    # the filter did not see the bad frames: the next valid frames match a
    # controller that never got them
    for frame in frames[151:]:
        cmd = ctrl.step(frame, contact)
        assert cmd.valid
        assert cmd == fresh.step(frame, contact)
        contact = contact_rule(cmd.hand_posture)


def test_a_failed_prediction_gives_the_safe_command_and_is_counted():
    # no filter and a large scale: a finite frame whose model input overflows
    ctrl = Controller(model_bytes(), base_config(filter=None, input_scale=1e10))
    good = np.full(P, 0.5e-10)
    first = ctrl.step(good)  # 0.5 on every output
    assert first.valid
    cmd = ctrl.step(np.full(P, 1e300))
    assert not cmd.valid
    assert (cmd.arm_velocity, cmd.hand_rate, cmd.hand_posture, cmd.hold) == (
        0.0,
        0.0,
        first.hand_posture,
        first.hold,
    )
    assert ctrl.stats == {
        "steps": 2,
        "invalid_inputs": 0,
        "failed_predictions": 1,
        "novel_inputs": 0,
        "shift_warnings": 0,
    }
    assert ctrl.step(good).valid
    assert ctrl.stats["failed_predictions"] == 1


@pytest.mark.parametrize(
    "bad",
    ["abc", None, [1.0, "a"], np.zeros(P, dtype=complex), np.zeros(P, dtype=bool)],
    ids=["str", "none", "mixed-list", "complex", "bool"],
)
def test_wrong_types_raise_type_error(bad):
    ctrl = Controller(model_bytes(), base_config())
    with pytest.raises(TypeError, match="`frame`: expected an array-like of real"):
        ctrl.step(bad)
    mapper = CommandMapper(base_config())
    with pytest.raises(TypeError, match="`activations`: expected an array-like"):
        mapper.step(bad)
    assert ctrl.stats["steps"] == 0


def test_frames_of_other_dtypes_and_layouts_are_converted():
    ctrl, ref = (Controller(model_bytes(), base_config()) for _ in range(2))
    frames = stream(20, seed=1)
    for i, frame in enumerate(frames):
        forms = [
            frame.astype(np.float32).astype(np.float64),
            frame.reshape(SHAPE),
            np.asfortranarray(frame.reshape(SHAPE)),
        ]
        want = ref.step(forms[i % 3])
        variants = {
            0: frame.astype(np.float32),
            1: frame.reshape(SHAPE).tolist(),
            2: np.asfortranarray(frame.reshape(SHAPE)),
        }
        assert ctrl.step(variants[i % 3]) == want
    assert ctrl.step((np.arange(P) % 2).astype(np.int64)).valid


def test_mapper_bad_activations_are_not_raised():
    mapper = CommandMapper(base_config())
    assert mapper.required_activations == 4
    cmd = mapper.step(np.array([1.0, 0.0, 1.0, 0.0]))
    assert cmd.valid and cmd.hand_posture > 0
    for bad in ([1.0, 0.0, 1.0], [np.nan, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0, np.inf]):
        held = mapper.step(np.array(bad), contact=True)
        assert not held.valid
        assert (held.arm_velocity, held.hand_rate) == (0.0, 0.0)
        assert held.hand_posture == cmd.hand_posture
        assert held.hold == "free" == mapper.state
    mapper.reset()
    assert mapper.hand_posture == 0.0


def run_until(ctrl: Controller, frames: np.ndarray, state: str) -> list[Command]:
    """Steps with the simulated contact until the hold state is `state`."""
    commands = []
    contact = False
    for frame in frames:
        cmd = ctrl.step(frame, contact)
        commands.append(cmd)
        if cmd.hold == state:
            return commands
        contact = contact_rule(cmd.hand_posture)
    raise AssertionError(f"the stream never reached {state!r}")


@pytest.mark.parametrize("state", ["holding", "releasing"])
def test_reset_starts_over(state):
    cfg = base_config()
    cfg["hand"]["initial_posture"] = 0.1
    ctrl = Controller(model_bytes(), cfg)
    frames = stream(3000, seed=6)
    first = run_until(ctrl, frames, state)
    assert ctrl.state == state
    assert ctrl.hand_posture != 0.1
    ctrl.step(np.full(P, np.nan))
    ctrl.reset()
    assert ctrl.stats == {
        "steps": 0,
        "invalid_inputs": 0,
        "failed_predictions": 0,
        "novel_inputs": 0,
        "shift_warnings": 0,
    }
    np.testing.assert_array_equal(ctrl.activations, np.zeros(4))
    assert (ctrl.state, ctrl.hand_posture) == ("free", 0.1)
    again = run_until(ctrl, frames, state)
    assert again == first


# ---------------------------------------------------------------- configuration


def test_config_round_trips():
    cfg = ControlConfig.from_dict(base_config())
    assert ControlConfig.from_json(cfg.to_json()) == cfg
    assert ControlConfig.from_dict(cfg.to_dict()) == cfg
    assert cfg.to_dict() == base_config()
    assert list(cfg.to_dict()) == list(base_config())  # document order
    assert cfg.rate_hz == 100.0
    assert repr(cfg) == "ControlConfig(rate_hz=100.0, filter=5.0 Hz, holding=on)"
    assert cfg != ControlConfig.from_dict(base_config(rate_hz=200.0))
    assert cfg != "not a config"


def test_config_defaults():
    d = base_config()
    del d["filter"], d["input_scale"], d["holding"]
    for key in ("posture_min", "posture_max", "initial_posture"):
        del d["hand"][key]
    full = ControlConfig.from_dict(d).to_dict()
    assert full["filter"] is None
    assert full["input_scale"] == 1.0
    assert full["holding"] == {"enabled": False, "release_threshold": 0.2}
    assert (full["hand"]["posture_min"], full["hand"]["posture_max"]) == (0.0, 1.0)
    d["holding"] = {}
    assert ControlConfig.from_dict(d).to_dict()["holding"]["enabled"] is True
    d["hand"]["posture_min"] = 0.25
    assert ControlConfig.from_dict(d).to_dict()["hand"]["initial_posture"] == 0.25


def test_config_file(tmp_path):
    path = tmp_path / "control.json"
    path.write_text(json.dumps(base_config()))
    assert ControlConfig.load(path) == ControlConfig.from_dict(base_config())
    assert ControlConfig.load(str(path)) == ControlConfig.load(path)
    with pytest.raises(FileNotFoundError) as info:
        ControlConfig.load(tmp_path / "missing.json")
    assert not isinstance(info.value, ModelFileNotFoundError)
    assert info.value.filename == str(tmp_path / "missing.json")
    assert "control configuration" in str(info.value)
    path.write_text('{"rate_hz": 100,,}')
    with pytest.raises(ConfigError, match=r"invalid JSON .*line 1 column 17"):
        ControlConfig.load(path)
    path.write_bytes(b'{"rate_hz": "\xff"}')
    with pytest.raises(ConfigError, match="UTF-8"):
        ControlConfig.load(path)


def _set(d: dict, path: str, value) -> None:
    """Set the key at the dotted ``path`` of ``d`` (KeyError: delete it)."""
    *parents, last = path.split(".")
    for p in parents:
        d = d[p]
    if value is KeyError:
        del d[last]
    else:
        d[last] = value


#: (key, value set there or KeyError to delete it, part of the expected, the found)
CONFIG_ERRORS = [
    # missing key
    ("rate_hz", KeyError, "a number", "no value (missing key)"),
    ("arm.forward", KeyError, "an object", "missing key"),
    ("hand.open.gain", KeyError, "a number", "missing key"),
    # unknown key
    ("speed", 1.0, "one of the keys `rate_hz`", "an unknown key"),
    ("arm.forward.offset", 0.1, "`output`", "unknown"),
    # wrong type
    ("rate_hz", "fast", "a number", 'the string "fast"'),
    ("arm", [1, 2], "an object", "an array"),
    ("holding.enabled", 1, "true or false", "found 1"),
    ("hand.close.output", 1.5, "non-negative int", "1.5"),
    ("hand.close.output", -1, "non-negative int", "-1"),
    # non-finite (no JSON form)
    ("arm.forward.gain", float("nan"), "finite", "NaN"),
    ("hand.max_rate", float("inf"), "finite", "inf"),
    # out of range
    ("rate_hz", 0.0, "a number in [0.001, 1000000]", "found 0"),
    ("rate_hz", 1e-310, "[0.001, 1000000] (Hz)", "found 1e-310"),
    ("rate_hz", 2e6, "[0.001, 1000000]", "found 2000000"),
    ("input_scale", -2.0, "> 0", "found -2"),
    ("filter.cutoff_hz", 50.0, "(0, 50)", "found 50"),
    ("filter.cutoff_hz", 0.0, "Nyquist", "found 0"),
    ("arm.backward.gain", -0.5, "[0, 1000000]", "found -0.5"),
    ("arm.max_velocity", 0.0, "(0, 1000000]", "found 0"),
    ("hand.posture_max", 0.0, "> hand.posture_min", "0"),
    ("hand.initial_posture", 2.0, "[0, 1]", "found 2"),
    # beyond the magnitude bound
    ("arm.forward.gain", 1e30, "[0, 1000000]", "1e30"),
    ("hand.close.threshold", -1e300, "[-1000000", "-1e300"),
    ("hand.max_rate", 1e7, "(0, 1000000]", "found 10000000"),
    ("hand.posture_min", -1e9, "[-1000000", "-1000000000"),
    # an int beyond 64 bits is a float, then checked against the range
    ("hand.open.gain", 10**30, "[0, 1000000]", "found 1e30"),
    ("arm.forward.threshold", -(10**25), "[-1", "-1e25"),
    # release below the open threshold
    (
        "holding.release_threshold",
        0.1,
        "[hand.open.threshold, 1000000] = [0.2, 1000000]",
        "found 0.1",
    ),
    # two channels on one output
    ("hand.open.output", 0, "`arm.forward`", "found 0"),
]


@pytest.mark.parametrize(("key", "value", "expected", "found"), CONFIG_ERRORS)
def test_config_errors_name_key_expected_and_found(key, value, expected, found):
    d = base_config()
    _set(d, key, value)
    with pytest.raises(ConfigError) as info:
        ControlConfig.from_dict(d)
    err = info.value
    assert isinstance(err, ValueError) and isinstance(err, TmeError)
    message = str(err)
    assert message.startswith(f"control configuration `{key}`: expected "), message
    assert expected in message
    assert found.removeprefix("found ") in message.split(", found ", 1)[1], message
    if not any(isinstance(v, float) and not np.isfinite(v) for v in _leaves(d)):
        # the same error from the JSON text
        with pytest.raises(ConfigError) as info:
            ControlConfig.from_json(json.dumps(d))
        assert str(info.value) == message


def _leaves(d):
    for v in d.values():
        if isinstance(v, dict):
            yield from _leaves(v)
        else:
            yield v


def test_config_document_errors():
    with pytest.raises(ConfigError, match=r"^control configuration: expected a JSON"):
        ControlConfig.from_json("{")
    with pytest.raises(ConfigError, match=r"expected a JSON object .* found an array"):
        ControlConfig.from_json("[]")
    with pytest.raises(TypeError, match="expected a dict"):
        ControlConfig.from_dict([("rate_hz", 100.0)])  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match=r"`arm`: expected string keys, found the"):
        d = base_config()
        d["arm"] = {1: 2}
        ControlConfig.from_dict(d)
    with pytest.raises(ConfigError, match="`rate_hz`: expected a JSON value"):
        ControlConfig.from_dict({"rate_hz": object()})
    loop: dict = base_config()
    loop["arm"]["forward"] = loop
    with pytest.raises(ConfigError, match="levels of nesting"):
        ControlConfig.from_dict(loop)
    with pytest.raises(TypeError, match="ControlConfig or a dict"):
        Controller(model_bytes(), "rate_hz: 100")  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="`model`: expected a path"):
        Controller(1234, base_config())  # type: ignore[arg-type]


def test_numpy_scalars_in_a_dict():
    d = base_config(rate_hz=np.float64(100.0))
    d["arm"]["forward"]["output"] = np.int64(0)
    d["hand"]["max_rate"] = np.float32(1.0)
    d["holding"]["enabled"] = np.bool_(True)
    assert ControlConfig.from_dict(d) == ControlConfig.from_dict(base_config())
    d["holding"]["enabled"] = np.False_
    assert ControlConfig.from_dict(d).to_dict()["holding"]["enabled"] is False


def test_python_turns_a_dict_into_json_for_the_core():
    # tme.control owns the dict -> JSON step; the compiled classes take only their own
    # configuration, and tme.control's Controller and CommandMapper extend them.
    from tme import _core

    cfg = ControlConfig.from_dict(base_config())
    ctrl = Controller(model_bytes(), base_config())
    assert isinstance(ctrl, _core.Controller)
    assert isinstance(CommandMapper(base_config()), _core.CommandMapper)
    assert isinstance(ctrl.config, ControlConfig) and ctrl.config == cfg
    assert not hasattr(_core.ControlConfig, "from_dict")
    with pytest.raises(TypeError, match=r"tme\._core\.ControlConfig, found a dict"):
        _core.CommandMapper(base_config())  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="No constructor"):
        ControlConfig()
    # Every float reads back exactly through the JSON text.
    rng = np.random.default_rng(0)
    values = rng.uniform(-1e6, 1e6, 50).tolist() + (rng.random(50) / 3).tolist()
    for threshold in values:
        d = base_config()
        d["arm"]["forward"]["threshold"] = threshold
        got = ControlConfig.from_dict(d).to_dict()["arm"]["forward"]["threshold"]
        assert got == threshold, (got, threshold)


def test_only_numpy_booleans_are_taken_for_booleans():
    # NumPy's boolean is recognised as numpy.bool_ (its name is "bool_" in NumPy 1
    # and "bool" in NumPy 2), not by the name of its type: another type called
    # "bool" is not a boolean.
    fake = type("bool", (), {"__bool__": lambda self: True})()
    d = base_config()
    d["holding"]["enabled"] = fake
    with pytest.raises(ConfigError, match=r"`holding.enabled`: expected a JSON value"):
        ControlConfig.from_dict(d)


def test_integers_beyond_the_float_range():
    d = base_config()
    d["arm"]["forward"]["gain"] = 10**400
    with pytest.raises(ConfigError) as info:
        ControlConfig.from_dict(d)
    message = str(info.value)
    assert message.startswith(
        "control configuration `arm.forward.gain`: expected a finite number, found "
        "the integer 1000000000"
    ), message
    assert message.endswith("...")


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="needs a named pipe")
def test_reading_a_model_file_releases_the_gil(tmp_path):
    # A Python thread counts while the controller reads and folds a model file that
    # takes a while to load (4 MB, a 2^20 x 4 fold of rank 64). With the switch
    # interval at 100 s, that thread runs during the load only if the load releases
    # the GIL: held, it would count (about) nothing.
    from tme.io import model_bytes as file_bytes

    rng = np.random.default_rng(0)
    tensors = {"expert.0.bias": np.zeros(4)}
    for d in range(2):
        tensors[f"expert.0.factor.{d}"] = rng.normal(size=(4, 64, 1024)) / 64
    meta = {
        "format": "tme",
        "format_version": "1",
        "model": "trr",
        "input_shape": "[1024, 1024]",
        "n_experts": "1",
        "n_outputs": "4",
    }
    source = tmp_path / "model.tme"
    source.write_bytes(file_bytes(tensors, meta))
    script = f"""
import json, sys, threading, time
from tme.control import Controller

sys.setswitchinterval(100.0)
loading, stop, count = False, False, 0

def counter():
    global count
    while not stop:
        if loading:
            count += 1
        time.sleep(1e-4)  # gives the GIL back, so the main thread can return

thread = threading.Thread(target=counter)
thread.start()
loading = True
ctrl = Controller({str(source)!r}, json.loads({json.dumps(base_config())!r}))
loading = False
stop = True
thread.join()
print(ctrl.n_inputs, ctrl.n_outputs, count)
"""
    done = subprocess.run(
        [sys.executable, "-c", script],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    n_inputs, n_outputs, count = done.stdout.split()
    assert (n_inputs, n_outputs) == (str(1024 * 1024), "4")
    assert int(count) >= 10, done.stdout


def test_a_fifo_is_refused_as_a_model_file(tmp_path):
    # Opening a FIFO for reading blocks until a writer comes: refused by its type.
    fifo = tmp_path / "model.fifo"
    os.mkfifo(fifo)
    with pytest.raises(tme.PathError, match="a FIFO"):
        Controller(str(fifo), base_config())


def test_config_is_checked_against_the_model():
    d = base_config()
    d["hand"]["open"]["output"] = 4
    ControlConfig.from_dict(d)  # valid on its own
    with pytest.raises(ConfigError) as info:
        Controller(model_bytes(), d)
    assert str(info.value) == (
        "control configuration `hand.open.output`: expected an output index below "
        "the trr model's n_outputs = 4, found 4"
    )
    rng = np.random.default_rng(0)
    X = rng.normal(size=(60, *SHAPE))
    tlr = tme.TensorLogisticRegression().fit(X, (X[:, 0, 0] > 0).astype(int))
    with pytest.raises(ConfigError, match=r"a tlr classifier .* has no outputs"):
        Controller(tlr.to_bytes(), base_config())


def test_model_errors_keep_their_classes(tmp_path):
    with pytest.raises(ModelFileNotFoundError):
        Controller(tmp_path / "missing.tme", base_config())
    with pytest.raises(tme.ModelFormatError):
        Controller(b"not a model file", base_config())
