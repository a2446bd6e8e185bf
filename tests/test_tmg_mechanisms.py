"""The simulator's switchable mechanisms (MECHANISM_GROUPS of tme.datasets.tmg):
each one is off by default and bit-identical to the simulator without it; each
test checks one mechanism's own property, on against off. No model is fitted."""

from __future__ import annotations

from dataclasses import fields, replace

import numpy as np
import pytest
from scipy import stats
from tme.datasets.tmg import (
    MECHANISM_GROUPS,
    MOVEMENTS,
    TELEOP_MOVEMENTS,
    TELEOP_PROTOCOL,
    Anatomy,
    Protocol,
    TMGParameters,
    effort_activation,
    mechanism_seed,
    participant_activation,
    simulate_participant,
    simulate_recording,
)
from tme.datasets.tmg.effort import draw_effort

NEW_FIELDS = [name for names in MECHANISM_GROUPS.values() for name in names]
ALL_ON = {
    "effort_gain_sd": 0.2,
    "timing_jitter_s": 0.3,
    "ramp_shape_sd": 0.3,
    "pattern_shift_taxels": 2.0,
    "pattern_widen": 0.5,
    "recruitment_components": 2.0,
    "negative_loading": 0.3,
    "supination_taxels": 3.0,
    "drift_counts_per_min": 5.0,
    "creep_fraction": 0.2,
    "creep_tau_s": 5.0,
    "hysteresis": 0.3,
    "fatigue_per_min": 0.05,
    "power_law_exponent": 0.8,
    "taxel_gain_sd": 0.1,
    "dead_taxels": 0.02,
    "stuck_taxels": 0.02,
    "pink_noise_counts": 5.0,
    "spike_rate_hz": 0.5,
    "spike_counts": 100.0,
}
# A short protocol: two movements, three repetitions, 10 s cycles.
SHORT = Protocol(("wrist_flexion", "wrist_extension"), 2.0, 4.0, 2.0, 3)


def _quiet(movements=TELEOP_MOVEMENTS, rate=20.0, **changes) -> Anatomy:
    """A noise-free, linear anatomy without crosstalk, read at ``rate``."""
    base = {"noise_counts": 0.0, "crosstalk": 0.0, "saturation": 0.0}
    p = TMGParameters(**{**base, **changes})
    return Anatomy.draw(0, 0, p, movements).with_rate(rate)


def _one(j: int, level: float, m: int = 4) -> np.ndarray:
    a = np.zeros(m)
    a[j] = level
    return a


def _rise(anatomy: Anatomy, a: np.ndarray) -> np.ndarray:
    return anatomy.frames(a) - anatomy.frames(np.zeros_like(a))


def _centre_around(image: np.ndarray) -> float:
    """Circular centre of mass (columns) of the column profile of an image."""
    profile = image.sum(axis=0)
    angle = np.angle(np.sum(profile * np.exp(2j * np.pi * np.arange(40) / 40)))
    return float(angle * 40 / (2 * np.pi)) % 40


def _spread_around(image: np.ndarray) -> float:
    """Second moment (columns^2) of the column profile around its centre."""
    profile = image.sum(axis=0)
    d = (np.arange(40) - _centre_around(image) + 20) % 40 - 20
    return float(np.sum(profile * d**2) / profile.sum())


def _ring(x: float) -> float:
    return (x + 20) % 40 - 20


# --- The contract: off by default, bit-identical, grouped, validated -----------------


def test_all_off_is_bit_identical() -> None:
    zeros = TMGParameters(**dict.fromkeys(NEW_FIELDS, 0.0))
    assert zeros == TMGParameters()
    for proto, rate in ((None, 10.0), (TELEOP_PROTOCOL, 5.0)):
        plain = simulate_participant(2, rate, 5, protocol=proto)
        assert simulate_participant(2, rate, 5, zeros, protocol=proto) == plain
        # Settings that take the mechanisms' code path but change nothing.
        for inert in ({"creep_fraction": 0.5}, {"spike_counts": 100.0}):
            p = TMGParameters(**inert)
            assert simulate_participant(2, rate, 5, p, protocol=proto) == plain


