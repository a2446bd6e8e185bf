"""The re-donned session of the simulator and the comparison's three splits (the
paper's, a held-out repetition, a re-donned session)."""

from __future__ import annotations

import numpy as np
import pytest
from tme.datasets.tmg import (
    CYCLE_S,
    MOVEMENTS,
    N_ALONG,
    N_AROUND,
    N_REPETITIONS,
    Anatomy,
    Donning,
    TMGParameters,
    preprocess,
    redon,
    simulate_participant,
    simulate_redonned,
)
from tme.experiments.tmg import TmgSettings
from tme.experiments.tmg.study import participant_data, split_recordings

RATE = 5.0
HARD = TMGParameters(
    effort_gain_sd=0.3, drift_counts_per_min=20.0, taxel_gain_sd=0.2, dead_taxels=0.05
)
STILL = Donning(along=0.0, around=0.0, tilt=0.0, pressure=1.0)


@pytest.mark.parametrize("parameters", [None, HARD])
def test_first_session_is_the_participant_bit_for_bit(parameters):
    first, second, _ = simulate_redonned(2, RATE, 7, parameters)
    assert first == simulate_participant(2, RATE, 7, parameters)
    assert not np.array_equal(first.frames, second.frames)
    # the same protocol: the same ground truth and phases
    np.testing.assert_array_equal(first.stimulus, second.stimulus)
    np.testing.assert_array_equal(first.phase, second.phase)


def test_donning_is_reproducible_and_keyed_by_participant():
    a = simulate_redonned(1, RATE, 3)[2]
    assert a == simulate_redonned(1, RATE, 3)[2]
    assert a != simulate_redonned(2, RATE, 3)[2]
    assert a != simulate_redonned(1, RATE, 4)[2]


def test_given_donning_is_used():
    moved = Donning(along=1.5, around=-2.0, tilt=0.0, pressure=1.2)
    assert simulate_redonned(0, RATE, 0, donning=moved)[2] == moved


def test_redon_moves_tilts_and_presses():
    a = Anatomy.draw(0, random_state=0)
    same = redon(a, STILL)
    np.testing.assert_array_equal(same.centres, a.centres)
    np.testing.assert_array_equal(same.baseline, a.baseline)
    moved = redon(a, Donning(along=0.5, around=3.0, tilt=0.0, pressure=1.0))
    inside = (a.centres[:, 0] > 0.5) & (a.centres[:, 0] < N_ALONG - 1.5)
    np.testing.assert_allclose((moved.centres - a.centres)[inside], [[0.5, 3.0]] * 6)
    tilted = redon(a, Donning(along=0.0, around=0.0, tilt=1.0, pressure=1.0))
    expected = np.sin(2 * np.pi * a.centres[:, 1] / N_AROUND)
    free = (a.centres[:, 0] > 1) & (a.centres[:, 0] < N_ALONG - 2)
    np.testing.assert_allclose(
        (tilted.centres - a.centres)[free, 0], expected[free], atol=1e-12
    )
    assert np.ptp(expected) > 0.5  # the movements' columns differ: not one shift
    pressed = redon(a, Donning(along=0.0, around=0.0, tilt=0.0, pressure=1.25))
    np.testing.assert_allclose(pressed.baseline, 1.25 * a.baseline)
    np.testing.assert_allclose(pressed.amplitudes, 1.25 * a.amplitudes)


def test_still_donning_gives_the_same_noise_free_frames():
    a = Anatomy.draw(0, random_state=0)
    act = np.eye(len(MOVEMENTS))
    np.testing.assert_array_equal(redon(a, STILL).frames(act), a.frames(act))


@pytest.mark.parametrize(
    "kwargs", [{"shift_sd": -1.0}, {"tilt_sd": np.nan}, {"pressure_sd": np.inf}]
)
def test_donning_draw_refuses_bad_spread(kwargs):
    with pytest.raises(ValueError, match="must be finite and >= 0"):
        Donning.draw(np.random.default_rng(0), **kwargs)


@pytest.mark.parametrize("pressure", [0.0, -1.0, np.nan])
def test_redon_refuses_bad_donning(pressure):
    a = Anatomy.draw(0, random_state=0)
    with pytest.raises(ValueError, match="pressure > 0"):
        redon(a, Donning(0.0, 0.0, 0.0, pressure))


def test_unknown_split_is_refused():
    with pytest.raises(ValueError, match="split must be one of"):
        TmgSettings(split="loso")


def _settings(split: str) -> TmgSettings:
    return TmgSettings(n_participants=1, rate_hz=RATE, split=split, methods=("RR",))


def test_paper_split_is_unchanged():
    rec, data, y_test, test = participant_data(0, _settings("paper"))
    assert np.array_equal(test, rec.phase == "transition")
    np.testing.assert_array_equal(y_test, rec.stimulus[test])
    assert len(data.X_train) == int((rec.phase != "transition").sum())


def test_repetition_split_holds_out_the_last_repetition():
    s = _settings("repetition")
    rec, test, (_, Ytr, _, stamps), Xte = split_recordings(0, s)
    last = (N_REPETITIONS - 1) * len(MOVEMENTS) * CYCLE_S
    held_out = rec.timestamps >= last
    np.testing.assert_array_equal(test, held_out & (rec.phase == "transition"))
    assert stamps.max() < last and len(Xte) == int(test.sum())
    # training samples are plateaus (stimulus 0 or 1)
    assert set(np.unique(Ytr)) == {0.0, 1.0}
    # the test part is centred with the training repetitions' mean only
    x = preprocess(rec, center=False).reshape(len(rec), -1)
    seen = rec.timestamps < last
    np.testing.assert_allclose(
        Xte.reshape(len(Xte), -1), x[test] - x[seen].mean(axis=0)
    )
    _, data, _, _ = participant_data(0, s)
    # two training repetitions cannot make three grouped folds: cycles are used
    assert len(np.unique(data.groups)) >= s.cv_folds


def test_redonned_split_trains_on_one_session_and_tests_on_the_other():
    s = _settings("redonned")
    test_rec, test, (Xtr, *_), Xte = split_recordings(0, s)
    first, second, _ = simulate_redonned(0, RATE, s.seed, s.parameters)
    assert test_rec == second
    np.testing.assert_array_equal(test, second.phase == "transition")
    assert len(Xtr) == int((first.phase != "transition").sum())
    # centred with the first session's mean, not with the test session's own
    x1 = preprocess(first, center=False).reshape(len(first), -1)
    x2 = preprocess(second, center=False).reshape(len(second), -1)
    np.testing.assert_allclose(Xte.reshape(len(Xte), -1), x2[test] - x1.mean(axis=0))


def test_command_line_offers_every_split():
    # The command line does not import the experiments to list them.
    from tme.cli.experiments import EXPERIMENTS
    from tme.experiments.tmg import SPLITS

    tmg = next(e for e in EXPERIMENTS if e.words == ("reproduce", "tmg"))
    split = next(o for o in tmg.options if o.flags == ("--split",))
    assert tuple(split.keywords["choices"]) == SPLITS
