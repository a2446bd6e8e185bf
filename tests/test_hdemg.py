"""The recorded HD-EMG data set: the OTBiolab reader, the RMS windows, the download's
checks, and the five-method run on a synthetic export of the same layout (the real
file is fetched from PyPI only by ``tme reproduce hdemg``, not by the tests)."""

from __future__ import annotations

import subprocess

import numpy as np
import pytest
from scipy.io import savemat
from tme.cli import main
from tme.datasets import hdemg
from tme.datasets.hdemg import HdEmgRecording, load_otb_mat, rms_windows
from tme.experiments.hdemg import (
    HdemgSettings,
    run_hdemg,
    split_halves,
    split_recording,
)

RATE = 2048.0


def synthetic_export(path, n_channels=6, seconds=8.0, seed=0) -> np.ndarray:
    """An OTBiolab-like .mat: EMG whose amplitude follows a trapezoid force, plus
    a decomposition column that the reader must skip; returns the force."""
    rng = np.random.default_rng(seed)
    n = int(seconds * RATE)
    t = np.arange(n) / RATE
    force = 25 * np.clip(np.minimum(t, seconds - t) / (seconds / 3), 0, 1)
    gains = rng.uniform(0.5, 2.0, n_channels)
    emg = rng.normal(size=(n, n_channels)) * (5 + gains * force[:, None])
    names = [f"Muscle - GR08MM1305 ({i + 1})[uV]" for i in range(n_channels)]
    names += ["Decomposition of Muscle (1)[a.u]", "acquired data[ %(MVC)]"]
    data = np.column_stack([emg, np.zeros(n), force])
    description = np.empty((len(names), 1), dtype=object)
    for i, name in enumerate(names):
        description[i, 0] = np.array([name])
    cell = np.empty((1, 1), dtype=object)
    cell[0, 0] = data
    savemat(
        path,
        {
            "Data": cell,
            "Description": description,
            "SamplingFrequency": np.array([[RATE]]),
        },
    )
    return force


def test_the_reader_takes_the_uv_columns_and_the_force(tmp_path):
    force = synthetic_export(tmp_path / "a.mat")
    rec = load_otb_mat(tmp_path / "a.mat")
    assert rec.emg.shape == (len(force), 6)
    np.testing.assert_array_equal(rec.force, force)
    assert rec.rate_hz == RATE
    assert all(c.endswith("[uV]") for c in rec.channels)
    assert load_otb_mat((tmp_path / "a.mat").read_bytes()).emg.shape == rec.emg.shape


def test_the_reader_refuses_what_is_not_an_export(tmp_path):
    savemat(tmp_path / "b.mat", {"x": np.zeros(3)})
    with pytest.raises(ValueError, match="missing"):
        load_otb_mat(tmp_path / "b.mat")
    force = synthetic_export(tmp_path / "c.mat")
    content = {
        "Data": np.column_stack([np.full((len(force), 2), np.nan), force]),
        "Description": np.array(
            [[np.array(["a[uV]"])], [np.array(["b[uV]"])], [np.array(["force"])]],
            dtype=object,
        ),
        "SamplingFrequency": np.array([[RATE]]),
    }
    savemat(tmp_path / "d.mat", content)
    with pytest.raises(ValueError, match="one 'acquired data"):
        load_otb_mat(tmp_path / "d.mat")


