"""The blind calibration of the simulator: its score, its refusal to fit anything
but RR and GP, and the coordinate search."""

from __future__ import annotations

import math

import numpy as np
import pytest
import tme
from _usage_errors import refused
from tme.datasets.tmg import MECHANISM_GROUPS, TMGParameters
from tme.experiments.tmg import TmgSettings
from tme.experiments.tmg.calibration import (
    REFERENCE,
    TARGETS,
    TOLERANCE,
    _score,
    build_parameters,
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
    best, history = calibrate(
        {"noise_counts": 8.0}, {"noise_counts": (8.0, 200.0)}, 1, TINY
    )
    # the start, then the one new value (8.0 is the start's)
    assert len(history) == 2
    losses = [h["loss"] for h in history]
    assert best["noise_counts"] == (8.0, 200.0)[int(np.argmin(losses))]
    assert history[1]["parameters"]["noise_counts"] == 200.0


def test_a_group_knob_scales_the_reference_strengths_and_keeps_the_shapes():
    p = build_parameters({"nonstationarity": 3.0, "sensor": 100.0})
    assert p.drift_counts_per_min == 3 * REFERENCE["drift_counts_per_min"]
    assert p.creep_tau_s == REFERENCE["creep_tau_s"]  # a shape
    assert p.power_law_exponent == REFERENCE["power_law_exponent"]
    assert p.dead_taxels + p.stuck_taxels == pytest.approx(1.0)  # capped, shared
    assert not p.uses("effort") and p.uses("sensor")
    with pytest.raises(TypeError):
        build_parameters({"no_such_knob": 1.0})


def test_the_ablation_switches_each_group_off_in_turn(monkeypatch):
    import tme.experiments.tmg.calibration as calibration

    seen = []

    def record(p, settings=None, targets=None, n_jobs=None):
        seen.append(p)
        return _score({m: with_moments(*t) for m, t in TARGETS.items()}, TARGETS)

    monkeypatch.setattr(calibration, "score_parameters", record)
    knobs = {g: 1.0 for g in MECHANISM_GROUPS}
    rows = calibration.ablation(knobs, TINY)
    assert [r["off"] for r in rows] == [None, *MECHANISM_GROUPS]
    assert all(seen[0].uses(g) for g in MECHANISM_GROUPS)
    for group, p in zip(MECHANISM_GROUPS, seen[1:], strict=True):
        assert not p.uses(group)
        assert all(p.uses(g) for g in MECHANISM_GROUPS if g != group)


def test_the_per_sample_norm_reading_is_the_package_metric_times_sqrt6():
    from tme.experiments.common import rmse
    from tme.experiments.tmg.calibration import PER_SAMPLE_NORM_TARGETS

    errors = np.random.default_rng(3).normal(size=(500, 6))
    per_sample_norm = math.sqrt(np.mean(np.sum(errors**2, axis=1)))
    scale = per_sample_norm / rmse(errors, 0 * errors)
    for m, (mean, sd) in TARGETS.items():
        assert PER_SAMPLE_NORM_TARGETS[m][0] * scale == pytest.approx(mean)
        assert PER_SAMPLE_NORM_TARGETS[m][1] * scale == pytest.approx(sd)


def test_the_command_scores_against_the_reading_it_is_given(monkeypatch, tmp_path):
    import json

    import tme.experiments.tmg.calibration as calibration

    used = []

    def record(p, settings=None, targets=None, n_jobs=None):
        used.append(targets)
        return _score({m: with_moments(*t) for m, t in TARGETS.items()}, targets)

    monkeypatch.setattr(calibration, "score_parameters", record)
    out = tmp_path / "s.json"
    argv = ["--reading", "per-sample-norm", "--out", str(out), "--participants", "2"]
    assert calibration.main(argv) == 0
    assert used == [calibration.PER_SAMPLE_NORM_TARGETS]
    written = json.loads(out.read_text())
    assert written["reading"] == "per-sample-norm"
    assert written["evaluations"][0]["loss"] > 0  # the targets' moments, not these


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--start", "{"], "argument --start: not JSON"),
        (["--start", "[1]"], "expected a JSON object of knobs"),
        (["--start", '{"bogus": 1}'], "unknown knobs ['bogus']"),
        (["--start", '{"sensor": "2"}'], "must be a number"),
        (["--start", '{"sensor": true}'], "must be a number"),
        (["--start", '{"sensor": NaN}'], "must be finite"),
        (["--start", '{"sensor": -1}'], "must be finite and >= 0"),
        (["--start", '{"sensor": 1e400}'], "must be finite"),
        (["--start", '{"sensor": ' + "9" * 400 + "}"], "too large for a float"),
        (["--search", '{"sensor": 2}'], "sensor: expected a list of values"),
        (["--search", '{"sensor": "12"}'], "expected a list of values"),
        (["--search", '{"bogus": [1]}'], "unknown knobs ['bogus']"),
        (["--search", '{"sensor": [1, -1]}'], "must be finite and >= 0"),
        (["--search", '{"sensor": [1, "x"]}'], "must be a number"),
        (["--search", "[" * 100000], "argument --search: not JSON"),
        (["--rounds", "-1"], "integer >= 0"),
        (["--participants", "0"], "argument --participants"),
        (["--out", "/nonexistent-tme-folder/s.json"], "argument --out"),
        (["--ablate", "/nonexistent-tme-folder/s.json"], "cannot be read"),
        (["--ablate", "SEARCH"], "unknown knobs ['sensr']"),
        (["--ablate", "SEARCH", "--out", "SEARCH"], "also an input"),
    ],
)
def test_refused_options_are_usage_errors_before_any_work(
    argv, message, tmp_path, monkeypatch, capsys
):
    import json

    import tme.experiments.tmg.calibration as calibration

    search = tmp_path / "search.json"
    search.write_text(json.dumps({"best": {"sensr": 1.0}}))
    err = refused(calibration, "score_parameters", argv, search, monkeypatch, capsys)
    assert message in err
