"""The paper's pipeline on a recording: a causal 1 Hz first-order Butterworth
low-pass, centring, and the split into rest/full-activation and transition samples."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy import signal

from .recording import Recording

__all__ = ["lowpass", "preprocess", "train_test_split"]


def lowpass(
    x: NDArray[np.float64], rate_hz: float, cutoff_hz: float = 1.0
) -> NDArray[np.float64]:
    """The pipeline's filter: a causal first-order Butterworth low-pass along axis 0.

    ``scipy.signal.butter(1, cutoff_hz, fs=rate_hz)`` applied with
    ``scipy.signal.lfilter``, its state starting at the steady state of ``x[0]``
    (a constant signal passes unchanged). ``tme.control`` runs the same filter
    online.

    Parameters
    ----------
    x : ndarray of shape (n, ...)
        Samples in time order.
    rate_hz : float
        Sampling rate (Hz).
    cutoff_hz : float, default=1.0
        Cut-off frequency (Hz), in (0, rate_hz / 2).

    Returns
    -------
    ndarray of the shape of ``x``

    Examples
    --------
    >>> import numpy as np
    >>> from tme.datasets.tmg import lowpass
    >>> y = lowpass(np.r_[np.zeros(5), np.ones(200)], rate_hz=20.0)
    >>> float(y[4]), bool(0.1 < y[5] < 0.2), round(float(y[-1]), 6)
    (0.0, True, 1.0)
    """
    x = np.asarray(x, dtype=np.float64)
    nyquist = rate_hz / 2
    if not (0 < cutoff_hz < nyquist):
        raise ValueError(
            f"cutoff_hz must be in (0, {nyquist}) at rate {rate_hz} Hz; "
            f"found {cutoff_hz!r}"
        )
    b, a = signal.butter(1, cutoff_hz, btype="low", fs=rate_hz)
    if not len(x):
        return x.copy()
    zi = signal.lfilter_zi(b, a).reshape((-1,) + (1,) * (x.ndim - 1)) * x[0][None]
    y, _ = signal.lfilter(b, a, x, axis=0, zi=zi)
    return y


def preprocess(
    recording: Recording,
    cutoff_hz: float | None = 1.0,
    center: bool = True,
) -> NDArray[np.float64]:
    """Low-pass filter and centre the frames, as in the paper's pipeline.

    The filter is a first-order Butterworth low-pass (``scipy.signal.butter``),
    applied causally with ``scipy.signal.lfilter`` as an online pipeline would.
    Its state starts at the steady state of the first frame, so the output does
    not begin with a transient from 0 to the strap's baseline (an assumption:
    the real pipeline's start-up is not documented in our sources). Centring
    subtracts each taxel's mean over the recording.

    Parameters
    ----------
    recording : Recording
        The recording; its ``rate_hz`` sets the filter's sampling rate.
    cutoff_hz : float or None, default=1.0
        Cut-off frequency (Hz); None skips the filter. Must be below the Nyquist
        frequency ``rate_hz / 2``.
    center : bool, default=True
        Subtract each taxel's mean.

    Returns
    -------
    ndarray of shape (n, 8, 40)

    Examples
    --------
    >>> import numpy as np
    >>> from tme.datasets.tmg import preprocess, simulate_participant
    >>> rec = simulate_participant(0, rate_hz=10.0, random_state=0)
    >>> X = preprocess(rec)
    >>> X.shape, bool(np.allclose(X.mean(axis=0), 0))
    ((3600, 8, 40), True)
    """
    x = recording.frames.reshape(len(recording), -1)
    if cutoff_hz is not None:
        x = lowpass(x, recording.rate_hz, cutoff_hz)
    else:
        x = x.copy()
    if center and len(x):
        x = x - x.mean(axis=0, keepdims=True)
    return x.reshape(recording.frames.shape)


def train_test_split(
    recording: Recording,
    cutoff_hz: float | None = 1.0,
) -> tuple[
    NDArray[np.float64],
    NDArray[np.float64],
    NDArray[np.int64],
    NDArray[np.float64],
    NDArray[np.float64],
]:
    """Split a recording as in the paper: train on rest and full activation.

    The frames are preprocessed (:func:`preprocess`) on the whole recording first,
    then split: the training set holds the samples of the activation and
    relaxation phases (stimulus 1 or 0), the test set the transitions.

    Parameters
    ----------
    recording : Recording
        The recording.
    cutoff_hz : float or None, default=1.0
        Low-pass cut-off passed to :func:`preprocess`.

    Returns
    -------
    X_train : ndarray of shape (n_train, 8, 40)
    Y_train : ndarray of shape (n_train, 6)
        Stimulus of the training samples.
    labels_train : ndarray of shape (n_train,)
        Movement (expert) of each training sample's cycle; relaxation samples
        carry the movement of the cycle they end.
    X_test : ndarray of shape (n_test, 8, 40)
    Y_test : ndarray of shape (n_test, 6)

    Examples
    --------
    >>> from tme.datasets.tmg import simulate_participant, train_test_split
    >>> rec = simulate_participant(0, rate_hz=10.0, random_state=0)
    >>> X_tr, Y_tr, lab, X_te, Y_te = train_test_split(rec)
    >>> X_tr.shape, X_te.shape   # 10 s of 20 s per cycle in each
    ((1800, 8, 40), (1800, 8, 40))
    >>> sorted(set(Y_tr.ravel().tolist()))
    [0.0, 1.0]
    """
    x = preprocess(recording, cutoff_hz=cutoff_hz)
    train = recording.phase != "transition"
    test = ~train
    return (
        x[train],
        recording.stimulus[train],
        recording.movement[train],
        x[test],
        recording.stimulus[test],
    )
