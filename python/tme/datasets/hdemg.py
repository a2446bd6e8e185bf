"""A recorded HD-EMG data set from the package registries: the test recording that
the openhdemg wheel ships (64 channels over the vastus lateralis and the force, one
subject, one contraction; docs/data.md, "Recorded HD-EMG"), its reader and its
preprocessing into (time x channel) RMS matrices.

The file is not part of tme: :func:`fetch_openhdemg` downloads the wheel from PyPI
with ``pip download`` and checks the file's SHA-256 before keeping it.
"""

from __future__ import annotations

import hashlib
import io
import os
import subprocess
import sys
import tempfile
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ..files import write_atomic

__all__ = [
    "OPENHDEMG_SHA256",
    "OPENHDEMG_VERSION",
    "HdEmgRecording",
    "fetch_openhdemg",
    "load_otb_mat",
    "rms_windows",
]

#: The openhdemg release whose wheel holds the file, and where in the wheel.
OPENHDEMG_VERSION = "0.1.2"
OPENHDEMG_MEMBER = "openhdemg/library/decomposed_test_files/otb_testfile.mat"
#: SHA-256 of that file, as downloaded on 2026-12-21.
OPENHDEMG_SHA256 = "060bca2886c1393e74ad69b7f4af1fa8e7a271e359fb247768d73f8daa0fc84e"
#: The force column's description in the file.
FORCE_COLUMN = "acquired data[ %(MVC)]"


@dataclass(frozen=True)
class HdEmgRecording:
    """One recording: EMG channels and the force.

    Attributes
    ----------
    emg : ndarray of shape (n_samples, n_channels)
        Monopolar EMG in microvolts.
    force : ndarray of shape (n_samples,)
        Force in % of the maximal voluntary contraction.
    rate_hz : float
    channels : tuple of str
        The file's description of each EMG column.
    """

    emg: NDArray[np.float64]
    force: NDArray[np.float64]
    rate_hz: float
    channels: tuple[str, ...]


def _cache_dir(cache_dir: str | os.PathLike[str] | None) -> Path:
    if cache_dir is not None:
        return Path(cache_dir)
    root = os.environ.get("TME_DATA") or Path.home() / ".cache" / "tme"
    return Path(root) / f"openhdemg-{OPENHDEMG_VERSION}"


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def fetch_openhdemg(cache_dir: str | os.PathLike[str] | None = None) -> Path:
    """The path of openhdemg's test recording, downloaded once into a cache.

    Runs ``python -m pip download --no-deps --only-binary=:all: openhdemg==0.1.2``
    into a temporary folder, takes ``otb_testfile.mat`` out of the wheel, checks
    its SHA-256 against :data:`OPENHDEMG_SHA256` and writes it atomically into the
    cache; later calls check the cached file's digest and return it.

    Parameters
    ----------
    cache_dir : path-like, optional
        Where to keep the file (default: ``$TME_DATA/openhdemg-0.1.2``, or
        ``~/.cache/tme/openhdemg-0.1.2`` when ``TME_DATA`` is not set).

    Returns
    -------
    pathlib.Path

    Raises
    ------
    OSError
        When pip cannot download the wheel (the message gives pip's last lines
        and the command), the wheel lacks the file, or the cache folder cannot be
        created or written (``tme.OutputPathError`` for a cache path that is not a
        regular file).
    ValueError
        When the file's digest is not the expected one (a cached file that is,
        is refused and not replaced: delete it to download again).
    """
    target = _cache_dir(cache_dir) / "otb_testfile.mat"
    if target.exists():
        found = _sha256(target.read_bytes())
        if found != OPENHDEMG_SHA256:
            raise ValueError(
                f"{target}: expected SHA-256 {OPENHDEMG_SHA256}, found {found}; "
                "delete the file to download it again"
            )
        return target
    command = [
        sys.executable,
        "-m",
        "pip",
        "download",
        "--no-deps",
        "--only-binary=:all:",
        f"openhdemg=={OPENHDEMG_VERSION}",
        "-d",
    ]
    with tempfile.TemporaryDirectory() as tmp:
        done = subprocess.run(
            [*command, tmp], capture_output=True, text=True, check=False
        )
        wheels = sorted(Path(tmp).glob("openhdemg-*.whl"))
        if done.returncode != 0 or not wheels:
            tail = "\n".join((done.stderr or done.stdout).strip().splitlines()[-3:])
            raise OSError(
                f"could not download openhdemg {OPENHDEMG_VERSION} from PyPI "
                f"({' '.join(command)} DIR): {tail}"
            )
        with zipfile.ZipFile(wheels[0]) as wheel:
            try:
                data = wheel.read(OPENHDEMG_MEMBER)
            except KeyError:
                raise OSError(
                    f"{wheels[0].name}: expected {OPENHDEMG_MEMBER}, found none"
                ) from None
    found = _sha256(data)
    if found != OPENHDEMG_SHA256:
        raise ValueError(
            f"{OPENHDEMG_MEMBER} of openhdemg {OPENHDEMG_VERSION}: expected SHA-256 "
            f"{OPENHDEMG_SHA256}, found {found}"
        )
    target.parent.mkdir(parents=True, exist_ok=True)
    return write_atomic(target, data)


def _description(raw: object) -> list[str]:
    """The column descriptions of an OTBiolab ``Description`` cell array."""
    cells = np.asarray(raw, dtype=object).ravel()
    return [str(np.asarray(c).ravel()[0]) if np.size(c) else "" for c in cells]


