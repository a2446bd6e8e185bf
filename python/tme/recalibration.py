"""Recalibration after the sensor moved: estimate from a short labelled recording how
far the bracelet slid along the forearm and turned around it, and write an ordinary
model file that reads the new frames as the old model read the old ones
(docs/adaptation.md).

A shift of the sensor is a linear map of each frame, separable in its two modes:
``x_old = A @ x_new @ B.T``. A CP weight tensor seen through that map is again a CP
tensor of the same rank, with factors ``A.T a_r`` and ``B.T b_r``; so the adapted
model is exact for the map, has the ranks and the size of the old one, and goes
through the one reader like any other model file.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .io import ModelFile, model_bytes, read_model
from .loading import from_model_file
from .validation import check_finite_input

__all__ = [
    "Recalibration",
    "estimate_shift",
    "map_frames",
    "recalibrate",
    "shift_matrix",
    "shifted_model_bytes",
]

#: Model kinds that recalibration adapts (regressors: the offset is on outputs).
KINDS = ("trr", "tme")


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
    >>> from tme.recalibration import shift_matrix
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


def _matrices(
    shape: tuple[int, ...], along: float, around: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    return shift_matrix(shape[0], along, False), shift_matrix(shape[1], around, True)


def map_frames(frames: ArrayLike, along: float, around: float) -> NDArray[np.float64]:
    """Frames of a moved sensor mapped back to where the sensor was.

    A pattern that the old sensor saw at row ``i``, column ``j`` appears at row
    ``i + along``, column ``j + around`` (modulo the columns) after the move; the
    result at ``(i, j)`` is the new frame read there.

    Parameters
    ----------
    frames : array of shape (n, rows, columns) or (rows, columns)
    along, around : float
        The move, in rows and columns.

    Returns
    -------
    ndarray of the shape of ``frames``
    """
    x = np.asarray(frames, dtype=np.float64)
    if x.ndim not in (2, 3):
        raise ValueError(
            f"frames must have shape (n, rows, columns) or (rows, columns); found "
            f"{x.shape}"
        )
    a, b = _matrices(x.shape[-2:], along, around)
    return (a @ x) @ b.T


@dataclass(frozen=True)
class Recalibration:
    """What :func:`estimate_shift` found.

    Attributes
    ----------
    along, around : float
        The sensor's move, in rows and columns (:func:`map_frames`).
    offset : list of float
        Added to every output: the mean error at rest after the map, which takes up
        a change of the strap's pressure.
    rmse_before, rmse_after : float
        RMSE on the calibration recording of the model as it was, and of the
        recalibrated model.
    n_samples : int
        Samples of the calibration recording.
    """

    along: float
    around: float
    offset: list[float]
    rmse_before: float
    rmse_after: float
    n_samples: int


def _array(name: str, value: ArrayLike) -> NDArray[np.float64]:
    """``value`` as float64, refused with :class:`tme.InputError` at a NaN or inf."""
    try:
        x = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"`{name}`: expected numbers, found {exc}") from None
    check_finite_input(x.reshape(-1), x.shape, name)
    return x


def _rmse(a: NDArray, b: NDArray) -> float:
    return float(np.sqrt(np.mean((a - b) ** 2)))


class _Model(NamedTuple):
    """A model to recalibrate: its file, its estimator and the frame it reads."""

    file: ModelFile
    estimator: Any
    frame: tuple[int, int]

    def predict(self, frames: NDArray) -> NDArray:
        x = (
            frames
            if len(self.file.input_shape) == 2
            else frames.reshape(len(frames), -1)
        )
        return self.estimator.predict(x).reshape(len(frames), -1)


def _as_model(model: Any, frame_shape: tuple[int, int] | None = None) -> _Model:
    """``model`` (an estimator, bytes or a path) with the frame it reads: its input
    shape, or ``frame_shape`` for a model of flattened frames. A ``_Model`` is
    returned as it is: :func:`recalibrate` reads the file once."""
    if isinstance(model, _Model):
        return model
    m = read_model(model.to_bytes() if hasattr(model, "to_bytes") else model)
    if m.kind not in KINDS:
        raise ValueError(
            f"recalibration adapts regressors, model kinds {KINDS}; found {m.kind!r}"
        )
    if len(m.input_shape) == 2:
        frame = (int(m.input_shape[0]), int(m.input_shape[1]))
        if frame_shape is not None and tuple(frame_shape) != frame:
            raise ValueError(
                f"frame_shape {tuple(frame_shape)} differs from the model's input "
                f"shape {m.input_shape}"
            )
    elif len(m.input_shape) == 1 and frame_shape is not None:
        frame = (int(frame_shape[0]), int(frame_shape[1]))
        if frame[0] * frame[1] != m.input_shape[0]:
            raise ValueError(
                f"frame_shape {frame} does not hold the model's "
                f"{m.input_shape[0]} inputs"
            )
    else:
        raise ValueError(
            "recalibration needs frames of two modes (rows along the forearm, "
            f"columns around it); the model's input shape is {m.input_shape} (for "
            "a model of flattened frames, give frame_shape)"
        )
    return _Model(m, from_model_file(m), frame)


def _check_data(
    model: _Model, frames: ArrayLike, targets: ArrayLike, rest: ArrayLike | None
) -> tuple[NDArray, NDArray, NDArray]:
    m = model.file
    x = _array("frames", frames)
    if x.ndim != 3 or tuple(x.shape[1:]) != model.frame:
        raise ValueError(
            f"frames must have shape (n, {model.frame[0]}, {model.frame[1]}); "
            f"found {x.shape}"
        )
    y = _array("targets", targets)
    y = y.reshape(len(y), -1) if y.ndim == 1 else y
    if y.shape != (len(x), m.n_outputs):
        raise ValueError(
            f"targets must have shape ({len(x)}, {m.n_outputs}); found {y.shape}"
        )
    if rest is None:
        at_rest = np.all(y == 0, axis=1)
    else:
        at_rest = np.asarray(rest, dtype=bool)
        if at_rest.shape != (len(x),):
            raise ValueError(
                f"rest must be {len(x)} booleans, one per frame; found {at_rest.shape}"
            )
    if len(x) < 2:
        raise ValueError(
            f"a calibration recording needs at least 2 frames; found {len(x)}"
        )
    return x, y, at_rest


def estimate_shift(
    model: Any,
    frames: ArrayLike,
    targets: ArrayLike,
    rest: ArrayLike | None = None,
    max_along: float = 2.0,
    max_around: float = 4.0,
    step: float = 0.25,
    fine_step: float = 0.05,
    frame_shape: tuple[int, int] | None = None,
) -> Recalibration:
    """How far the sensor moved, from a short recording with known targets.

    Every move on a grid (``step`` apart, within ``max_along`` rows and
    ``max_around`` columns) is tried, then a finer grid (``fine_step``) around the
    best: the one kept gives the model's predictions on the mapped frames, plus
    the offset that zeroes their mean at rest, the lowest RMSE against
    ``targets``.

    Parameters
    ----------
    model : estimator, bytes or path
        A fitted :class:`tme.TensorRidge` or :class:`tme.TensorMixtureOfExperts`
        on (rows, columns) frames, or its model file.
    frames : array of shape (n, rows, columns)
        The calibration recording, preprocessed as the training frames were (the
        model centres them itself).
    targets : array of shape (n, n_outputs) or (n,)
        What the model should have predicted (the cue).
    rest : array of bool, optional
        The samples at rest, where the offset is measured; default: where every
        target is 0.
    max_along, max_around, step, fine_step : float
        The grids.
    frame_shape : (int, int), optional
        The frame of a model of flattened frames (e.g. ridge regression on the
        320 values of an 8 x 40 frame, in C order).

    Returns
    -------
    Recalibration
    """
    model_ = _as_model(model, frame_shape)
    x, y, at_rest = _check_data(model_, frames, targets, rest)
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

    def score(along: float, around: float) -> tuple[float, NDArray]:
        p = model_.predict(map_frames(x, along, around))
        offset = (
            (y - p)[at_rest].mean(axis=0) if at_rest.any() else np.zeros(y.shape[1])
        )
        return _rmse(p + offset, y), offset

    def grid(centre: float, half: float, spacing: float) -> NDArray:
        k = int(np.floor(half / spacing + 1e-9))
        return centre + spacing * np.arange(-k, k + 1)

    best = (np.inf, 0.0, 0.0, np.zeros(y.shape[1]))
    for along in grid(0.0, max_along, step):
        for around in grid(0.0, max_around, step):
            err, off = score(along, around)
            if err < best[0]:
                best = (err, along, around, off)
    _, a0, b0 = best[:3]
    for along in grid(a0, step, fine_step):
        if abs(along) > max_along + 1e-12:
            continue
        for around in grid(b0, step, fine_step):
            if abs(around) > max_around + 1e-12:
                continue
            err, off = score(along, around)
            if err < best[0]:
                best = (err, along, around, off)
    err, along, around, offset = best
    before = _rmse(model_.predict(x), y)
    return Recalibration(
        float(along), float(around), [float(v) for v in offset], before, err, len(x)
    )


def _apply(factors: list[NDArray], x: NDArray) -> NDArray:
    """``W_c . x`` for every channel ``c`` of a group of CP tensors (two modes, or
    one mode of flattened frames)."""
    if len(factors) == 1:
        return np.einsum("crp,p->c", factors[0], x.ravel())
    return np.einsum("cri,ij,crj->c", factors[0], x, factors[1])


def _mapped(factors: list[NDArray], a: NDArray, b: NDArray) -> list[NDArray]:
    """The factors of the weights seen through ``x_old = a x_new b^T``."""
    if len(factors) == 1:  # flattened frames: the dense weights, mapped
        f = factors[0]
        w = f.reshape(*f.shape[:2], a.shape[0], b.shape[0])
        return [np.einsum("crij,ia,jb->crab", w, a, b).reshape(f.shape)]
    return [factors[0] @ a, factors[1] @ b]


def shifted_model_bytes(
    model: Any,
    recalibration: Recalibration,
    mean: ArrayLike | None = None,
    frame_shape: tuple[int, int] | None = None,
) -> bytes:
    """The model file that reads frames of the moved sensor as ``model`` read the
    old ones, with ``recalibration.offset`` added to its outputs.

    Parameters
    ----------
    model : estimator, bytes or path
    recalibration : Recalibration
    mean : array of the frame's shape, optional
        The new file's centring tensor (the biases absorb the change exactly);
        default: the old file's.
    frame_shape : (int, int), optional
        As in :func:`estimate_shift`.

    Returns
    -------
    bytes
        A model file of the same kind, ranks and size; its metadata key
        ``recalibration`` records the move (JSON).
    """
    model_ = _as_model(model, frame_shape)
    m = model_.file
    a, b = _matrices(model_.frame, recalibration.along, recalibration.around)
    old_mean = m.input_mean.reshape(model_.frame)
    new_mean = old_mean if mean is None else _array("mean", mean)
    if new_mean.shape != model_.frame:
        raise ValueError(f"mean must have shape {model_.frame}; found {new_mean.shape}")
    offset = np.asarray(recalibration.offset, dtype=np.float64)
    if offset.shape != (m.n_outputs,):
        raise ValueError(
            f"the offset must have {m.n_outputs} values, one per output; found "
            f"{offset.shape}"
        )
    tensors = dict(m.tensors)
    groups = [f"expert.{k}" for k in range(max(m.n_experts, 1))]
    if "gate.bias" in tensors:
        groups.append("gate")
    for prefix in groups:
        old = m.factors(prefix)
        new = _mapped(old, a, b)
        # W'.(x_new - mean') + bias' = W.(x_old - mean) + bias, x_old = a x_new b^T
        bias = tensors[f"{prefix}.bias"] - _apply(old, old_mean) + _apply(new, new_mean)
        if prefix != "gate":
            bias = bias + offset  # the gate's weights sum to 1: every expert moves
        tensors[f"{prefix}.bias"] = bias
        for d, factor in enumerate(new):
            tensors[f"{prefix}.factor.{d}"] = factor
    tensors["input.mean"] = new_mean.reshape(m.input_shape)
    metadata = dict(m.metadata)
    metadata["recalibration"] = json.dumps(asdict(recalibration), allow_nan=False)
    data = model_bytes(tensors, metadata)
    read_model(data)  # through the one reader: a file it refuses is not returned
    return data


def recalibrate(
    model: Any,
    frames: ArrayLike,
    targets: ArrayLike,
    rest: ArrayLike | None = None,
    frame_shape: tuple[int, int] | None = None,
    **grid: float,
) -> tuple[bytes, Recalibration]:
    """Estimate the sensor's move from a short recording and adapt the model.

    Parameters
    ----------
    model, frames, targets, rest, frame_shape
        As in :func:`estimate_shift`.
    **grid
        ``max_along``, ``max_around``, ``step``, ``fine_step`` of
        :func:`estimate_shift`.

    Returns
    -------
    model_bytes : bytes
        The adapted model file (:func:`shifted_model_bytes`), centred on the
        calibration frames' mean.
    recalibration : Recalibration

    Examples
    --------
    >>> import numpy as np, tme
    >>> from tme.recalibration import map_frames, recalibrate
    >>> rng = np.random.default_rng(0)
    >>> X = rng.normal(size=(300, 8, 40))
    >>> w = np.zeros((8, 40)); w[3:5, 10:14] = 1.0
    >>> y = np.einsum("nij,ij->n", X, w)
    >>> model = tme.TensorRidge(rank=1, alpha=1e-3).fit(X, y)
    >>> moved = np.roll(X, 2, axis=2)          # the ring turned by 2 columns
    >>> data, found = recalibrate(model, moved, y)
    >>> round(found.around, 2), round(found.along, 2)
    (2.0, 0.0)
    >>> adapted = tme.TensorRidge.from_model_file(tme.io.read_model(data))
    >>> bool(np.allclose(adapted.predict(moved), model.predict(X)))
    True
    """
    model_ = _as_model(model, frame_shape)
    found = estimate_shift(model_, frames, targets, rest, **grid)
    mean = np.asarray(frames, dtype=np.float64).mean(axis=0)  # checked by now
    return shifted_model_bytes(model_, found, mean), found
