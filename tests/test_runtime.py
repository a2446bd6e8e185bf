"""The inference-only runtime (tme.runtime) and the lazy package: predicting
imports neither scikit-learn nor SciPy, and every name of tme still resolves."""

import subprocess
import sys

import numpy as np
import pytest
import tme
from tme.control import Controller

HEAVY = ("sklearn", "scipy")


def modules_after(code: str) -> set[str]:
    """Top-level packages imported by a fresh interpreter running ``code``."""
    out = subprocess.run(
        [sys.executable, "-c", f"{code}\nimport sys\nprint(' '.join(sys.modules))"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    return {m.split(".")[0] for m in out.split()}


def test_the_runtime_imports_neither_sklearn_nor_scipy(tmp_path):
    X = np.random.default_rng(0).normal(size=(40, 3, 4))
    path = tme.TensorRidge(rank=1).fit(X, X[:, 0, 0]).save(tmp_path / "m.tme")
    code = (
        "import numpy as np\nfrom tme import runtime\n"
        f"p = runtime.load({str(path)!r})\n"
        "p.predict(np.zeros((1, 12)))\n"
        "runtime.Controller\n"
    )
    loaded = modules_after(code)
    assert "tme" in loaded
    assert not loaded & set(HEAVY), loaded & set(HEAVY)


def test_import_tme_alone_imports_no_estimator():
    loaded = modules_after("import tme")
    assert not loaded & set(HEAVY)


def test_runtime_load_is_the_core_predictor(tmp_path):
    from tme import runtime

    rng = np.random.default_rng(1)
    X = rng.normal(size=(60, 2, 5))
    model = tme.TensorRidge(rank=2).fit(X, X[:, 0, 1] - X[:, 1, 3])
    path = model.save(tmp_path / "m.tme")
    for p in (runtime.load(path), runtime.from_bytes(path.read_bytes())):
        assert isinstance(p, tme.Predictor)
        assert np.array_equal(p.predict(X), model.to_predictor().predict(X))
    with pytest.raises(tme.ModelFormatError):
        runtime.from_bytes(b"not a model file")


@pytest.mark.parametrize("name", tme.__all__)
def test_every_exported_name_resolves(name):
    assert getattr(tme, name) is not None
    assert name in dir(tme)


def test_an_unknown_name_is_an_attribute_error():
    with pytest.raises(AttributeError, match="no attribute 'TensorLasso'"):
        tme.TensorLasso  # noqa: B018


def test_star_import_gives_the_estimators():
    namespace: dict = {}
    exec("from tme import *", namespace)
    assert namespace["TensorMixtureOfExperts"] is tme.TensorMixtureOfExperts


# ------------------------------------------------------------------ pickling


def _predict_in_worker(predictor, X):
    return predictor.predict(X)


def test_a_predictor_pickles_through_its_model_bytes(tmp_path):
    import pickle

    rng = np.random.default_rng(2)
    X = rng.normal(size=(80, 3, 4))
    y = np.where(X[:, 0, 0] > 0, X[:, 1, 1], -X[:, 2, 3])
    model = tme.TensorMixtureOfExperts(2, random_state=0).fit(
        X, y, init_labels=(X[:, 0, 0] > 0).astype(int)
    )
    path = model.save(tmp_path / "m.tme")
    for p in (tme.Predictor.load(path), model.to_predictor()):
        q = pickle.loads(pickle.dumps(p))
        assert q is not p
        assert (q.kind, q.input_shape, q.n_outputs) == (
            p.kind,
            p.input_shape,
            p.n_outputs,
        )
        assert np.array_equal(q.predict(X), p.predict(X))
        # the pickle holds the file's bytes: it is validated again on the way back
        assert path.read_bytes() in pickle.dumps(p)


def test_a_predictor_goes_to_joblib_process_workers():
    from joblib import Parallel, delayed

    rng = np.random.default_rng(3)
    X = rng.normal(size=(60, 2, 5))
    p = tme.TensorRidge(rank=2).fit(X, X[:, 0, 1]).to_predictor()
    parts = np.array_split(X, 3)
    out = Parallel(n_jobs=2, backend="loky")(
        delayed(_predict_in_worker)(p, part) for part in parts
    )
    assert np.array_equal(np.concatenate(out), p.predict(X))


def _config() -> dict:
    def ch(k: int) -> dict:
        return {"output": k, "threshold": 0.1, "gain": 0.8}

    return {
        "rate_hz": 100.0,
        "filter": {"cutoff_hz": 5.0},
        "arm": {"forward": ch(0), "backward": ch(1), "max_velocity": 0.3},
        "hand": {"close": ch(2), "open": ch(3), "max_rate": 1.0},
        "holding": {"enabled": True},
    }


def _commands(controller, frames) -> list:
    return [controller.step(f) for f in frames]


def _controller_model(tmp_path):
    rng = np.random.default_rng(4)
    X = rng.normal(size=(120, 2, 3))
    Y = np.stack([X[:, 0, 0], -X[:, 0, 0], X[:, 1, 2], -X[:, 1, 2]], axis=1)
    return X, tme.TensorRidge(rank=1).fit(X, Y).save(tmp_path / "c.tme")


@pytest.mark.parametrize("source", ["path", "bytes", "predictor"])
def test_a_controller_pickles_as_model_bytes_and_configuration(tmp_path, source):
    import pickle

    from tme.control import ControlConfig, Controller

    X, path = _controller_model(tmp_path)
    model = {
        "path": path,
        "bytes": path.read_bytes(),
        "predictor": tme.Predictor.load(path),
    }[source]
    c = Controller(model, _config())
    before = _commands(c, X[:30])
    blob = pickle.dumps(c)
    assert path.read_bytes() in blob
    d = pickle.loads(blob)
    assert type(d) is Controller
    assert d.config == c.config and isinstance(d.config, ControlConfig)
    # the copy keeps the model and the configuration, not the loop's state: it
    # starts as a controller does after reset()
    assert d.stats == {
        "steps": 0,
        "invalid_inputs": 0,
        "failed_predictions": 0,
        "novel_inputs": 0,
        "shift_warnings": 0,
    }
    assert np.array_equal(d.activations, np.zeros(4))
    c.reset()
    assert _commands(d, X[:30]) == _commands(c, X[:30])
    fresh = Controller(path, _config())
    assert _commands(fresh, X[:30]) == before


def test_a_control_config_pickles():
    import pickle

    from tme.control import ControlConfig

    cfg = ControlConfig.from_dict(_config())
    assert pickle.loads(pickle.dumps(cfg)) == cfg
    assert pickle.loads(pickle.dumps(cfg._inner)) == cfg._inner


def _command_fields(controller, frames) -> list[tuple]:
    """The commands as plain tuples (a Command does not pickle back)."""
    return [
        (c.arm_velocity, c.hand_rate, c.hand_posture, c.hold, c.valid)
        for c in _commands(controller, frames)
    ]


def test_a_controller_goes_to_joblib_process_workers(tmp_path):
    from joblib import Parallel, delayed
    from tme.control import Controller

    X, path = _controller_model(tmp_path)
    c = Controller(path, _config())
    runs = Parallel(n_jobs=2, backend="loky")(
        delayed(_command_fields)(c, X[i : i + 20]) for i in (0, 20)
    )
    for i, run in zip((0, 20), runs, strict=True):
        assert run == _command_fields(Controller(path, _config()), X[i : i + 20])
        assert all(valid for *_, valid in run)


class _TaggedController(Controller):
    """A user's subclass with an attribute of its own."""


def test_a_controller_subclass_keeps_its_class_and_attributes(tmp_path):
    import pickle

    X, path = _controller_model(tmp_path)
    c = _TaggedController(path, _config())
    c.tag = "left arm"
    d = pickle.loads(pickle.dumps(c))
    assert type(d) is _TaggedController
    assert d.tag == "left arm"
    assert _commands(d, X[:5]) == _commands(_TaggedController(path, _config()), X[:5])
