"""Registration of a moved sensor against a reference recording: how far the
bracelet slid along the forearm and turned around it, found by mapping the
patterns of a short recording onto those of the same recording made when the
model was trained (docs/adaptation.md, "Registration").

A recording's *patterns* are the least-squares fit ``frame ~ rest + sum_j y_j P_j``
of every frame on its targets, delayed by the number of samples (up to
``max_delay``) that fits best: the rest frame and, per output, the change of the
frame per unit of that output. The delay takes up the participant's reaction
behind the cue and the low-pass, which otherwise bleed each movement's response
into the next one's window of a short protocol.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .validation import finite_array

__all__ = [
    "Reference",
    "Registration",
    "align",
    "map_frames",
    "register",
    "register_patterns",
    "search_moves",
    "shift_matrix",
]


def shift_matrix(n: int, shift: float, circular: bool) -> NDArray[np.float64]:
    """The (n, n) matrix ``M`` with ``(M @ v)[i]`` = ``v`` read at position
    ``i + shift``, by linear interpolation.

    Parameters
    ----------
    n : int
        Length of the mode.
    shift : float
        Displacement, in samples of the mode.
    circular : bool
        Wrap around (the bracelet's ring) or hold the edge value (along the
        forearm, where the sensor ends).

    Examples
    --------
    >>> from tme.registration import shift_matrix
    >>> import numpy as np
    >>> (shift_matrix(4, 1.0, True) @ np.arange(4.0)).tolist()
    [1.0, 2.0, 3.0, 0.0]
    >>> (shift_matrix(4, 0.5, False) @ np.arange(4.0)).tolist()
    [0.5, 1.5, 2.5, 3.0]
    """
    if not np.isfinite(shift):
        raise ValueError(f"shift must be finite; found {shift!r}")
    pos = np.arange(n) + float(shift)
    low = np.floor(pos).astype(np.int64)
    frac = pos - low
    m = np.zeros((n, n))
    for j, w in ((low, 1.0 - frac), (low + 1, frac)):
        j = j % n if circular else np.clip(j, 0, n - 1)
        np.add.at(m, (np.arange(n), j), w)
    return m


def move_matrices(
    shape: tuple[int, ...], along: float, around: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``(A, B)`` of the move: ``x_old = A @ x_new @ B.T`` (:func:`map_frames`)."""
    return shift_matrix(shape[0], along, False), shift_matrix(shape[1], around, True)


def map_frames(frames: ArrayLike, along: float, around: float) -> NDArray[np.float64]:
    """Frames of a moved sensor mapped back to where the sensor was.

    A pattern that the old sensor saw at row ``i``, column ``j`` appears at row
    ``i + along``, column ``j + around`` (modulo the columns) after the move; the
    result at ``(i, j)`` is the new frame read there.

    Parameters
    ----------
    frames : array of shape (..., rows, columns)
    along, around : float
        The move, in rows and columns.

    Returns
    -------
    ndarray of the shape of ``frames``

    Examples
    --------
    >>> import numpy as np
    >>> from tme.registration import map_frames
    >>> x = np.zeros((8, 40)); x[3, 12] = 1.0
    >>> moved = np.roll(x, 2, axis=1)        # the ring turned by 2 columns
    >>> bool(np.array_equal(map_frames(moved, 0.0, 2.0), x))
    True
    """
    x = np.asarray(frames, dtype=np.float64)
    if x.ndim < 2:
        raise ValueError(
            f"frames must have shape (..., rows, columns); found {x.shape}"
        )
    a, b = move_matrices(x.shape[-2:], along, around)
    return (a @ x) @ b.T


