"""Tests of the tactile-myography data layer: simulator, preprocessing, file format."""

from __future__ import annotations

import dataclasses
import doctest
import importlib
import json
import pkgutil
from pathlib import Path

import numpy as np
import pytest
from _tolerance import assert_within, gamma, lowpass_bound
from tme.datasets import recordings, tmg
from tme.datasets.recordings import load_recording, save_recording
from tme.datasets.tmg import (
    CYCLE_S,
    MOVEMENTS,
    PHASES,
    Recording,
    TMGParameters,
    preprocess,
    simulate_participant,
    simulate_study,
    train_test_split,
)

RATE = 20.0
N_CYCLES = 18


@pytest.fixture(scope="module")
def rec() -> Recording:
    return simulate_participant(0, rate_hz=RATE, random_state=7)


def _quiet(**changes: float) -> TMGParameters:
    """Parameters without sensor noise (deterministic physics), with changes."""
    return TMGParameters(**{"noise_counts": 0.0, **changes})


def _peak_taxel(recording: Recording, m: int) -> tuple[int, int]:
    """Taxel where movement m's activation raises the pressure most."""
    act = (recording.phase == "activation") & (recording.movement == m)
    rest = recording.phase == "relaxation"
    diff = recording.frames[act].mean(axis=0) - recording.frames[rest].mean(axis=0)
    row, col = np.unravel_index(int(np.argmax(diff)), diff.shape)
    return int(row), int(col)


# ------------------------------------------------------------------ docstrings


def test_docstring_examples_run() -> None:
    modules = [
        importlib.import_module(f"{tmg.__name__}.{info.name}")
        for info in pkgutil.iter_modules(tmg.__path__)
    ]
    results = [
        doctest.testmod(module, optionflags=doctest.ELLIPSIS)
        for module in [*modules, recordings]
    ]
    assert sum(r.failed for r in results) == 0
    assert results[-1].attempted >= 5  # recordings
    assert sum(r.attempted for r in results[:-1]) >= 65  # the tmg package


# ------------------------------------------------------------------ simulator


def test_shapes_dtypes_and_12_bit_range(rec: Recording) -> None:
    n = round(N_CYCLES * CYCLE_S * RATE)
    assert len(rec) == n == 7200
    assert rec.frames.shape == (n, 8, 40) and rec.frames.dtype == np.float64
    assert rec.stimulus.shape == (n, 6) and rec.stimulus.dtype == np.float64
    assert rec.phase.shape == (n,) and rec.movement.shape == (n,)
    assert rec.movement.dtype == np.int64
    assert rec.participant == 0 and rec.rate_hz == RATE
    np.testing.assert_array_equal(rec.timestamps, np.arange(n) / RATE)
    # Raw frames are quantised 12-bit counts.
    assert np.all(rec.frames == np.round(rec.frames))
    assert rec.frames.min() >= 0 and rec.frames.max() <= 4095
    # ... and carry signal: activation raises pressure well above the noise.
    assert rec.frames.std(axis=0).max() > 100


def test_quantisation_clips_to_12_bits() -> None:
    loud = simulate_participant(
        0, rate_hz=2.0, random_state=0, parameters=TMGParameters(amplitude_counts=1e4)
    )
    assert loud.frames.max() == 4095
    assert loud.frames.min() >= 0


