"""``tme calibrate``: a reference kept in a model file, a recalibration from a short
recording, and every refusal in one line with exit status 2."""

from __future__ import annotations

import json

import numpy as np
import pytest
import tme
from tme.cli import main
from tme.datasets.tmg import MOVEMENTS, Anatomy, TMGParameters
from tme.datasets.tmg.redonning import Donning, redon


def _cue() -> np.ndarray:
    k = len(MOVEMENTS)
    rest = np.zeros((20, k))
    return np.vstack([rest, np.repeat(np.eye(k), 15, axis=0), rest])


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    """A TRR model file of a linear bracelet, its short protocol before and after
    the ring turned by 2 columns, and a flattened RR model."""
    tmp = tmp_path_factory.mktemp("calibrate")
    anatomy = Anatomy.draw(0, random_state=0, parameters=TMGParameters(saturation=0))
    act = np.random.default_rng(4).uniform(0, 1, (400, len(MOVEMENTS)))
    frames = anatomy.frames(act)
    mean, scale = frames.mean(axis=0), frames.std()

    def prep(x):
        return (x - mean) / scale

    trr = tme.TensorRidge(rank=3, alpha=1e-6).fit(prep(frames), act)
    rr = tme.TensorRidge(alpha=1e-6).fit(prep(frames).reshape(len(act), -1), act)
    cue = _cue()
    moved = redon(anatomy, Donning(0.0, 2.0, 0.0, 1.0))
    paths = {"model": tmp / "trr.tme", "rr": tmp / "rr.tme"}
    trr.save(paths["model"])
    rr.save(paths["rr"])
    for name, a in (("before", anatomy), ("after", moved)):
        paths[name] = tmp / f"{name}.npz"
        np.savez(paths[name], X=prep(a.frames(cue)), y=cue)
    paths["test"] = prep(moved.frames(act))
    paths["act"] = act
    return paths


def test_reference_then_recalibration_restores_the_model(lab, tmp_path, capsys):
    kept = tmp_path / "kept.tme"
    assert main([
        "calibrate", str(lab["model"]), str(lab["before"]), "--reference",
        "-o", str(kept),
    ]) == 0  # fmt: skip
    assert "with the reference recording" in capsys.readouterr().out
    assert "reference.patterns" in tme.io.read_model(kept).tensors
    adapted = tmp_path / "adapted.tme"
    code = main(
        ["calibrate", str(kept), str(lab["after"]), "-o", str(adapted), "--json"]
    )
    assert code == 0
    found = json.loads(capsys.readouterr().out)
    assert found["method"] == "registration" and abs(found["around"] - 2.0) <= 0.15
    assert found["output"] == str(adapted)
    before = tme.load(lab["model"]).predict(lab["test"])
    after = tme.load(adapted).predict(lab["test"])

    def rmse(y):
        return float(np.sqrt(np.mean((y - lab["act"]) ** 2)))

    assert rmse(after) < 0.25 * rmse(before)


def test_a_flattened_model_takes_the_frame_shape(lab, tmp_path, capsys):
    flat = tmp_path / "flat.npz"
    with np.load(lab["before"]) as d:
        np.savez(flat, X=d["X"].reshape(len(d["X"]), -1), y=d["y"])
    kept = tmp_path / "rr-kept.tme"
    args = ["calibrate", str(lab["rr"]), str(flat), "--reference", "-o", str(kept)]
    assert main([*args, "--frame-shape", "8x40"]) == 0
    assert tme.io.read_model(kept).tensors["reference.rest"].shape == (320,)
    capsys.readouterr()
    assert main(args) == 2
    assert "give frame_shape" in capsys.readouterr().err


def test_refusals_are_one_line(lab, tmp_path, capsys):
    out = tmp_path / "out.tme"

    def refused(argv, fragment):
        assert main(["calibrate", *argv]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and fragment in err, err

    m, before, after = str(lab["model"]), str(lab["before"]), str(lab["after"])
    refused([m, after, "-o", str(out)], "needs a reference recording")
    refused([m, before, "-o", m], "")  # the model itself is never overwritten
    assert tme.io.read_model(lab["model"]).kind == "trr"
    refused([m, before, "-o", str(out), "--x-key", "frames"], "expected an array")
    refused([before, before, "-o", str(out)], "not a tme model file")
    bad = tmp_path / "bad.npz"
    with np.load(lab["before"]) as d:
        x = d["X"].copy()
        x[3, 1, 2] = np.nan
        np.savez(bad, X=x, y=d["y"])
    refused([m, str(bad), "-o", str(out), "--reference"], "NaN")
    refused([m, before, "-o", str(out), "--frame-shape", "2x4x40"], "rows x columns")
    assert not out.exists()
