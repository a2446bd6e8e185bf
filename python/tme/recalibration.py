"""Recalibration after the sensor moved: estimate from a short labelled recording how
far the bracelet slid along the forearm and turned around it, and write an ordinary
model file that reads the new frames as the old model read the old ones
(docs/adaptation.md).

The move is found by registration against a reference recording that the model file
keeps (:func:`with_reference`, :mod:`tme.registration`), or, without one, by the
model's own error on the new recording (``method="prediction"``, which measured
worse: docs/adaptation.md).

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
from .registration import (
    Reference,
    align,
    map_frames,
    move_matrices,
    register,
    search_moves,
    shift_matrix,
)
from .validation import finite_array

__all__ = [
    "METHODS",
    "Recalibration",
    "estimate_shift",
    "map_frames",
    "model_reference",
    "recalibrate",
    "shift_matrix",
    "shifted_model_bytes",
    "with_reference",
]

#: How :func:`recalibrate` finds the move.
METHODS = ("auto", "registration", "prediction")

#: Model kinds that recalibration adapts (regressors: the offset is on outputs).
KINDS = ("trr", "tme")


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
    gain : float
        Scale of the mapped frames (registration: the strap's pressure); 1 for
        ``method="prediction"``.
    method : str
        ``"registration"`` or ``"prediction"``.
    mismatch : float or None
        Registration only: the patterns' relative squared error after the move
        (:class:`tme.registration.Registration`).
    """

    along: float
    around: float
    offset: list[float]
    rmse_before: float
    rmse_after: float
    n_samples: int
    gain: float = 1.0
    method: str = "prediction"
    mismatch: float | None = None


def _rmse(a: NDArray, b: NDArray) -> float:
    return float(np.sqrt(np.mean((a - b) ** 2)))


class _Model(NamedTuple):
    """A model to recalibrate: its file, its estimator and the frame it reads."""

    file: ModelFile
    estimator: Any
    frame: tuple[int, int]

    def inputs(self, frames: NDArray) -> NDArray:
        """Frames as the model reads them (flattened for a 1-mode model)."""
        if len(self.file.input_shape) == 2:
            return frames
        return frames.reshape(*frames.shape[: frames.ndim - 2], -1)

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
    x = finite_array("frames", frames)
    if x.ndim != 3 or tuple(x.shape[1:]) != model.frame:
        raise ValueError(
            f"frames must have shape (n, {model.frame[0]}, {model.frame[1]}); "
            f"found {x.shape}"
        )
    y = finite_array("targets", targets)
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

    def score(along: float, around: float) -> tuple[float, NDArray]:
        p = model_.predict(map_frames(x, along, around))
        offset = (
            (y - p)[at_rest].mean(axis=0) if at_rest.any() else np.zeros(y.shape[1])
        )
        return _rmse(p + offset, y), offset

    err, along, around, offset = search_moves(
        score, max_along, max_around, step, fine_step
    )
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
    level: ArrayLike | None = None,
) -> bytes:
    """The model file that reads frames of the moved sensor as ``model`` read the
    old ones, with ``recalibration.offset`` added to its outputs.

    The old frame is taken to be ``gain * map_frames(x_new, along, around) +
    level`` (the move, the gain of ``recalibration``).

    Parameters
    ----------
    model : estimator, bytes or path
    recalibration : Recalibration
    mean : array of the frame's shape, optional
        The new file's centring tensor (the biases absorb the change exactly);
        default: the old file's.
    frame_shape : (int, int), optional
        As in :func:`estimate_shift`.
    level : array of the frame's shape, optional
        Added to the mapped frames (registration's rest correction); default 0.

    Returns
    -------
    bytes
        A model file of the same kind, ranks and size; its metadata key
        ``recalibration`` records the move (JSON). A reference recording or a
        novelty score of ``model`` is not kept: each describes the sensor before
        the move (recalibrate the original file again after another move).
    """
    model_ = _as_model(model, frame_shape)
    m = model_.file
    a, b = move_matrices(model_.frame, recalibration.along, recalibration.around)
    a = recalibration.gain * a
    old_mean = m.input_mean.reshape(model_.frame)
    new_mean = old_mean if mean is None else finite_array("mean", mean)
    if level is not None:
        shift = finite_array("level", level)
        if shift.shape != model_.frame:
            raise ValueError(
                f"level must have shape {model_.frame}; found {shift.shape}"
            )
        old_mean = old_mean - shift  # W.(x_old - m) = W.(g a x b^T - (m - level))
    if new_mean.shape != model_.frame:
        raise ValueError(f"mean must have shape {model_.frame}; found {new_mean.shape}")
    offset = np.asarray(recalibration.offset, dtype=np.float64)
    if offset.shape != (m.n_outputs,):
        raise ValueError(
            f"the offset must have {m.n_outputs} values, one per output; found "
            f"{offset.shape}"
        )
    # A reference or a novelty score describes the sensor before the move: not kept.
    tensors = {
        k: v
        for k, v in m.tensors.items()
        if not k.startswith(("reference.", "novelty."))
    }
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