def test_rms_windows_are_causal_rms_of_band_passed_quarters():
    rng = np.random.default_rng(1)
    n = 4096
    t = np.arange(n) / RATE
    # 96 Hz: exactly 3 periods in a 64-sample quarter at 2048 Hz
    emg = np.stack([3 * np.sin(2 * np.pi * 96 * t), rng.normal(size=n)], axis=1)
    rec = HdEmgRecording(emg, np.linspace(0, 50, n), RATE, ("a", "b"))
    X, y, start, end = rms_windows(rec, window=256, hop=128, quarters=4)
    assert X.shape == ((n - 256) // 128 + 1, 4, 2)
    # The sine passes the 20-500 Hz band: RMS amplitude / sqrt(2) once the filter
    # has settled. Butterworth of order 4 per edge: the gain at 96 Hz is 1 within
    # (20/96)^8 + (96/500)^8 < 1e-5; the start-up transient decays within ~0.1 s.
    np.testing.assert_allclose(X[8:, :, 0], 3 / np.sqrt(2), rtol=1e-4)
    np.testing.assert_array_equal(y, rec.force[(end * RATE).round().astype(int)] / 100)
    np.testing.assert_array_equal((end - start) * RATE, 255)  # first to last sample
    # causal: changing the last second changes no window that ends before it
    later = emg.copy()
    later[n - 2048 :] *= 10
    X2, _, _, _ = rms_windows(HdEmgRecording(later, rec.force, RATE, ("a", "b")))
    before = end < (n - 2048) / RATE
    np.testing.assert_array_equal(X2[before], X[before])
    assert not np.array_equal(X2[~before], X[~before])


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"window": 250}, "multiple of quarters"),
        ({"quarters": 0}, "multiple of quarters"),
        ({"hop": 0}, "hop >= 1"),
        ({"band_hz": (20.0, 1500.0)}, "half the rate"),
        ({"band_hz": (0.0, 100.0)}, "0 < low"),
    ],
)
def test_rms_windows_refuse_bad_settings(kwargs, match):
    rec = HdEmgRecording(np.zeros((4096, 2)), np.zeros(4096), RATE, ("a", "b"))
    with pytest.raises(ValueError, match=match):
        rms_windows(rec, **kwargs)


def test_the_halves_do_not_overlap():
    start = np.arange(0.0, 10.0, 0.0625)
    end = start + 0.125
    X, y = np.arange(len(start)), np.arange(len(start))
    Xtr, _, Xte, _ = split_halves(X, y, end, start)
    assert end[Xtr].max() < start[Xte].min()
    # only the windows across the middle are dropped
    middle = 0.5 * (start.min() + end.max())
    dropped = np.setdiff1d(X, np.concatenate([Xtr, Xte]))
    assert len(dropped) >= 1
    assert np.all((start[dropped] < middle) & (end[dropped] >= middle))


def test_a_cached_file_with_another_digest_is_refused(tmp_path):
    (tmp_path / "otb_testfile.mat").write_bytes(b"not the recording")
    with pytest.raises(ValueError, match="expected SHA-256 060bca28"):
        hdemg.fetch_openhdemg(tmp_path)
    assert (tmp_path / "otb_testfile.mat").read_bytes() == b"not the recording"


def test_a_failed_download_names_the_command(tmp_path, monkeypatch):
    def fail(*args, **kwargs):
        return subprocess.CompletedProcess(args, 1, "", "ERROR: no network\n")

    monkeypatch.setattr(hdemg.subprocess, "run", fail)
    with pytest.raises(OSError, match=r"pip download .*openhdemg==0\.1\.2.*no network"):
        hdemg.fetch_openhdemg(tmp_path / "cache")
    assert not (tmp_path / "cache").exists()


def test_the_five_methods_run_on_an_export_and_beat_the_mean(tmp_path, capsys):
    synthetic_export(tmp_path / "e.mat", seconds=6.0)
    settings = HdemgSettings(
        recording=str(tmp_path / "e.mat"),
        tme_ranks=((1, 1), (1, 2)),
        trr_ranks=(1, 2),
    )
    result = run_hdemg(settings)
    assert [r["method"] for r in result.rows] == ["RR", "ME", "GP", "TRR", "TME"]
    spread = float(np.std(result.y_test))
    for row in result.rows:
        # the force is in the EMG's amplitude: every method explains most of it
        assert row["test_rmse"] < 0.5 * spread, row
    assert main(["reproduce", "hdemg", "--recording", str(tmp_path / "e.mat"),
                 "--out", str(tmp_path / "out")]) == 0  # fmt: skip
    out = capsys.readouterr().out
    assert "| TME |" in out and "smoke test" in out
    assert (tmp_path / "out" / "hdemg.csv").read_text().startswith("method,")


def test_the_recording_splits_as_the_protocol_says():
    # the openhdemg file's length: 519 windows of 256, hop 128; the middle of the
    # 66,560 samples falls inside window 259 only (samples 33152-33407)
    n = 66_560
    rec = HdEmgRecording(np.ones((n, 2)), np.linspace(0, 25, n), RATE, ("a", "b"))
    Xtr, ytr, Xte, yte = split_recording(rec)
    assert (len(Xtr), len(Xte)) == (259, 259)
    # training ends before the middle sample, test starts after it
    assert ytr.max() < 25 * 0.5 / 100 < yte.min()
