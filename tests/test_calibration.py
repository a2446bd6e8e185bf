"""The blind calibration of the simulator: its score, its refusal to fit anything
but RR and GP, and the coordinate search."""

from __future__ import annotations

import math

import numpy as np
import pytest
import tme
from tme.datasets.tmg import TMGParameters
from tme.experiments.tmg import TmgSettings
from tme.experiments.tmg.calibration import (
    TARGETS,
    TOLERANCE,
    _score,
    calibrate,
    score_parameters,
)

TINY = TmgSettings(
    n_participants=2,
    methods=("RR", "GP"),
    rate_hz=5.0,
    rr_alphas=(1.0, 10.0),
    max_train_gp=80,
)


def with_moments(mean: float, sd: float, n: int = 9) -> list[float]:
    z = np.random.default_rng(0).normal(size=n)
    z = (z - z.mean()) / z.std(ddof=1)
    return list(mean + sd * z)


def test_the_score_is_zero_at_the_targets_and_within_means_20_percent():
    at = {m: with_moments(*t) for m, t in TARGETS.items()}
    score = _score(at, TARGETS)
    assert score.loss == pytest.approx(0.0, abs=1e-20)
    assert score.within
    for factor, within in [(1 + TOLERANCE * 0.99, True), (1 + TOLERANCE * 1.01, False)]:
        off = dict(at, GP=with_moments(TARGETS["GP"][0] * factor, TARGETS["GP"][1]))
        s = _score(off, TARGETS)
        assert s.within is within
        assert s.loss == pytest.approx(math.log(factor) ** 2, rel=1e-9)


def test_calibration_fits_nothing_but_rr_and_gp(monkeypatch):
    with pytest.raises(ValueError, match="blind"):
        score_parameters(TMGParameters(), TmgSettings(methods=("RR", "TME")))

    def refuse(*args, **kwargs):
        raise AssertionError("calibration fitted a mixture of experts")

    monkeypatch.setattr(tme.TensorMixtureOfExperts, "fit", refuse)
    score = score_parameters(TMGParameters(), TINY)
    assert set(score.rmse) == {"RR", "GP"}
    assert all(len(v) == 2 and np.all(np.isfinite(v)) for v in score.rmse.values())


def test_the_search_keeps_the_lowest_loss():
    start = TMGParameters()
    best, history = calibrate(start, {"noise_counts": (8.0, 200.0)}, 1, TINY)
    # the start, then the one new value (8.0 is the start's)
    assert len(history) == 2
    losses = [h["loss"] for h in history]
    assert best.noise_counts == (8.0, 200.0)[int(np.argmin(losses))]
    assert history[1]["parameters"]["noise_counts"] == 200.0