def with_reference(
    model: Any,
    frames: ArrayLike,
    targets: ArrayLike,
    frame_shape: tuple[int, int] | None = None,
    max_delay: int = 0,
    aligned_to: tuple[ArrayLike, ArrayLike] | None = None,
) -> bytes:
    """The model file with a reference recording kept in it, for recalibration
    after the sensor moves (:func:`recalibrate`).

    The reference is a labelled recording with the sensor where the model was
    trained: the training recording itself (it is where the model's weights
    are), or a short protocol (a rest and one contraction of each movement)
    recorded then. After a move, record the short protocol and call
    :func:`recalibrate`.

    Parameters
    ----------
    model : estimator, bytes or path
        A fitted regressor (``trr`` or ``tme``), or its model file.
    frames : array of shape (n, rows, columns)
        Preprocessed as the model's inputs are.
    targets : array of shape (n, n_outputs) or (n,)
        Their cue.
    frame_shape : (int, int), optional
        As in :func:`estimate_shift`.
    max_delay : int, default=0
        The longest delay of the cue tried, in samples
        (:meth:`tme.registration.Reference.from_recording`).
    aligned_to : (frames, targets), optional
        The training recording. A short reference is one more placement of the
        sensor: it sits a little off the average place of the training
        recording's repetitions, where the model's weights are. With
        ``aligned_to``, that offset is found by registering the short recording
        against the training recording (the move only) and the reference is kept
        mapped back by it; recalibration then finds the whole move against the
        model's own place, and the strap's gain and the rest frame against a
        recording of the same protocol. Measured best (docs/adaptation.md).

    Returns
    -------
    bytes
        The same model file with tensors ``reference.rest`` and
        ``reference.patterns`` (docs/format.md): the patterns of the recording
        (:meth:`tme.registration.Reference.from_recording`). Prediction is unchanged.
    """
    model_ = _as_model(model, frame_shape)
    x, y, _ = _check_data(model_, frames, targets, None)
    ref = Reference.from_recording(x, y, max_delay)
    metadata = dict(model_.file.metadata)
    info: dict[str, Any] = {"delay": ref.delay, "n_samples": len(x)}
    if aligned_to is not None:
        xt, yt, _ = _check_data(model_, aligned_to[0], aligned_to[1], None)
        ref, offset = align(ref, Reference.from_recording(xt, yt, max_delay))
        info["aligned"] = {"along": offset.along, "around": offset.around}
    metadata["reference"] = json.dumps(info)
    m = model_.file
    tensors = dict(m.tensors)
    tensors["reference.rest"] = ref.rest.reshape(m.input_shape)
    tensors["reference.patterns"] = ref.patterns.reshape(m.n_outputs, *m.input_shape)
    data = model_bytes(tensors, metadata)
    read_model(data)  # through the one reader
    return data


def model_reference(
    model: Any, frame_shape: tuple[int, int] | None = None
) -> Reference | None:
    """The reference recording that a model file keeps (:func:`with_reference`),
    as frames of the model's frame shape, or None."""
    model_ = _as_model(model, frame_shape)
    t = model_.file.tensors
    if "reference.rest" not in t:
        return None
    rest = t["reference.rest"].reshape(model_.frame)
    patterns = t["reference.patterns"].reshape(-1, *model_.frame)
    return Reference(rest, patterns)