def load_otb_mat(source: str | os.PathLike[str] | bytes) -> HdEmgRecording:
    """Read an OTBiolab+ ``.mat`` export: its EMG columns and its force column.

    The EMG columns are those whose description ends in ``[uV]``; the force column
    is the one described as ``acquired data[ %(MVC)]``.

    Parameters
    ----------
    source : path-like or bytes

    Returns
    -------
    HdEmgRecording

    Raises
    ------
    ValueError
        When the file lacks ``Data``, ``Description`` or ``SamplingFrequency``,
        has no EMG or no force column, or holds NaN or Inf in them.
    """
    from scipy.io import loadmat

    where = "the bytes" if isinstance(source, bytes) else os.fspath(source)
    content = loadmat(io.BytesIO(source) if isinstance(source, bytes) else source)
    missing = [
        k for k in ("Data", "Description", "SamplingFrequency") if k not in content
    ]
    if missing:
        raise ValueError(f"{where}: expected an OTBiolab export, missing {missing}")
    data = np.asarray(content["Data"])
    if data.dtype == object:
        if data.size == 0:
            raise ValueError(f"{where}: expected Data to hold an array, found none")
        data = np.asarray(data.ravel()[0])
    data = np.asarray(data, dtype=np.float64)
    names = _description(content["Description"])
    if data.ndim != 2 or data.shape[1] != len(names):
        raise ValueError(
            f"{where}: expected Data with one column per description "
            f"({len(names)}), found shape {data.shape}"
        )
    emg_cols = [i for i, n in enumerate(names) if n.endswith("[uV]")]
    force_cols = [i for i, n in enumerate(names) if n == FORCE_COLUMN]
    if not emg_cols or len(force_cols) != 1:
        raise ValueError(
            f"{where}: expected EMG columns ([uV]) and one {FORCE_COLUMN!r} column, "
            f"found {len(emg_cols)} and {len(force_cols)}"
        )
    emg, force = data[:, emg_cols], data[:, force_cols[0]]
    if not (np.isfinite(emg).all() and np.isfinite(force).all()):
        raise ValueError(f"{where}: the EMG or force columns hold NaN or Inf")
    rates = np.asarray(content["SamplingFrequency"], dtype=np.float64).ravel()
    if rates.size != 1 or not (np.isfinite(rates[0]) and rates[0] > 0):
        raise ValueError(
            f"{where}: expected one positive SamplingFrequency, found {rates.tolist()}"
        )
    rate = float(rates[0])
    return HdEmgRecording(emg, force, rate, tuple(names[i] for i in emg_cols))


def rms_windows(
    recording: HdEmgRecording,
    window: int = 256,
    hop: int = 128,
    quarters: int = 4,
    band_hz: tuple[float, float] = (20.0, 500.0),
) -> tuple[NDArray[np.float64], ...]:
    """Windows of band-passed EMG as (time x channel) RMS matrices, and the force.

    Each channel is band-passed by a causal 4th-order Butterworth filter; each
    window of ``window`` samples (every ``hop``) gives a ``(quarters, n_channels)``
    matrix, the RMS of each channel over ``quarters`` consecutive equal parts.

    Parameters
    ----------
    recording : HdEmgRecording
    window, hop : int
        In samples; ``window`` a multiple of ``quarters``.
    quarters : int
        Parts of a window (the time mode's length).
    band_hz : (float, float)
        Pass band, below half the sampling rate.

    Returns
    -------
    X : ndarray of shape (n_windows, quarters, n_channels)
    y : ndarray of shape (n_windows,)
        The force at each window's last sample, / 100 (a fraction of MVC).
    start_s, end_s : ndarray of shape (n_windows,)
        The times of each window's first and last sample, in seconds.

    Examples
    --------
    >>> import numpy as np
    >>> t = np.arange(4096) / 2048.0
    >>> emg = np.stack([np.sin(2 * np.pi * 100 * t), 2 * np.sin(2 * np.pi * 80 * t)], 1)
    >>> rec = HdEmgRecording(emg, np.full(4096, 10.0), 2048.0, ("a", "b"))
    >>> X, y, start, end = rms_windows(rec)
    >>> X.shape, float(y[0]), bool(abs(X[-1, 0, 1] / X[-1, 0, 0] - 2) < 0.05)
    ((31, 4, 2), 0.1, True)
    """
    from scipy.signal import butter, sosfilt

    if quarters < 1 or window % quarters or window < quarters or hop < 1:
        raise ValueError(
            f"window: expected a positive multiple of quarters ({quarters}) and a "
            f"hop >= 1, found window {window}, hop {hop}"
        )
    low, high = band_hz
    if not 0 < low < high < recording.rate_hz / 2:
        raise ValueError(
            f"band_hz: expected 0 < low < high < {recording.rate_hz / 2} "
            f"(half the rate), found {band_hz}"
        )
    n = len(recording.force)
    if n < window:
        raise ValueError(f"recording: expected at least {window} samples, found {n}")
    sos = butter(4, band_hz, btype="bandpass", fs=recording.rate_hz, output="sos")
    emg = sosfilt(sos, recording.emg, axis=0)
    starts = np.arange(0, n - window + 1, hop)
    part = window // quarters
    idx = starts[:, None] + np.arange(window)[None, :]
    w = emg[idx].reshape(len(starts), quarters, part, emg.shape[1])
    X = np.sqrt(np.mean(w**2, axis=2))
    end = starts + window - 1
    rate = recording.rate_hz
    return X, recording.force[end] / 100.0, starts / rate, end / rate