@dataclass(frozen=True)
class Reference:
    """The patterns of a short recording (:meth:`from_recording`).

    Attributes
    ----------
    rest : ndarray of shape (rows, columns)
        The fitted frame at rest (every target 0).
    patterns : ndarray of shape (n_outputs, rows, columns)
        The change of the frame per unit of each output.
    delay : int
        Samples by which the targets were delayed for the fit.
    """

    rest: NDArray[np.float64]
    patterns: NDArray[np.float64]
    delay: int = 0

    @classmethod
    def from_recording(
        cls, frames: ArrayLike, targets: ArrayLike, max_delay: int = 0
    ) -> Reference:
        """Fit ``frame ~ rest + sum_j y_j P_j`` by least squares, taxel by taxel,
        with the targets delayed by each of 0 to ``max_delay`` samples (or until
        a delay pushes a movement past the end); the delay of the smallest
        residual is kept.

        Parameters
        ----------
        frames : array of shape (n, rows, columns)
            Preprocessed as the model's inputs are.
        targets : array of shape (n, n_outputs) or (n,)
            The cue. Every output must move (a constant output has no pattern).
        max_delay : int, default=0
            The longest delay tried, in samples (e.g. 1.5 s of the sampling
            rate for a participant following a visual cue).

        Returns
        -------
        Reference

        Examples
        --------
        >>> import numpy as np
        >>> from tme.registration import Reference
        >>> y = np.vstack([np.zeros((4, 2)), np.repeat(np.eye(2), 5, axis=0)])
        >>> p = np.zeros((2, 2, 3)); p[0, 0, 0] = 4.0; p[1, 1, 2] = -1.0
        >>> ref = Reference.from_recording(7.0 + np.einsum("nj,jab->nab", y, p), y)
        >>> bool(np.allclose(ref.patterns, p)), bool(np.allclose(ref.rest, 7.0))
        (True, True)
        """
        x = finite_array("frames", frames)
        if x.ndim != 3:
            raise ValueError(
                f"frames must have shape (n, rows, columns); found {x.shape}"
            )
        y = finite_array("targets", targets)
        y = y.reshape(len(y), -1) if y.ndim == 1 else y
        if y.ndim != 2 or len(y) != len(x):
            raise ValueError(
                f"targets must have shape ({len(x)}, n_outputs) or ({len(x)},); "
                f"found {y.shape}"
            )
        still = np.flatnonzero(np.ptp(y, axis=0) == 0)
        if still.size:
            raise ValueError(
                f"every output must move in the recording (each has a pattern); "
                f"output(s) {still.tolist()} are constant"
            )
        if (
            isinstance(max_delay, bool)
            or not isinstance(max_delay, int | np.integer)
            or not 0 <= max_delay < len(x) // 2
        ):
            raise ValueError(
                f"max_delay must be an integer from 0 to {len(x) // 2 - 1} (under "
                f"half the {len(x)} samples); found {max_delay!r}"
            )
        flat = x.reshape(len(x), -1)
        best: tuple[float, int, NDArray] | None = None
        for delay in range(int(max_delay) + 1):
            # the cue delayed: sample t sees the cue of t - delay (rest before)
            shifted = np.vstack([np.zeros((delay, y.shape[1])), y[: len(y) - delay]])
            design = np.column_stack([np.ones(len(y)), shifted])
            if np.linalg.matrix_rank(design) < design.shape[1]:
                if delay > 0:  # the delay pushed a movement past the end
                    break
                raise ValueError(
                    "the targets do not separate the outputs (with the rest, their "
                    f"{design.shape[1]} columns have rank "
                    f"{np.linalg.matrix_rank(design)}): record each movement on "
                    "its own"
                )
            coef, *_ = np.linalg.lstsq(design, flat, rcond=None)
            residual = float(np.sum((flat - design @ coef) ** 2))
            if best is None or residual < best[0]:
                best = (residual, delay, coef)
        assert best is not None  # range(max_delay + 1) is never empty
        _, delay, coef = best
        frame = x.shape[1:]
        rest, patterns = coef[0].reshape(frame), coef[1:].reshape(-1, *frame)
        return cls(rest, patterns, delay)


