"""Recalibration after a sensor shift (tme.recalibration)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import tme
from tme.datasets.tmg import MOVEMENTS, Anatomy, TMGParameters
from tme.recalibration import (
    Recalibration,
    estimate_shift,
    map_frames,
    recalibrate,
    shift_matrix,
    shifted_model_bytes,
)


def test_integer_shift_is_a_roll_around_and_an_edge_hold_along():
    v = np.arange(6.0)
    np.testing.assert_array_equal(shift_matrix(6, 2.0, True) @ v, np.roll(v, -2))
    np.testing.assert_array_equal(shift_matrix(6, -1.0, True) @ v, np.roll(v, 1))
    np.testing.assert_array_equal(shift_matrix(6, 2.0, False) @ v, [2, 3, 4, 5, 5, 5])
    np.testing.assert_allclose(
        shift_matrix(6, 0.25, True) @ v, [0.25, 1.25, 2.25, 3.25, 4.25, 3.75]
    )
    # rows are interpolation weights: they sum to one
    np.testing.assert_allclose(shift_matrix(8, -1.7, False).sum(axis=1), 1.0)
    with pytest.raises(ValueError, match="finite"):
        shift_matrix(4, np.nan, True)


def test_map_frames_undoes_a_turn_of_the_ring():
    x = np.random.default_rng(0).normal(size=(5, 8, 40))
    moved = np.roll(x, 3, axis=2)
    np.testing.assert_allclose(map_frames(moved, 0.0, 3.0), x)
    with pytest.raises(ValueError, match="frames must have shape"):
        map_frames(np.zeros(5), 0.0, 0.0)


@pytest.fixture(scope="module")
def data():
    rng = np.random.default_rng(1)
    X = rng.normal(size=(400, 8, 40))
    w = np.zeros((2, 8, 40))
    w[0, 2:4, 5:9] = 1.0
    w[1, 5:7, 20:26] = 0.5
    Y = np.einsum("nij,kij->nk", X, w)
    Y[:, 1] += np.tanh(Y[:, 0])
    return X, Y


@pytest.fixture(scope="module")
def models(data):
    X, Y = data
    trr = tme.TensorRidge(rank=2, alpha=1e-2).fit(X, Y)
    labels = (Y[:, 0] > 0).astype(int)
    mix = tme.TensorMixtureOfExperts(
        2, gate_rank=1, expert_rank=2, init="labels", max_iter=5, random_state=0
    ).fit(X, Y, init_labels=labels)
    rr = tme.TensorRidge(alpha=1e-2).fit(X.reshape(len(X), -1), Y)
    return {"trr": trr, "tme": mix, "rr": rr}


@pytest.mark.parametrize("kind", ["trr", "tme"])
def test_adapted_model_reads_moved_frames_as_the_old_read_mapped_ones(
    models, data, kind
):
    # Exact for the map, whatever the move and the new centring.
    model = models[kind]
    X, _ = data
    found = Recalibration(0.4, -1.3, [0.1, -0.2], 0.0, 0.0, len(X))
    mean = X.mean(axis=0) + 3.0
    data_bytes = shifted_model_bytes(model, found, mean)
    adapted = tme.io.read_model(data_bytes)
    assert adapted.kind == kind
    est = tme.loading.from_model_file(adapted)
    expected = model.predict(map_frames(X, 0.4, -1.3)) + np.array([0.1, -0.2])
    np.testing.assert_allclose(est.predict(X), expected, rtol=1e-10, atol=1e-10)
    # the same through the Rust predictor, and the move recorded in the file
    np.testing.assert_allclose(
        tme.Predictor.from_bytes(data_bytes).predict(X),
        expected,
        rtol=1e-10,
        atol=1e-10,
    )
    assert json.loads(adapted.metadata["recalibration"])["around"] == -1.3
    np.testing.assert_array_equal(adapted.tensors["input.mean"].reshape(8, 40), mean)


def _linear_bracelet(shift=(0.0, 0.0)):
    """Noise-free frames of a linear bracelet (no saturation) for random
    activations, before and after a move of the sensor."""
    p = TMGParameters(saturation=0.0)
    anatomy = Anatomy.draw(0, random_state=0, parameters=p)
    act = np.random.default_rng(2).uniform(0, 1, (600, len(MOVEMENTS)))
    act[:100] = 0.0  # some rest
    return anatomy.shifted(shift).frames(act), act


@pytest.mark.parametrize("shift", [(0.0, 1.5), (-0.5, 2.25), (0.75, -3.0)])
def test_estimate_shift_finds_the_sensors_move(shift):
    frames, act = _linear_bracelet()
    scale = frames.std()
    model = tme.TensorRidge(rank=3, alpha=1e-6).fit(frames / scale, act)
    moved, _ = _linear_bracelet(shift)
    found = estimate_shift(model, moved / scale, act)
    # Around, the fine grid is 0.05 apart and linear interpolation of bumps 3
    # taxels wide adds a little: three grid steps. Along, the 8 rows hold patterns
    # 3 rows wide whose edges leave the sensor, so the move is weakly identified
    # (an over-estimate of about a third was seen): its sign and its size within
    # half. What matters, the error, falls to a fifth or less.
    assert abs(found.around - shift[1]) <= 0.15
    assert abs(found.along - shift[0]) <= max(0.15, 0.5 * abs(shift[0]))
    assert found.rmse_after < 0.2 * found.rmse_before


def test_offset_takes_up_a_constant_error_at_rest(models, data):
    X, Y = data
    rest = np.zeros(len(X), dtype=bool)
    rest[:50] = True
    shifted = Y.copy()
    shifted[:] += [0.3, -0.1]
    _, found = recalibrate(
        models["trr"],
        X,
        shifted,
        rest=rest,
        method="prediction",
        max_along=0.0,
        max_around=0.0,
    )
    assert (found.along, found.around) == (0.0, 0.0)
    residual = (shifted - models["trr"].predict(X))[rest].mean(axis=0)
    np.testing.assert_allclose(found.offset, residual)


def test_bad_inputs_are_refused(models, data):
    X, Y = data
    trr = models["trr"]
    with pytest.raises(ValueError, match=r"frames must have shape \(n, 8, 40\)"):
        estimate_shift(trr, X[:, :4], Y)
    with pytest.raises(ValueError, match=r"targets must have shape \(400, 2\)"):
        estimate_shift(trr, X, Y[:, :1])
    with pytest.raises(ValueError, match="rest must be 400 booleans"):
        estimate_shift(trr, X, Y, rest=np.ones(3, dtype=bool))
    bad = X.copy()
    bad[7, 1, 2] = np.nan
    with pytest.raises(tme.InputError, match=r"frames\[7, 1, 2\]"):
        estimate_shift(trr, bad, Y)
    with pytest.raises(ValueError, match="step and fine_step must be > 0"):
        estimate_shift(trr, X, Y, step=0.0)
    with pytest.raises(ValueError, match="max_around must be finite"):
        estimate_shift(trr, X, Y, max_around=-1.0)
    labels = (Y[:, 0] > 0).astype(int)
    tlr = tme.TensorLogisticRegression(rank=1).fit(X, labels)
    with pytest.raises(ValueError, match="adapts regressors"):
        estimate_shift(tlr, X, Y)
    cube = tme.TensorRidge().fit(
        np.zeros((10, 2, 3, 4)) + np.arange(10)[:, None, None, None], np.arange(10.0)
    )
    with pytest.raises(ValueError, match="two modes"):
        estimate_shift(cube, X, Y)
    with pytest.raises(ValueError, match="give frame_shape"):
        estimate_shift(models["rr"], X, Y)
    with pytest.raises(ValueError, match="does not hold the model's 320 inputs"):
        estimate_shift(models["rr"], X, Y, frame_shape=(8, 41))
    with pytest.raises(ValueError, match="differs from the model's input shape"):
        estimate_shift(trr, X, Y, frame_shape=(40, 8))
    wrong = Recalibration(0.0, 0.0, [0.0], 0.0, 0.0, 1)
    with pytest.raises(ValueError, match="2 values, one per output"):
        shifted_model_bytes(trr, wrong)