def recalibrate(
    model: Any,
    frames: ArrayLike,
    targets: ArrayLike,
    rest: ArrayLike | None = None,
    frame_shape: tuple[int, int] | None = None,
    reference: Reference | None = None,
    method: str = "auto",
    max_delay: int = 0,
    fit_gain: bool = False,
    **grid: float,
) -> tuple[bytes, Recalibration]:
    """Estimate the sensor's move from a short recording and adapt the model.

    Parameters
    ----------
    model, frames, targets, rest, frame_shape
        As in :func:`estimate_shift`; ``frames`` the short protocol recorded
        after the move.
    reference : Reference, optional
        The same protocol recorded before the move; default: the one the model
        file keeps (:func:`with_reference`).
    method : {"auto", "registration", "prediction"}
        ``"registration"``: the move that maps the recording's patterns onto the
        reference's (:func:`tme.registration.register`), with the strap's gain and
        the rest frame's change; ``"prediction"``: the move under which the
        model's predictions are closest to ``targets`` (:func:`estimate_shift`).
        ``"auto"``: registration when there is a reference, else an error that
        says how to keep one.
    max_delay : int, default=0
        Registration: the longest delay of the cue tried for the recording's
        patterns, in samples.
    fit_gain : bool, default=False
        Registration: also fit the patterns' amplitude (the strap's pressure).
        Only when the reference is the same short protocol: short contractions
        have smaller patterns than the long holds of a training recording.
    **grid
        ``max_along``, ``max_around``, ``step``, ``fine_step``.

    Returns
    -------
    model_bytes : bytes
        The adapted model file (:func:`shifted_model_bytes`).
    recalibration : Recalibration

    Examples
    --------
    >>> import numpy as np, tme
    >>> from tme.recalibration import recalibrate, with_reference
    >>> rng = np.random.default_rng(0)
    >>> X = rng.normal(size=(300, 8, 40))
    >>> w = np.zeros((8, 40)); w[3:5, 10:14] = 1.0
    >>> y = np.einsum("nij,ij->n", X, w)
    >>> model = tme.TensorRidge(rank=1, alpha=1e-3).fit(X, y)
    >>> # the short protocol: rest, then the pattern w at three strengths
    >>> cue = np.repeat([0.0, 1.0, 0.0, 0.5, 0.0, 0.8], 10)
    >>> frames = 0.01 * rng.normal(size=(60, 8, 40)) + cue[:, None, None] * w
    >>> kept = with_reference(model, frames, cue)
    >>> moved = np.roll(frames, 2, axis=2)          # the ring turned by 2 columns
    >>> data, found = recalibrate(kept, moved, cue, fit_gain=True)
    >>> round(found.around, 1), round(found.along, 1), found.method
    (2.0, 0.0, 'registration')
    >>> adapted = tme.TensorRidge.from_model_file(tme.io.read_model(data))
    >>> Xm = np.roll(X, 2, axis=2)
    >>> bool(np.allclose(adapted.predict(Xm), model.predict(X), atol=0.05))
    True
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}; found {method!r}")
    model_ = _as_model(model, frame_shape)
    if method == "prediction":
        found = estimate_shift(model_, frames, targets, rest, **grid)
        mean = np.asarray(frames, dtype=np.float64).mean(axis=0)  # checked by now
        return shifted_model_bytes(model_, found, mean), found
    if reference is None:
        reference = model_reference(model_)
    if reference is None:
        raise ValueError(
            "registration needs a reference recording: keep one in the model file "
            "when it is trained (tme.recalibration.with_reference, or tme "
            "calibrate --reference), pass reference=, or use method='prediction'"
        )
    x, y, _ = _check_data(model_, frames, targets, rest)
    moved = register(reference, x, y, max_delay=max_delay, fit_gain=fit_gain, **grid)
    before = _rmse(model_.predict(x), y)
    after = _rmse(model_.predict(moved.apply(x)), y)
    found = Recalibration(
        moved.along,
        moved.around,
        [0.0] * model_.file.n_outputs,
        before,
        after,
        len(x),
        gain=moved.gain,
        method="registration",
        mismatch=moved.mismatch,
    )
    return shifted_model_bytes(model_, found, level=moved.level), found