@dataclass(frozen=True)
class Registration:
    """How the sensor moved, found by :func:`register`.

    The frames of the moved sensor read as the old ones with
    ``x_old = gain * map_frames(x_new, along, around) + level``.

    Attributes
    ----------
    along, around : float
        The move, in rows and columns (:func:`map_frames`).
    gain : float
        The patterns' amplitude before over after (a looser or tighter strap).
    level : ndarray of shape (rows, columns)
        What the rest frame then still lacks: the reference's rest minus the
        mapped, scaled new one.
    mismatch : float
        The patterns' squared error after the move and the gain, over their
        squared norm (0 a perfect match, 1 no better than zero patterns).
    mismatch_unmoved : float
        The same with no move and gain 1: what registration improved on.
    """

    along: float
    around: float
    gain: float
    level: NDArray[np.float64]
    mismatch: float
    mismatch_unmoved: float

    def apply(self, frames: ArrayLike) -> NDArray[np.float64]:
        """Frames of the moved sensor as the old sensor would have read them."""
        return self.gain * map_frames(frames, self.along, self.around) + self.level


def _grid(centre: float, half: float, spacing: float) -> NDArray[np.float64]:
    k = int(np.floor(half / spacing + 1e-9))
    return centre + spacing * np.arange(-k, k + 1)


def search_moves(
    score: Callable[[float, float], tuple[float, Any]],
    max_along: float,
    max_around: float,
    step: float,
    fine_step: float,
) -> tuple[float, float, float, Any]:
    """The move of the lowest ``score(along, around)[0]``: every move on a grid
    ``step`` apart within ``max_along`` rows and ``max_around`` columns, then a
    grid ``fine_step`` apart around the best, within the same bounds.

    The bounds are checked first (finite, >= 0; the steps > 0): a ValueError
    names the one that is not.

    Returns
    -------
    error, along, around, extra
        The lowest score, its move, and the second item ``score`` returned there.
    """
    for name, value in (
        ("max_along", max_along),
        ("max_around", max_around),
        ("step", step),
        ("fine_step", fine_step),
    ):
        if not (np.isfinite(value) and value >= 0):
            raise ValueError(f"{name} must be finite and >= 0; found {value!r}")
    if step <= 0 or fine_step <= 0:
        raise ValueError(f"step and fine_step must be > 0; found {step}, {fine_step}")
    best: tuple[float, float, float, Any] = (np.inf, 0.0, 0.0, None)
    for along in _grid(0.0, max_along, step):
        for around in _grid(0.0, max_around, step):
            err, extra = score(float(along), float(around))
            if err < best[0]:
                best = (err, float(along), float(around), extra)
    _, a0, b0, _ = best
    for along in _grid(a0, step, fine_step):
        for around in _grid(b0, step, fine_step):
            if abs(along) > max_along + 1e-12 or abs(around) > max_around + 1e-12:
                continue
            err, extra = score(float(along), float(around))
            if err < best[0]:
                best = (err, float(along), float(around), extra)
    return best