def test_forward_model_equals_simulation_with_mechanisms_on() -> None:
    p = TMGParameters(**ALL_ON)
    rate = 10.0
    rec = simulate_participant(1, rate, 21, p, protocol=TELEOP_PROTOCOL)

    def draws():
        rng = np.random.default_rng(np.random.SeedSequence(21, spawn_key=(1,)))
        anat = Anatomy.draw(1, rng, p, TELEOP_MOVEMENTS).with_rate(rate)
        shifts = [rng.normal(0, p.session_shift, 2) for _ in range(3)]
        t = np.arange(len(rec)) / rate
        act = effort_activation(TELEOP_PROTOCOL, t, rate, p, mechanism_seed(rng, 1))
        rep = (t // TELEOP_PROTOCOL.cycle_s).astype(int) // 4
        return rng, anat, shifts, act, rep

    rng, anat, shifts, act, rep = draws()
    blocks = [anat.shifted(shifts[r]).frames(act[rep == r], rng) for r in range(3)]
    np.testing.assert_array_equal(np.concatenate(blocks), rec.frames)
    rng, anat, shifts, act, rep = draws()
    sensor = anat.shifted(shifts[0])
    one_by_one = np.array([sensor.frames(a, rng) for a in act[rep == 0][:200]])
    np.testing.assert_array_equal(one_by_one, rec.frames[rep == 0][:200])


def test_without_switches_off_exactly_its_group() -> None:
    p = TMGParameters(**ALL_ON)
    assert set(NEW_FIELDS) == set(ALL_ON)
    for group, names in MECHANISM_GROUPS.items():
        q = p.without(group)
        assert not q.uses(group) and p.uses(group)
        for f in fields(TMGParameters):
            expected = 0.0 if f.name in names else getattr(p, f.name)
            assert getattr(q, f.name) == expected
    with pytest.raises(ValueError, match=r"unknown mechanism group 'x'.*sensor"):
        p.without("x")


@pytest.mark.parametrize("name", NEW_FIELDS)
@pytest.mark.parametrize("bad", [-0.5, float("nan"), float("inf")])
def test_every_field_is_validated(name: str, bad: float) -> None:
    with pytest.raises(ValueError, match=name):
        TMGParameters(**{name: bad})


def test_range_and_integer_checks() -> None:
    with pytest.raises(ValueError, match="recruitment_components"):
        TMGParameters(recruitment_components=1.5)
    for name in ("creep_fraction", "hysteresis", "dead_taxels", "stuck_taxels"):
        with pytest.raises(ValueError, match=name):
            TMGParameters(**{name: 1.2})
    with pytest.raises(ValueError, match="dead_taxels \\+ stuck_taxels"):
        TMGParameters(dead_taxels=0.6, stuck_taxels=0.6)
    timed = Anatomy.draw(0, 0, TMGParameters(drift_counts_per_min=1.0))
    with pytest.raises(ValueError, match="with_rate"):
        timed.frames(np.zeros(6))


# --- Effort ---------------------------------------------------------------------------

PROMPT = {"lag_s": 0.0, "response_tau_s": 0.0}


def test_effort_gain_changes_activation_not_stimulus() -> None:
    p = TMGParameters(effort_gain_sd=0.3, noise_counts=0.0, **PROMPT)
    rate = 10.0
    t = np.arange(round(SHORT.duration_s * rate)) / rate
    act = effort_activation(SHORT, t, rate, p, mechanism_seed(7, 0))
    gain = draw_effort(SHORT, p, mechanism_seed(7, 0)).gain
    plain = participant_activation(SHORT, t, rate, p)
    assert np.std(np.log(gain)) > 0
    for c in range(SHORT.n_cycles):
        mid = round((c * SHORT.cycle_s + 4.0) * rate)  # middle of the plateau
        assert plain[mid, c % 2] == pytest.approx(1.0, abs=1e-6)
        assert act[mid, c % 2] == pytest.approx(min(gain[c], 1.5), abs=1e-6)
    assert act.min() >= 0 and act.max() <= 1.5
    anat = Anatomy.draw(0, 0, p, SHORT.movements)
    on = simulate_recording(anat, SHORT, rate, 7)
    off = simulate_recording(
        Anatomy.draw(0, 0, TMGParameters(noise_counts=0.0, **PROMPT), SHORT.movements),
        SHORT,
        rate,
        7,
    )
    np.testing.assert_array_equal(on.stimulus, off.stimulus)
    assert not np.array_equal(on.frames, off.frames)


def test_timing_jitter_shifts_onsets_by_the_draws() -> None:
    p = TMGParameters(timing_jitter_s=0.4, **PROMPT)
    rate = 100.0
    t = np.arange(round(SHORT.duration_s * rate)) / rate
    root = mechanism_seed(3, 0)
    act = effort_activation(SHORT, t, rate, p, root)
    plain = participant_activation(SHORT, t, rate, p)
    onset = draw_effort(SHORT, p, root).onset_s
    assert np.std(onset) > 0.1
    for c in range(1, SHORT.n_cycles):  # cycle 0 may start before t = 0
        rows = (t > (c - 0.5) * SHORT.cycle_s) & (t < (c + 0.5) * SHORT.cycle_s)
        first = np.argmax(act[rows, c % 2] > 0.5)
        first_plain = np.argmax(plain[rows, c % 2] > 0.5)
        assert (first - first_plain) / rate == pytest.approx(onset[c], abs=1.5 / rate)


def test_ramp_shape_bends_the_ramp() -> None:
    p = TMGParameters(ramp_shape_sd=0.5, **PROMPT)
    rate = 10.0
    t = np.arange(round(SHORT.duration_s * rate)) / rate
    root = mechanism_seed(4, 0)
    act = effort_activation(SHORT, t, rate, p, root)
    gamma = draw_effort(SHORT, p, root).gamma
    assert np.std(np.log(gamma)) > 0.1
    for c in range(SHORT.n_cycles):
        half = round((c * SHORT.cycle_s + 1.0) * rate)  # mid-ramp: cue 0.5
        assert act[half, c % 2] == pytest.approx(0.5 ** gamma[c], abs=1e-9)
        plateau = round((c * SHORT.cycle_s + 4.0) * rate)
        assert act[plateau, c % 2] == 1.0


# --- Deformation and rotation -------------------------------------------------------


def test_pattern_shift_moves_the_bump_with_activation() -> None:
    for shift in (0.0, 3.0):
        anat = _quiet(pattern_shift_taxels=shift)
        low, high = _rise(anat, _one(0, 0.2)), _rise(anat, _one(0, 1.0))
        moved = _ring(_centre_around(high) - _centre_around(low))
        assert moved == pytest.approx(0.8 * shift, abs=0.15)


def test_pattern_widen_grows_the_second_moment() -> None:
    for widen in (0.0, 1.0):
        anat = _quiet(pattern_widen=widen)
        low, high = _rise(anat, _one(1, 0.2)), _rise(anat, _one(1, 1.0))
        ratio = np.sqrt(_spread_around(high) / _spread_around(low))
        assert ratio == pytest.approx((1 + widen) / (1 + 0.2 * widen), rel=0.1)


def test_recruitment_adds_sub_bumps_above_thresholds() -> None:
    off, on = _quiet(), _quiet(recruitment_components=2.0)
    th = on.deformation.thresholds
    assert th.shape == (4, 2) and th.min() > 0.2 and th.max() < 0.8
    below = _one(2, 0.15)  # below every threshold: the nominal pattern
    np.testing.assert_allclose(_rise(on, below), _rise(off, below), atol=1)
    full = _one(2, 1.0)
    extra = _rise(on, full) - _rise(off, full)
    assert extra.min() >= -1 and extra.max() > 0.1 * on.amplitudes[2]


def test_negative_loading_goes_below_baseline() -> None:
    for load in (0.0, 0.5):
        anat = _quiet(negative_loading=load)
        rise = _rise(anat, _one(0, 1.0))
        if load == 0:
            assert rise.min() >= 0
            continue
        assert rise.min() < -0.8 * load * anat.amplitudes[0]
        low = np.unravel_index(np.argmin(rise), rise.shape)[1]
        assert abs(_ring(low - anat.centres[0, 1] - 20)) <= 1.5


def test_supination_turns_the_whole_pattern() -> None:
    j_sup = MOVEMENTS.index("wrist_supination")
    for turn in (0.0, 4.0):
        anat = _quiet(MOVEMENTS, supination_taxels=turn)
        flex = _one(0, 1.0, 6)
        both = flex.copy()
        both[j_sup] = 1.0
        alone = anat.frames(both - flex)
        turned = anat.frames(both) - alone  # the flexion bump, forearm turned
        still = _rise(anat, flex)
        moved = _ring(_centre_around(turned) - _centre_around(still))
        assert moved == pytest.approx(turn, abs=0.2)
    rotating = [m == "wrist_supination" for m in MOVEMENTS]
    assert anat.deformation.rotating.tolist() == rotating
    # A movement set without supination: one movement drawn per participant.
    assert _quiet(supination_taxels=1.0).deformation.rotating.sum() == 1


# --- Non-stationarity -----------------------------------------------------------------


def test_drift_scale_is_the_parameter() -> None:
    sd, minutes, rate = 3.0, 20, 1.0
    rest = np.zeros((round(minutes * 60 * rate) + 1, 4))
    frames = _quiet(rate=rate, drift_counts_per_min=sd).frames(rest)
    change = (frames[-1] - frames[0]).ravel() / minutes  # counts per minute
    n = change.size
    stat = (n - 1) * np.var(change, ddof=1) / sd**2  # chi-square with n - 1 dof
    assert stats.chi2.ppf(1e-6, n - 1) < stat < stats.chi2.ppf(1 - 1e-6, n - 1)
    still = _quiet(rate=rate).frames(rest)
    np.testing.assert_array_equal(still[-1], still[0])


def test_creep_relaxes_a_long_plateau() -> None:
    rate, fraction = 10.0, 0.3
    plateau = np.tile(_one(0, 1.0), (600, 1))  # 60 s
    for f in (0.0, fraction):
        rise = _quiet(rate=rate, creep_fraction=f, creep_tau_s=5.0).frames(plateau)
        rise = rise - _quiet(rate=rate).frames(np.zeros(4))
        peak = np.unravel_index(np.argmax(rise[0]), (8, 40))
        start, end = rise[0][peak], rise[-1][peak]
        assert end / start == pytest.approx(1 - f, abs=0.01 + 1.0 / start)
        if f > 0:
            assert np.all(np.diff(rise[:, peak[0], peak[1]]) <= 1)


def test_hysteresis_unloading_lags_loading() -> None:
    rate = 10.0
    ramp = np.linspace(0, 1, 41)
    levels = np.concatenate([ramp, ramp[::-1][1:]])  # 4 s up, 4 s down
    act = np.outer(levels, _one(0, 1.0))
    for h in (0.0, 0.5):
        anat = _quiet(rate=rate, hysteresis=h)
        rise = anat.frames(act) - anat.frames(np.zeros(4))
        peak = np.unravel_index(np.argmax(rise[40]), (8, 40))
        up, down = rise[20][peak], rise[60][peak]  # both at activation 0.5
        assert levels[20] == levels[60] == 0.5
        if h == 0:
            assert abs(down - up) <= 1
        else:
            assert down - up > 0.1 * h * rise[40][peak]


def test_fatigue_weakens_later_repetitions() -> None:
    rate, f = 10.0, 0.2
    pulse = np.concatenate([np.ones(60), np.zeros(40)])  # 6 s on, 4 s off
    act = np.outer(np.tile(pulse, 3), _one(3, 1.0))
    for fatigue in (0.0, f):
        anat = _quiet(rate=rate, fatigue_per_min=fatigue)
        rise = anat.frames(act) - anat.frames(np.zeros(4))
        peak = np.unravel_index(np.argmax(rise[0]), (8, 40))
        first, third = rise[0][peak], rise[200][peak]  # each pulse's first frame
        expected = np.exp(-fatigue * 12.0 / 60)  # 12 s of activation before
        assert third / first == pytest.approx(expected, abs=1.0 / first)


# --- Sensor ---------------------------------------------------------------------------


def test_power_law_raises_mid_range_counts() -> None:
    e = 0.8
    a = _one(0, 0.7)
    off = _quiet().frames(a)
    on = _quiet(power_law_exponent=e).frames(a)
    mid = (off > 200) & (off < 3500)
    assert mid.sum() > 100
    assert np.all(on[mid] > off[mid])
    np.testing.assert_allclose(on, np.round(4095 * (off / 4095) ** e), atol=2)


def test_taxel_gains_scale_each_taxel() -> None:
    sd = 0.2
    a = _one(1, 0.5)
    anat = _quiet(taxel_gain_sd=sd)
    ratio = anat.frames(a) / _quiet().frames(a)
    np.testing.assert_allclose(ratio.ravel(), anat.sensor_draws.gain, rtol=0.01)
    logs = np.log(anat.sensor_draws.gain)
    stat = (logs.size - 1) * np.var(logs, ddof=1) / sd**2
    assert stats.chi2.ppf(1e-6, 319) < stat < stats.chi2.ppf(1 - 1e-6, 319)


def test_dead_taxels_read_zero_others_unchanged() -> None:
    rec = simulate_participant(0, 5.0, 1, protocol=TELEOP_PROTOCOL)
    p = TMGParameters(dead_taxels=0.05)
    dead = simulate_participant(0, 5.0, 1, p, protocol=TELEOP_PROTOCOL).frames
    flat, ref = dead.reshape(len(dead), -1), rec.frames.reshape(len(dead), -1)
    zero = np.all(flat == 0, axis=0)
    assert zero.sum() == round(0.05 * 320)
    np.testing.assert_array_equal(flat[:, ~zero], ref[:, ~zero])


def test_stuck_taxels_are_constant_others_unchanged() -> None:
    rec = simulate_participant(0, 5.0, 1, protocol=TELEOP_PROTOCOL)
    p = TMGParameters(stuck_taxels=0.1)
    stuck = simulate_participant(0, 5.0, 1, p, protocol=TELEOP_PROTOCOL).frames
    flat, ref = stuck.reshape(len(stuck), -1), rec.frames.reshape(len(stuck), -1)
    constant = np.all(flat == flat[0], axis=0)
    assert constant.sum() == round(0.1 * 320)
    assert not np.any(np.all(ref == ref[0], axis=0))
    np.testing.assert_array_equal(flat[:, ~constant], ref[:, ~constant])


def test_clipping_reaches_both_ends_of_the_range() -> None:
    for extra in ({}, {"taxel_gain_sd": 0.1}):
        loud = _quiet(amplitude_counts=2e4, negative_loading=0.5, **extra)
        frame = loud.frames(_one(0, 1.0))
        assert frame.max() == 4095 and frame.min() == 0
        assert np.all(frame == np.round(frame))


def test_pink_noise_is_correlated_in_time() -> None:
    rest = np.zeros((1200, 4))  # 60 s at 20 Hz

    def lag1(frames: np.ndarray) -> float:
        x = frames.reshape(len(frames), -1)
        x = x - x.mean(axis=0)
        return float(np.sum(x[1:] * x[:-1]) / np.sum(x * x))

    rng = np.random.default_rng(0)
    white = _quiet(noise_counts=20.0).frames(rest, rng)
    pink = _quiet(pink_noise_counts=20.0).frames(rest)
    assert lag1(white) < 0.1
    assert lag1(pink) > 0.7
    sd = (pink - pink.mean(axis=0)).std()
    assert 0.4 * 20 < sd < 1.2 * 20


def test_spikes_occur_at_the_rate() -> None:
    rate, hz, seconds = 20.0, 2.0, 300
    rest = np.zeros((round(seconds * rate), 4))
    frames = _quiet(rate=rate, spike_rate_hz=hz, spike_counts=400.0).frames(rest)
    jumps = np.diff(frames.reshape(len(frames), -1), axis=0).max(axis=1) > 50
    lam = hz / rate
    mu = (len(frames) - 1) * (1 - np.exp(-lam))  # frames with >= 1 event
    assert abs(jumps.sum() - mu) < 5 * np.sqrt(mu)
    quiet = _quiet(rate=rate, spike_counts=400.0).frames(rest)
    assert np.all(quiet == quiet[0])


def test_participant_spread_scales_each_participants_strengths_reproducibly():
    from tme.datasets.tmg import simulate_participant
    from tme.datasets.tmg.parameters import SPREAD_FIELDS

    base = TMGParameters(drift_counts_per_min=30.0, taxel_gain_sd=0.2)
    spread = replace(base, participant_spread=0.8)
    factors = []
    for participant in range(4):
        q = spread.for_participant(np.random.default_rng(participant))
        ratios = {
            name: getattr(q, name) / getattr(base, name)
            for name in SPREAD_FIELDS
            if getattr(base, name) > 0
        }
        # one factor for every strength of a participant
        assert len(set(np.round(list(ratios.values()), 12))) == 1
        factors.append(next(iter(ratios.values())))
    assert len(set(np.round(factors, 12))) == 4  # and another for each participant
    a = simulate_participant(1, 5.0, 0, spread)
    b = simulate_participant(1, 5.0, 0, spread)
    np.testing.assert_array_equal(a.frames, b.frames)
    assert not np.array_equal(a.frames, simulate_participant(1, 5.0, 0, base).frames)
    # off: the same recording as without the field
    np.testing.assert_array_equal(
        simulate_participant(1, 5.0, 0, replace(base, participant_spread=0.0)).frames,
        simulate_participant(1, 5.0, 0, base).frames,
    )


def test_participant_spread_scales_the_odds_of_fractions_never_reaching_one():
    # A linear scale capped at 1 once made every taxel of a participant dead; the
    # odds of a fraction are scaled instead, so it stays below 1 and keeps the
    # dead:stuck ratio, and a small fraction still scales almost linearly.
    base = TMGParameters(
        dead_taxels=0.3, stuck_taxels=0.15, hysteresis=0.5, drift_counts_per_min=1.0
    )
    spread = replace(base, participant_spread=3.0)
    seen_large = False
    for participant in range(40):
        q = spread.for_participant(np.random.default_rng(participant))
        factor = q.drift_counts_per_min / base.drift_counts_per_min
        seen_large |= factor > 10
        broken = q.dead_taxels + q.stuck_taxels
        assert 0 < broken < 1 and 0 < q.hysteresis < 1
        assert q.dead_taxels / q.stuck_taxels == pytest.approx(2.0, rel=1e-12)
        odds = broken / (1 - broken)
        assert odds == pytest.approx(factor * 0.45 / 0.55, rel=1e-9)
    assert seen_large  # the draw did reach factors that a cap would have clipped
    small = TMGParameters(dead_taxels=1e-4, drift_counts_per_min=1.0)
    q = replace(small, participant_spread=0.5).for_participant(np.random.default_rng(1))
    assert q.dead_taxels == pytest.approx(1e-4 * q.drift_counts_per_min, rel=1e-3)
