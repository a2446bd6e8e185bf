"""The input-novelty score (tme.novelty): its fit, its agreement with the
controller's, its file tensors, and the guard in the control loop."""

from __future__ import annotations

import numpy as np
import pytest
import tme
from _control_configs import base_config
from tme.control import FLAG_NOVEL_INPUT, Controller
from tme.novelty import fit_novelty, novelty_of, with_novelty


def _gaussian(n: int, seed: int) -> tuple[np.ndarray, np.ndarray, float]:
    """Samples of shape (n, 4, 5) from N(0, U diag(9, 4) U^T + 0.25 I), and U."""
    rng = np.random.default_rng(seed)
    u, _ = np.linalg.qr(np.random.default_rng(99).normal(size=(20, 2)))
    z = rng.normal(size=(n, 2)) * [3.0, 2.0]
    x = z @ u.T + 0.5 * rng.normal(size=(n, 20))
    return x.reshape(n, 4, 5), u, 0.25


def test_the_fit_recovers_the_low_rank_gaussian():
    n = 20_000
    x, u, sigma2 = _gaussian(n, 0)
    nov = fit_novelty(x, n_components=2, quantile=0.99)
    # a variance estimated from n samples has a relative s.d. of about sqrt(2 / n);
    # the leading ones also hold the isotropic part sigma2
    tol = 5 * np.sqrt(2 / n)
    np.testing.assert_allclose(nov.variance, [9.25, 4.25], rtol=tol)
    assert nov.residual == pytest.approx(sigma2, rel=tol)
    # the directions span U's columns
    basis = nov.basis.reshape(2, -1)
    np.testing.assert_allclose(np.abs(basis @ u).sum(axis=0), 1.0, atol=0.02)
    # fresh samples of the same law pass at the quantile: a binomial count
    fresh, _, _ = _gaussian(n, 1)
    flagged = int(np.sum(nov.score(fresh) > nov.threshold))
    expected = 0.01 * n
    assert abs(flagged - expected) < 5 * np.sqrt(expected)
    # moved off the low-rank plane by 10 s.d. of the residual, which adds 100 on
    # average to a score whose 0.99 quantile is about 38 (chi-square, 20 degrees
    # of freedom): nearly all flagged
    off = fresh.reshape(n, -1) + 5.0 * np.linalg.svd(u.T)[2][-1]
    assert np.mean(nov.score(off.reshape(fresh.shape)) > nov.threshold) > 0.99


def test_refusals():
    x, _, _ = _gaussian(50, 0)
    for q in (0, 20, 2.5, True):
        with pytest.raises(ValueError, match="n_components must be an integer"):
            fit_novelty(x, n_components=q)
    with pytest.raises(ValueError, match="more than n_components"):
        fit_novelty(x[:3], n_components=3)
    for bad in (0.0, 1.0, 1.5):
        with pytest.raises(ValueError, match="quantile must be in"):
            fit_novelty(x, quantile=bad)
    y = x.copy()
    y[4, 1, 2] = np.nan
    with pytest.raises(tme.InputError, match=r"X\[4, 1, 2\]"):
        fit_novelty(y)
    model = tme.TensorRidge().fit(x, x[:, 0, 0])
    with pytest.raises(ValueError, match=r"X must have shape \(n, 4, 5\)"):
        with_novelty(model, x[:, :3])
    nov = fit_novelty(x, n_components=2)
    with pytest.raises(ValueError, match="samples of 20 values"):
        nov.score(x[:, :2])


@pytest.fixture(scope="module")
def guarded():
    x, _, _ = _gaussian(3000, 2)
    y = np.column_stack([x[:, 0, 0], x[:, 1, 1], x[:, 2, 2], x[:, 3, 3]])
    model = tme.TensorRidge(rank=2).fit(x, y)
    return model, x, with_novelty(model, x, n_components=2, quantile=0.999)


def test_the_file_keeps_the_score_and_predicts_as_before(guarded):
    model, x, data = guarded
    m = tme.io.read_model(data)
    assert m.tensors["novelty.basis"].shape == (2, 4, 5)
    assert m.tensors["novelty.threshold"].shape == (1,)
    np.testing.assert_array_equal(
        tme.Predictor.from_bytes(data).predict(x[:5]),
        tme.Predictor.from_bytes(model.to_bytes()).predict(x[:5]),
    )
    assert novelty_of(model) is None
    # a recalibrated file drops it: it described the sensor before the move
    from tme.recalibration import Recalibration, shifted_model_bytes

    moved = shifted_model_bytes(data, Recalibration(0.0, 1.0, [0.0] * 4, 0, 0, 1))
    assert novelty_of(moved) is None


def test_the_controller_scores_as_numpy_and_guards(guarded):
    _, x, data = guarded
    nov = novelty_of(data)
    mean = tme.io.read_model(data).input_mean
    config = base_config(filter=None)
    config["novelty"] = {"enabled": True, "fallback": False, "threshold_scale": 1.0}
    ctrl = Controller(data, config)
    far = x[:20] * 6.0
    frames = np.concatenate([x[:200], far])
    scores, flags = [], []
    for frame in frames:
        cmd = ctrl.step(frame.ravel())
        scores.append(ctrl.novelty_score)
        flags.append(cmd.flags)
    want = nov.score(frames, mean)
    np.testing.assert_allclose(scores, want, rtol=1e-10)
    expected = (want > nov.threshold).astype(int) * FLAG_NOVEL_INPUT
    np.testing.assert_array_equal(flags, expected)
    assert ctrl.stats["novel_inputs"] == int(expected.astype(bool).sum()) >= 20
    # with the fallback: the safe command, flagged
    config["novelty"]["fallback"] = True
    safe = Controller(data, config)
    cmd = safe.step(far[0].ravel())
    assert (cmd.valid, cmd.flags, cmd.arm_velocity) == (False, FLAG_NOVEL_INPUT, 0.0)
    # a model without a score cannot be guarded
    with pytest.raises(tme.ConfigError, match=r"novelty\.enabled"):
        Controller(tme.TensorRidge().fit(x, x[:, 0, :4]).to_bytes(), config)