def register(
    reference: Reference,
    frames: ArrayLike,
    targets: ArrayLike,
    max_along: float = 2.0,
    max_around: float = 4.0,
    step: float = 0.25,
    fine_step: float = 0.05,
    max_delay: int = 0,
    fit_gain: bool = True,
) -> Registration:
    """Find the move that maps a short recording's patterns onto the reference's.

    Every move on a grid (``step`` apart, within ``max_along`` rows and
    ``max_around`` columns) is tried, then a finer grid (``fine_step``) around the
    best. For each, the patterns of ``frames`` are mapped back
    (:func:`map_frames`), scaled by the least-squares gain, and compared with the
    reference's; the move of the smallest squared difference is kept. The rest
    frame does not choose the move (the strap's static pressure belongs to the
    bracelet, not to the muscles), it only gives ``level``.

    Parameters
    ----------
    reference : Reference
        The same protocol recorded when the model was trained.
    frames : array of shape (n, rows, columns)
        The recording after the move, preprocessed as the reference's was.
    targets : array of shape (n, n_outputs) or (n,)
        Its cue.
    max_along, max_around, step, fine_step : float
        The grids, in taxels.
    max_delay : int, default=0
        The longest delay of the cue tried for the recording's patterns
        (:meth:`Reference.from_recording`).
    fit_gain : bool, default=True
        Fit the patterns' amplitude; when False the gain is 1. Fit it only when
        the reference is the same protocol: patterns of short contractions are
        smaller than those of long holds, whatever the strap does.

    Returns
    -------
    Registration

    Examples
    --------
    >>> import numpy as np
    >>> from tme.registration import Reference, register
    >>> rng = np.random.default_rng(0)
    >>> y = np.vstack([np.zeros((10, 3)), np.repeat(np.eye(3), 20, axis=0)])
    >>> p = np.zeros((3, 8, 40))
    >>> rows, cols = np.arange(8)[:, None], np.arange(40)
    >>> for j, c in enumerate((5, 18, 31)):
    ...     p[j] = np.exp(-((rows - 3.5) ** 2 + (cols - c) ** 2) / 8)
    >>> before = np.einsum("nj,jab->nab", y, p)
    >>> after = np.roll(before, 3, axis=2) * 1.2  # turned 3 columns, strapped tighter
    >>> found = register(Reference.from_recording(before, y), after, y)
    >>> round(found.around, 2), round(found.along, 2), round(found.gain, 2)
    (3.0, 0.0, 0.83)
    """
    if not isinstance(reference, Reference):
        raise TypeError(
            f"reference must be a tme.registration.Reference; found "
            f"{type(reference).__name__}"
        )
    new = Reference.from_recording(frames, targets, max_delay)
    return register_patterns(
        reference, new, max_along, max_around, step, fine_step, fit_gain
    )


def register_patterns(
    reference: Reference,
    new: Reference,
    max_along: float = 2.0,
    max_around: float = 4.0,
    step: float = 0.25,
    fine_step: float = 0.05,
    fit_gain: bool = True,
) -> Registration:
    """:func:`register` for patterns already fitted (``new``, of the recording
    after the move)."""
    if new.patterns.shape != reference.patterns.shape:
        raise ValueError(
            f"the recording has {new.patterns.shape[0]} output(s) of frames "
            f"{new.patterns.shape[1:]}; the reference {reference.patterns.shape[0]} "
            f"of {reference.patterns.shape[1:]}"
        )
    ref = reference.patterns
    norm = float(np.sum(ref**2))
    if norm == 0:
        raise ValueError("the reference's patterns are all zero: nothing to match")

    def fit(along: float, around: float) -> tuple[float, float]:
        mapped = map_frames(new.patterns, along, around)
        mm = float(np.sum(mapped**2))
        if not fit_gain:
            gain = 1.0
        else:
            gain = float(np.sum(mapped * ref)) / mm if mm > 0 else 0.0
        return float(np.sum((ref - gain * mapped) ** 2)) / norm, gain

    err, along, around, gain = search_moves(fit, max_along, max_around, step, fine_step)
    level = reference.rest - gain * map_frames(new.rest, along, around)
    unmoved = float(np.sum((ref - new.patterns) ** 2)) / norm
    return Registration(along, around, gain, level, err, unmoved)


def align(short: Reference, training: Reference) -> tuple[Reference, Registration]:
    """A short reference mapped back by its own offset from the training
    recording's patterns (the move only, no gain): where the model's weights are.

    Returns
    -------
    Reference, Registration
        The aligned reference, and the offset that was taken out.
    """
    offset = register_patterns(training, short, fit_gain=False)
    moved = Reference(
        map_frames(short.rest, offset.along, offset.around),
        map_frames(short.patterns, offset.along, offset.around),
        short.delay,
    )
    return moved, offset