def test_phases_and_durations_per_cycle(rec: Recording) -> None:
    cycle = (rec.timestamps // CYCLE_S).astype(int)
    assert cycle.max() == N_CYCLES - 1
    for c in range(N_CYCLES):
        labels = rec.phase[cycle == c]
        # Runs of equal labels, in order.
        starts = np.flatnonzero(np.r_[True, labels[1:] != labels[:-1]])
        runs = list(labels[starts])
        lengths = np.diff(np.r_[starts, labels.size]) / RATE
        assert runs == ["transition", "activation", "transition", "relaxation"]
        np.testing.assert_allclose(lengths, [5.0, 6.0, 5.0, 4.0])
        # Six movements in order, the sequence repeated 3 times.
        assert set(rec.movement[cycle == c].tolist()) == {c % 6}
    assert set(rec.phase.tolist()) == set(PHASES)


def test_stimulus_matches_phases(rec: Recording) -> None:
    s = rec.stimulus
    assert s.min() >= 0 and s.max() <= 1
    own = s[np.arange(len(rec)), rec.movement]
    others = s.sum(axis=1) - own
    np.testing.assert_array_equal(others, 0.0)
    np.testing.assert_array_equal(own[rec.phase == "activation"], 1.0)
    np.testing.assert_array_equal(own[rec.phase == "relaxation"], 0.0)
    trans = own[rec.phase == "transition"]
    assert trans.min() == 0 and trans.max() == 1  # the ramps start at 0 and 1
    assert np.mean((trans > 0) & (trans < 1)) > 0.9
    # Ramp up then down in each cycle, monotone, crossing 0.5 at mid-ramp.
    first = own[: round(CYCLE_S * RATE)]
    t = rec.timestamps[: first.size]
    up, down = t < 5, (t >= 11) & (t < 16)
    assert np.all(np.diff(first[up]) > 0) and np.all(np.diff(first[down]) < 0)
    np.testing.assert_allclose(np.interp(2.5, t, first), 0.5, atol=1e-12)


def test_reproducible_with_random_state() -> None:
    a = simulate_participant(2, rate_hz=5.0, random_state=11)
    b = simulate_participant(2, rate_hz=5.0, random_state=11)
    c = simulate_participant(2, rate_hz=5.0, random_state=12)
    assert a == b
    assert not np.array_equal(a.frames, c.frames)
    study = simulate_study(3, rate_hz=5.0, random_state=11)
    assert [r.participant for r in study] == [0, 1, 2]
    assert study[2] == a


def test_participants_differ() -> None:
    p0, p1 = simulate_study(2, rate_hz=5.0, random_state=3, parameters=_quiet())
    # Same protocol, different anatomy: patterns sit at other taxels.
    np.testing.assert_array_equal(p0.stimulus, p1.stimulus)
    peaks0 = [_peak_taxel(p0, m) for m in range(6)]
    peaks1 = [_peak_taxel(p1, m) for m in range(6)]
    assert peaks0 != peaks1
    assert np.abs(p0.frames - p1.frames).mean() > 50


def test_bumps_wrap_around_the_forearm() -> None:
    bump = tmg.torus_bumps(np.array([[3.0, 39.5]]), np.array([2.0]))[0]
    # Columns 39 and 0 are equally close to the centre 39.5.
    np.testing.assert_allclose(bump[:, 39], bump[:, 0])
    assert bump[3, 0] > 0.9 and bump[3, 20] < 1e-6


def test_participant_lags_behind_stimulus() -> None:
    kw = {"participant": 1, "rate_hz": RATE, "random_state": 5}
    prompt = simulate_participant(
        **kw, parameters=_quiet(lag_s=0.0, response_tau_s=0.0)
    )
    lagged = simulate_participant(**kw, parameters=_quiet())
    row, col = _peak_taxel(prompt, 0)
    p, q = prompt.frames[:, row, col], lagged.frames[:, row, col]
    # Same anatomy and draws, only the lag differs: the crossing of half the
    # response comes later by about the delay plus the time constant.
    half = 0.5 * (p.min() + p.max())
    t = prompt.timestamps
    t_prompt, t_lagged = t[np.argmax(p > half)], t[np.argmax(q > half)]
    delay = TMGParameters().lag_s + TMGParameters().response_tau_s
    assert 0.5 * delay <= t_lagged - t_prompt <= 1.5 * delay
    # Cross-correlation with the stimulus peaks at a positive lag.
    s = lagged.stimulus[:, 0] - lagged.stimulus[:, 0].mean()
    x = q - q.mean()
    shifts = np.arange(0, round(3 * RATE))
    xc = [np.dot(s[: s.size - k], x[k:]) for k in shifts]
    assert shifts[int(np.argmax(xc))] > 0


def test_crosstalk_present() -> None:
    kw = {"participant": 0, "rate_hz": 5.0, "random_state": 9}
    clean = simulate_participant(**kw, parameters=_quiet(crosstalk=0.0))
    mixed = simulate_participant(**kw, parameters=_quiet())
    peaks = [_peak_taxel(clean, m) for m in range(6)]
    act = clean.phase == "activation"
    for m in range(6):
        rows = act & (clean.movement == m)
        for j, (r, c) in enumerate(peaks):
            if j == m:
                continue
            # Movement m also presses at pattern j's peak, beyond the overlap
            # of the bumps that exists without crosstalk.
            gain = mixed.frames[rows, r, c].mean() - clean.frames[rows, r, c].mean()
            assert gain > 20
    # At rest (once the last movement has decayed) crosstalk changes nothing.
    rest = (clean.phase == "relaxation") & (clean.timestamps % CYCLE_S >= 18)
    assert np.abs(mixed.frames[rest] - clean.frames[rest]).max() <= 1


def test_saturating_response() -> None:
    kw = {"participant": 0, "rate_hz": RATE, "random_state": 4}
    quiet = _quiet(lag_s=0.0, response_tau_s=0.0, crosstalk=0.0)
    sat = simulate_participant(**kw, parameters=quiet)
    lin = simulate_participant(
        **kw, parameters=dataclasses.replace(quiet, saturation=0.0)
    )
    row, col = _peak_taxel(lin, 0)
    mid = np.argmin(np.abs(lin.timestamps - 2.5))  # stimulus 0.5 on the first ramp
    base = lin.frames[0, row, col]
    full = lin.frames[round(8 * RATE), row, col] - base
    # Linear: half the pressure at half the stimulus; tanh(2x)/tanh(2): ~0.79.
    lin_frac = (lin.frames[mid, row, col] - base) / full
    sat_frac = (sat.frames[mid, row, col] - base) / full
    assert abs(lin_frac - 0.5) < 0.02
    assert abs(sat_frac - np.tanh(1.0) / np.tanh(2.0)) < 0.02


def test_session_shift_between_repetitions() -> None:
    kw = {"participant": 0, "rate_hz": 5.0, "random_state": 2}
    still = simulate_participant(**kw, parameters=_quiet(session_shift=0.0))
    moved = simulate_participant(**kw, parameters=_quiet(session_shift=1.0))
    act = still.phase == "activation"
    per_rep = np.split(np.flatnonzero(act & (still.movement == 0)), 3)
    # Without shifts the three repetitions press identically; with shifts not.
    for a, b in [(0, 1), (1, 2)]:
        same = still.frames[per_rep[a]].mean(0) - still.frames[per_rep[b]].mean(0)
        diff = moved.frames[per_rep[a]].mean(0) - moved.frames[per_rep[b]].mean(0)
        assert np.abs(same).max() <= 1.0
        assert np.abs(diff).max() > 20


def test_simulator_rejects_bad_arguments() -> None:
    with pytest.raises(ValueError, match="participant"):
        simulate_participant(-1)
    with pytest.raises(ValueError, match="rate_hz"):
        simulate_participant(0, rate_hz=0.0)
    with pytest.raises(ValueError, match="n_participants"):
        simulate_study(0)
    with pytest.raises(ValueError, match="crosstalk"):
        TMGParameters(crosstalk=-0.1)
    with pytest.raises(ValueError, match="pattern_width"):
        TMGParameters(pattern_width=0.0)


def test_simulation_is_fast() -> None:
    import time

    start = time.perf_counter()
    simulate_participant(0, rate_hz=RATE, random_state=0)
    assert time.perf_counter() - start < 1.0


# ------------------------------------------------------------------ preprocessing


def _constant_recording(values: np.ndarray, rate: float) -> Recording:
    n = values.size
    frames = np.broadcast_to(values[:, None, None], (n, 8, 40)).copy()
    return Recording(
        frames=frames,
        timestamps=np.arange(n) / rate,
        stimulus=np.zeros((n, 6)),
        phase=np.full(n, "relaxation"),
        movement=np.zeros(n, dtype=np.int64),
        rate_hz=rate,
    )


@pytest.mark.parametrize("rate", [20.0, 50.0])
def test_lowpass_step_response_is_first_order_1hz(rate: float) -> None:
    t_step = 2.0
    t = np.arange(round(8 * rate)) / rate
    step = _constant_recording(np.where(t >= t_step, 1000.0, 0.0), rate)
    y = preprocess(step, center=False)[:, 3, 17] / 1000.0
    np.testing.assert_array_equal(y[t < t_step], 0.0)
    after = t >= t_step
    n = np.arange(after.sum())
    # Analytic step response of the bilinear (prewarped) discretisation of
    # 1 / (1 + s / (2 pi fc)): y[n] = 1 - (1 - g) p**n, g = k / (1 + k),
    # p = (1 - k) / (1 + k), k = tan(pi fc / fs).
    k = np.tan(np.pi * 1.0 / rate)
    g, p = k / (1 + k), (1 - k) / (1 + k)
    # lfilter's recursion against the closed form: lowpass_bound (on the unit step;
    # the x1000 and /1000 are two more roundings) plus the closed form's own: p**n
    # (pow within a few ulps) and 3 more, of numbers <= 1
    x = np.where(t >= t_step, 1.0, 0.0)
    tol = lowpass_bound(g, -p, x, y) + gamma(2) + gamma(8)
    np.testing.assert_allclose(y[after], 1 - (1 - g) * p**n, rtol=0, atol=tol)
    # It follows the continuous response 1 - exp(-2 pi fc t) up to the half
    # sample of the trapezoidal rule.
    continuous = 1 - np.exp(-2 * np.pi * 1.0 * (n + 0.5) / rate)
    np.testing.assert_allclose(y[after], continuous, rtol=0, atol=0.01)
    # Time constant 1 / (2 pi) s: 63 % reached after about 0.16 s.
    t63 = t[after][np.argmax(y[after] >= 1 - np.exp(-1))] - t_step
    assert abs(t63 - 1 / (2 * np.pi)) <= 1.0 / rate


def test_lowpass_gain_at_cutoff_is_3db() -> None:
    rate = 50.0
    t = np.arange(round(20 * rate)) / rate
    sine = _constant_recording(1000.0 * np.sin(2 * np.pi * 1.0 * t), rate)
    y = preprocess(sine, center=False)[:, 0, 0]
    steady = y[t >= 10]
    amplitude = 0.5 * (steady.max() - steady.min()) / 1000.0
    assert abs(amplitude - 1 / np.sqrt(2)) < 0.01


def test_preprocess_centres_and_options(rec: Recording) -> None:
    x = preprocess(rec)
    filtered = preprocess(rec, center=False)
    # a mean of n centred values (filtered - its mean, both n-term sums): within
    # gamma(2n + 2) of mean |filtered| + |its mean| <= 2 mean |filtered|, per taxel
    tol = gamma(2 * len(x) + 2) * 2 * np.abs(filtered).mean(axis=0)
    assert_within(x.mean(axis=0), 0.0, tol, "mean")
    raw = preprocess(rec, cutoff_hz=None, center=False)
    np.testing.assert_array_equal(raw, rec.frames)
    # the same filter, and a mean of n terms in another order at most
    assert_within(x, filtered - filtered.mean(axis=0), tol, "centred")
    # Smoother than the raw frames: the filter removes the sensor noise.
    assert (
        np.abs(np.diff(filtered, axis=0)).mean() < np.abs(np.diff(raw, axis=0)).mean()
    )
    with pytest.raises(ValueError, match="cutoff_hz"):
        preprocess(rec, cutoff_hz=RATE)


def test_train_test_split_phase_membership(rec: Recording) -> None:
    X_tr, Y_tr, lab, X_te, Y_te = train_test_split(rec)
    x = preprocess(rec)
    train = np.isin(rec.phase, ["activation", "relaxation"])
    np.testing.assert_array_equal(X_tr, x[train])
    np.testing.assert_array_equal(X_te, x[rec.phase == "transition"])
    np.testing.assert_array_equal(Y_tr, rec.stimulus[train])
    np.testing.assert_array_equal(Y_te, rec.stimulus[~train])
    np.testing.assert_array_equal(lab, rec.movement[train])
    assert len(X_tr) + len(X_te) == len(rec)
    assert len(X_tr) == len(X_te) == N_CYCLES * 10 * RATE
    assert set(np.unique(Y_tr).tolist()) == {0.0, 1.0}
    assert np.any((Y_te > 0) & (Y_te < 1))


def test_recording_validates_shapes(rec: Recording) -> None:
    with pytest.raises(ValueError, match="stimulus must have shape"):
        dataclasses.replace(rec, stimulus=rec.stimulus[:, :5])
    with pytest.raises(ValueError, match="phase labels"):
        dataclasses.replace(rec, phase=np.full(len(rec), "rest"))
    with pytest.raises(ValueError, match="strictly increasing"):
        dataclasses.replace(rec, timestamps=np.zeros(len(rec)))


# ------------------------------------------------------------------ files


@pytest.fixture(scope="module")
def small() -> Recording:
    full = simulate_participant(5, rate_hz=2.0, random_state=1)
    keep = slice(0, 60)
    return Recording(
        frames=full.frames[keep],
        timestamps=full.timestamps[keep],
        stimulus=full.stimulus[keep],
        phase=full.phase[keep],
        movement=full.movement[keep],
        participant=full.participant,
        rate_hz=full.rate_hz,
    )


@pytest.mark.parametrize("fmt", ["csv", "npy"])
def test_round_trip(small: Recording, tmp_path: Path, fmt: str) -> None:
    folder = save_recording(small, tmp_path / "p05", frames_format=fmt)
    back = load_recording(folder)
    assert back == small
    assert back.frames.shape == (60, 8, 40)
    other = {"csv": "tmg.npy", "npy": "tmg.csv"}[fmt]
    assert not (folder / other).exists()


def test_round_trip_preprocessed_floats(small: Recording, tmp_path: Path) -> None:
    # Arbitrary floats (e.g. a lab's filtered data) survive the CSV exactly.
    floats = dataclasses.replace(small, frames=preprocess(small, cutoff_hz=0.5))
    assert load_recording(save_recording(floats, tmp_path)) == floats


def test_csv_taxel_order_matches_frame_layout(small: Recording, tmp_path: Path) -> None:
    save_recording(small, tmp_path)
    lines = (tmp_path / "tmg.csv").read_text().splitlines()
    header = lines[0].split(",")
    assert header[0] == "time_s" and len(header) == 321
    assert header[1:4] == ["r0c00", "r0c01", "r0c02"]
    assert header[41] == "r1c00" and header[-1] == "r7c39"
    row = np.array(lines[1].split(","), dtype=float)
    assert row[1 + 2 * 40 + 7] == small.frames[0, 2, 7]


def test_npy_frames_may_be_3d(small: Recording, tmp_path: Path) -> None:
    save_recording(small, tmp_path, frames_format="npy")
    np.save(tmp_path / "tmg.npy", small.frames.astype(np.uint16))
    assert load_recording(tmp_path) == small


def _written(small: Recording, tmp_path: Path) -> Path:
    return save_recording(small, tmp_path / "rec")


def _edit(file: Path, line: int, column: int, value: str) -> None:
    lines = file.read_text().splitlines()
    cells = lines[line].split(",")
    cells[column] = value
    lines[line] = ",".join(cells)
    file.write_text("\n".join(lines) + "\n")


@pytest.mark.parametrize(
    "name", ["recording.json", "tmg.csv", "stimulus.csv", "phases.csv"]
)
def test_missing_file(small: Recording, tmp_path: Path, name: str) -> None:
    folder = _written(small, tmp_path)
    (folder / name).unlink()
    with pytest.raises(FileNotFoundError, match=name):
        load_recording(folder)


def test_missing_directory(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="nowhere"):
        load_recording(tmp_path / "nowhere")


def test_both_frame_files(small: Recording, tmp_path: Path) -> None:
    folder = _written(small, tmp_path)
    np.save(folder / "tmg.npy", small.frames)
    with pytest.raises(ValueError, match="found both"):
        load_recording(folder)


def test_wrong_column_count_in_header(small: Recording, tmp_path: Path) -> None:
    folder = _written(small, tmp_path)
    file = folder / "tmg.csv"
    lines = file.read_text().splitlines()
    file.write_text("\n".join(",".join(ln.split(",")[:-1]) for ln in lines) + "\n")
    with pytest.raises(ValueError, match=r"tmg\.csv.*expected 321 columns.*found 320"):
        load_recording(folder)


def test_wrong_column_count_in_a_row(small: Recording, tmp_path: Path) -> None:
    folder = _written(small, tmp_path)
    file = folder / "stimulus.csv"
    lines = file.read_text().splitlines()
    lines[4] += ",0.5"
    file.write_text("\n".join(lines) + "\n")
    with pytest.raises(ValueError, match=r"stimulus\.csv: line 5: expected 7.*found 8"):
        load_recording(folder)


@pytest.mark.parametrize(
    ("name", "line", "column", "value", "match"),
    [
        ("tmg.csv", 0, 3, "r0c2", r"column 4 should be 'r0c02'; found 'r0c2'"),
        ("tmg.csv", 3, 10, "high", r"tmg\.csv: line 4: .*number.*'high'"),
        ("tmg.csv", 3, 10, "nan", r"tmg\.csv: line 4: expected finite"),
        # last sample (line 61), was 29.5
        (
            "phases.csv",
            60,
            0,
            "29.75",
            r"phases\.csv: line 61: time_s 29\.75 disagrees",
        ),
        ("phases.csv", 8, 1, "rest", r"phases\.csv: line 9: phase .*found 'rest'"),
        ("phases.csv", 2, 2, "6", r"phases\.csv: line 3: movement.*'6'"),
        ("stimulus.csv", 2, 1, "1.5", r"stimulus\.csv: line 3: stimulus must be"),
    ],
    ids=[
        "wrong_column_name",
        "not_a_number",
        "not_finite",
        "timestamps_disagree",
        "unknown_phase_label",
        "movement_out_of_range",
        "stimulus_out_of_range",
    ],
)
def test_a_bad_cell_is_refused(
    small: Recording,
    tmp_path: Path,
    name: str,
    line: int,
    column: int,
    value: str,
    match: str,
) -> None:
    folder = _written(small, tmp_path)
    _edit(folder / name, line, column, value)
    with pytest.raises(ValueError, match=match):
        load_recording(folder)


def test_stimulus_columns_name_the_movements(small: Recording, tmp_path: Path) -> None:
    folder = _written(small, tmp_path)
    _edit(folder / "stimulus.csv", 0, 3, "supination")
    names = load_recording(folder).movements
    assert names == (*small.movements[:2], "supination", *small.movements[3:])


@pytest.mark.parametrize("name", ["tmg.csv", "stimulus.csv", "phases.csv"])
def test_non_monotonic_timestamps(small: Recording, tmp_path: Path, name: str) -> None:
    folder = _written(small, tmp_path)
    _edit(folder / name, 6, 0, "0.0")
    with pytest.raises(ValueError, match=rf"{name}: time_s must be strictly"):
        load_recording(folder)


def test_lengths_disagree(small: Recording, tmp_path: Path) -> None:
    folder = _written(small, tmp_path)
    file = folder / "phases.csv"
    file.write_text("\n".join(file.read_text().splitlines()[:-1]) + "\n")
    with pytest.raises(ValueError, match=r"same number of rows.*phases\.csv: 59"):
        load_recording(folder)


def test_npy_wrong_shape(small: Recording, tmp_path: Path) -> None:
    folder = save_recording(small, tmp_path, frames_format="npy")
    np.save(folder / "tmg.npy", np.zeros((60, 300)))
    with pytest.raises(
        ValueError, match=r"tmg\.npy: expected shape.*found \(60, 300\)"
    ):
        load_recording(folder)
    np.save(folder / "tmg.npy", np.zeros((59, 320)))
    with pytest.raises(ValueError, match=r"tmg\.npy: 59"):
        load_recording(folder)


def test_bad_metadata(small: Recording, tmp_path: Path) -> None:
    folder = _written(small, tmp_path)
    meta = folder / "recording.json"
    meta.write_text(json.dumps({"participant": 1}))
    with pytest.raises(ValueError, match=r"recording\.json: expected the keys"):
        load_recording(folder)
    meta.write_text(json.dumps({"participant": 1, "rate_hz": -2}))
    with pytest.raises(ValueError, match=r"recording\.json: rate_hz"):
        load_recording(folder)
    meta.write_text("{participant")
    with pytest.raises(ValueError, match=r"recording\.json: expected a JSON"):
        load_recording(folder)


def test_movements_are_the_papers_six() -> None:
    assert len(MOVEMENTS) == 6
    assert MOVEMENTS[0] == "wrist_flexion" and MOVEMENTS[-1] == "little_finger_flexion"


@pytest.mark.parametrize("frames_format", ["csv", "npy"])
def test_teleop_recording_round_trip(tmp_path: Path, frames_format: str) -> None:
    rec = simulate_participant(2, 2.0, 0, protocol=tmg.TELEOP_PROTOCOL)
    folder = save_recording(rec, tmp_path, frames_format=frames_format)
    header = (folder / "stimulus.csv").read_text().splitlines()[0].split(",")
    assert header == ["time_s", *tmg.TELEOP_MOVEMENTS]
    back = load_recording(folder)
    assert back == rec and back.movements == tmg.TELEOP_MOVEMENTS


@pytest.mark.parametrize(
    ("header", "message"),
    [
        ("t,a,b", "header column 1 should be 'time_s'; found 't'"),
        ("time_s", "one named column per movement"),
        ("time_s,a,a", r"distinct and non-empty; found \['a', 'a'\]"),
        ("time_s,a,", r"distinct and non-empty; found \['a', ''\]"),
    ],
)
def test_bad_stimulus_header(
    small: Recording, tmp_path: Path, header: str, message: str
) -> None:
    folder = _written(small, tmp_path)
    file = folder / "stimulus.csv"
    lines = file.read_text().splitlines()
    file.write_text("\n".join([header, *lines[1:]]) + "\n")
    with pytest.raises(ValueError, match=message):
        load_recording(folder)
