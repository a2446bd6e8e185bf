"""Registration against a reference recording (tme.registration) and the model
file that keeps one (tme.recalibration.with_reference)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import tme
from tme.datasets.tmg import MOVEMENTS, Anatomy, TMGParameters
from tme.datasets.tmg.redonning import Donning, redon
from tme.recalibration import (
    model_reference,
    recalibrate,
    with_reference,
)
from tme.registration import Reference, map_frames, register


def _protocol() -> np.ndarray:
    """The cue of a short protocol: rest, then each movement held on its own."""
    k = len(MOVEMENTS)
    rest = np.zeros((20, k))
    held = np.repeat(np.eye(k), 15, axis=0)
    return np.vstack([rest, held, rest])


def _bracelet(donning: Donning | None = None):
    """Noise-free frames of a linear bracelet (no saturation), as a function of the
    activations, before or after a donning."""
    anatomy = Anatomy.draw(0, random_state=0, parameters=TMGParameters(saturation=0.0))
    return anatomy if donning is None else redon(anatomy, donning)


def test_the_patterns_of_a_linear_recording_are_recovered_exactly():
    cue = _protocol()
    anatomy = _bracelet()
    ref = Reference.from_recording(anatomy.frames(cue), cue)
    rest = anatomy.frames(np.zeros((1, len(MOVEMENTS))))[0]
    np.testing.assert_allclose(ref.rest, rest, rtol=1e-9)
    for j in range(len(MOVEMENTS)):
        one = anatomy.frames(np.eye(len(MOVEMENTS))[j : j + 1])[0]
        np.testing.assert_allclose(ref.patterns[j], one - rest, atol=1e-8 * rest.max())


def test_a_reference_needs_every_output_to_move_on_its_own():
    cue = _protocol()
    frames = _bracelet().frames(cue)
    still = cue.copy()
    still[:, 2] = 0.0
    with pytest.raises(ValueError, match=r"output\(s\) \[2\] are constant"):
        Reference.from_recording(frames, still)
    together = cue.copy()
    together[:, 1] = together[:, 0]
    with pytest.raises(ValueError, match="do not separate the outputs"):
        Reference.from_recording(frames, together)
    bad = frames.copy()
    bad[3, 1, 4] = np.inf
    with pytest.raises(tme.InputError, match=r"frames\[3, 1, 4\]"):
        Reference.from_recording(bad, cue)
    with pytest.raises(ValueError, match=r"targets must have shape \(130"):
        Reference.from_recording(frames, cue[:5])


@pytest.mark.parametrize(
    "donning",
    [
        Donning(0.0, 1.5, 0.0, 1.0),
        Donning(-0.5, 2.25, 0.0, 1.15),
        Donning(0.75, -3.0, 0.0, 0.9),
    ],
)
def test_registration_finds_the_move_the_gain_and_the_rest(donning):
    cue = _protocol()
    before = _bracelet().frames(cue)
    after = _bracelet(donning).frames(cue)
    found = register(Reference.from_recording(before, cue), after, cue)
    # The grid's fine step is 0.05; interpolating bumps about 3 taxels wide adds a
    # little. Along, the 8 rows hold bumps whose edges leave the sensor: half a
    # row at most.
    assert abs(found.around - donning.around) <= 0.15
    assert abs(found.along - donning.along) <= 0.5
    assert found.gain == pytest.approx(1 / donning.pressure, rel=0.1)
    assert found.mismatch < 0.1 * found.mismatch_unmoved
    # the mapped frames come close to the old ones, at rest exactly
    mapped = found.apply(after)
    err = np.sqrt(np.mean((mapped - before) ** 2))
    unmapped = np.sqrt(np.mean((after - before) ** 2))
    assert err < 0.25 * unmapped
    np.testing.assert_allclose(mapped[0], before[0], atol=1e-6 * before.max())


def test_registration_refuses_a_reference_of_another_shape():
    cue = _protocol()
    frames = _bracelet().frames(cue)
    ref = Reference.from_recording(frames, cue)
    with pytest.raises(ValueError, match="the reference 6 of"):
        register(ref, frames[:, :, :20], cue)
    with pytest.raises(TypeError, match="Reference"):
        register({"rest": 0}, frames, cue)
    with pytest.raises(ValueError, match="step and fine_step"):
        register(ref, frames, cue, step=0.0)
    flat = Reference(ref.rest, np.zeros_like(ref.patterns))
    with pytest.raises(ValueError, match="all zero"):
        register(flat, frames, cue)


@pytest.fixture(scope="module")
def trained():
    """A TRR and an RR of flattened frames on random activations of the linear
    bracelet, and the reference protocol recorded in the same place."""
    rng = np.random.default_rng(4)
    act = rng.uniform(0, 1, (500, len(MOVEMENTS)))
    act[:80] = 0.0
    anatomy = _bracelet()
    frames = anatomy.frames(act)
    mean = frames.mean(axis=0)
    scale = (frames - mean).std()

    def prep(x):
        return (x - mean) / scale

    trr = tme.TensorRidge(rank=3, alpha=1e-6).fit(prep(frames), act)
    rr = tme.TensorRidge(alpha=1e-6).fit(prep(frames).reshape(len(frames), -1), act)
    cue = _protocol()
    return {"trr": trr, "rr": rr, "prep": prep, "cue": cue, "act": act}


def test_a_model_file_keeps_its_reference_through_the_one_reader(trained):
    cue, prep = trained["cue"], trained["prep"]
    frames = prep(_bracelet().frames(cue))
    data = with_reference(trained["trr"], frames, cue)
    m = tme.io.read_model(data)
    assert m.tensors["reference.rest"].shape == (8, 40)
    assert m.tensors["reference.patterns"].shape == (len(MOVEMENTS), 8, 40)
    ref = model_reference(data)
    expected = Reference.from_recording(frames, cue)
    np.testing.assert_array_equal(ref.patterns, expected.patterns)
    # prediction is unchanged, in Python and in the Rust predictor
    x = frames[:7]
    np.testing.assert_array_equal(
        tme.Predictor.from_bytes(data).predict(x),
        tme.Predictor.from_bytes(trained["trr"].to_bytes()).predict(x),
    )
    assert model_reference(trained["trr"]) is None
    # a flattened model keeps it in its own input shape
    flat = with_reference(trained["rr"], frames, cue, frame_shape=(8, 40))
    assert tme.io.read_model(flat).tensors["reference.rest"].shape == (320,)


@pytest.mark.parametrize("kind", ["trr", "rr"])
def test_recalibration_by_registration_restores_the_model(trained, kind):
    cue, prep, act = trained["cue"], trained["prep"], trained["act"]
    frame = (8, 40) if kind == "rr" else None
    model = trained[kind]
    kept = with_reference(model, prep(_bracelet().frames(cue)), cue, frame_shape=frame)
    donning = Donning(0.0, 2.5, 0.0, 1.1)
    moved = _bracelet(donning)
    data, found = recalibrate(kept, prep(moved.frames(cue)), cue, frame_shape=frame)
    assert found.method == "registration"
    assert abs(found.around - 2.5) <= 0.15
    adapted = tme.loading.from_model_file(tme.io.read_model(data))
    test = prep(moved.frames(act))
    old = prep(_bracelet().frames(act))

    def rmse(est, x):
        x = x.reshape(len(x), -1) if kind == "rr" else x
        return float(np.sqrt(np.mean((est.predict(x) - act) ** 2)))

    same, shifted, back = rmse(model, old), rmse(model, test), rmse(adapted, test)
    assert back < 0.25 * shifted
    assert back < same + 0.25 * (shifted - same)
    m = tme.io.read_model(data)
    assert not any(k.startswith("reference.") for k in m.tensors)
    assert json.loads(m.metadata["recalibration"])["method"] == "registration"


def test_recalibration_says_how_to_keep_a_reference(trained):
    cue = trained["cue"]
    frames = trained["prep"](_bracelet().frames(cue))
    with pytest.raises(ValueError, match="needs a reference recording"):
        recalibrate(trained["trr"], frames, cue)
    with pytest.raises(ValueError, match="method must be one of"):
        recalibrate(trained["trr"], frames, cue, method="magic")
    # a reference given by hand needs no file
    ref = Reference.from_recording(frames, cue)
    _, found = recalibrate(trained["trr"], map_frames(frames, 0, 0), cue, reference=ref)
    assert (found.along, found.around) == (0.0, 0.0)


@pytest.mark.parametrize("kind", ["trr", "rr"])
def test_the_adapted_file_is_exact_for_a_move_a_gain_and_a_level(trained, kind):
    from tme.recalibration import Recalibration, shifted_model_bytes

    model = trained[kind]
    frame = (8, 40) if kind == "rr" else None
    x = np.random.default_rng(5).normal(size=(40, 8, 40))
    level = np.random.default_rng(6).normal(size=(8, 40))
    found = Recalibration(0.3, -1.7, [0.0] * 6, 0.0, 0.0, 1, gain=1.25)
    for mean in (None, x.mean(axis=0) + 2.0):
        data = shifted_model_bytes(model, found, mean, frame_shape=frame, level=level)
        adapted = tme.loading.from_model_file(tme.io.read_model(data))
        old = 1.25 * map_frames(x, 0.3, -1.7) + level

        def flat(v):
            return v.reshape(len(v), -1) if kind == "rr" else v

        np.testing.assert_allclose(
            adapted.predict(flat(x)), model.predict(flat(old)), rtol=1e-9, atol=1e-9
        )
    with pytest.raises(ValueError, match=r"level must have shape \(8, 40\)"):
        shifted_model_bytes(model, found, frame_shape=frame, level=level[:4])


def test_the_fit_finds_the_delay_of_the_response_behind_the_cue():
    cue = _protocol()
    anatomy = _bracelet()
    late = np.vstack([np.zeros((4, cue.shape[1])), cue[:-4]])  # 4 samples behind
    frames = anatomy.frames(late)
    exact = Reference.from_recording(frames, late)
    found = Reference.from_recording(frames, cue, max_delay=8)
    assert found.delay == 4
    np.testing.assert_allclose(found.patterns, exact.patterns, atol=1e-8 * 1e3)
    blind = Reference.from_recording(frames, cue)
    assert blind.delay == 0
    assert (
        np.abs(blind.patterns - exact.patterns).max()
        > 0.05 * np.abs(exact.patterns).max()
    )
    for bad in (-1, 65, 2.5, True):
        with pytest.raises(ValueError, match="max_delay must be an integer"):
            Reference.from_recording(frames, cue, max_delay=bad)
