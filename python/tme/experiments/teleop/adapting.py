"""The teleoperation study with the bracelet moved before the tasks: no
adaptation, recalibration from a short recording, or the control loop's online
adaptation (docs/control.md, "Teleoperation with a moved bracelet")."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from ...datasets.tmg import (
    N_ALONG,
    N_AROUND,
    TELEOP_MOVEMENTS,
    Anatomy,
    preprocess,
    simulate_recording,
)
from ...datasets.tmg.protocol import Protocol
from ...novelty import with_novelty
from ...recalibration import recalibrate
from ...registration import Reference, align

__all__ = [
    "ADAPT",
    "SHORT_PROTOCOL",
    "adaptation_config",
    "adapted_model",
    "aligned_reference",
]

#: What ``--adapt`` offers.
ADAPT = ("none", "calibrate", "online")
#: The short recording of recalibration: one contraction of each movement of the
#: teleoperation (0.2 s ramps, 0.9 s held, 0.35 s at rest), 6.6 s.
SHORT_PROTOCOL = Protocol(TELEOP_MOVEMENTS, 0.2, 0.9, 0.35, n_repetitions=1)
#: The longest delay of the cue tried for a recording's patterns (seconds).
MAX_DELAY_S = 1.5


def short_recording(
    anatomy: Anatomy,
    rate_hz: float,
    rng: np.random.Generator,
    cutoff_hz: float,
    scale: float,
    in_place: bool = False,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The short protocol recorded on ``anatomy``, as model inputs (filtered,
    divided by ``scale``), and its cue.

    A recording of the simulator sits a little off its anatomy (each repetition
    draws a shift of s.d. ``session_shift``); with ``in_place`` it does not: the
    recording made just before the tasks, where the tasks' bracelet is."""
    shifts = np.zeros((SHORT_PROTOCOL.n_repetitions, 2)) if in_place else None
    rec = simulate_recording(anatomy, SHORT_PROTOCOL, rate_hz, rng, shifts=shifts)
    return preprocess(rec, cutoff_hz=cutoff_hz, center=False) / scale, rec.stimulus


def aligned_reference(
    reference: tuple[NDArray, NDArray],
    training: tuple[NDArray, NDArray],
    rate_hz: float,
) -> Reference:
    """The short protocol of the training session, ``reference`` (frames, cue),
    aligned to the training recording, ``training`` (frames, cue): once per
    participant, for every method (docs/adaptation.md)."""
    delay = round(MAX_DELAY_S * rate_hz)
    short = Reference.from_recording(reference[0], reference[1], delay)
    aligned, _ = align(short, Reference.from_recording(*training, delay))
    return aligned


def adapted_model(
    method: str,
    model: bytes,
    adapt: str,
    train_inputs: NDArray,
    reference: Reference | None,
    calibration: tuple[NDArray, NDArray] | None,
    rate_hz: float,
) -> bytes:
    """The model file a method's controller runs with ``adapt``.

    Parameters
    ----------
    method : {"TME", "RR"}
    model : bytes
        The trained model file.
    adapt : {"none", "calibrate", "online"}
    train_inputs : ndarray
        The inputs the model was fitted on (its own shape).
    reference : Reference, optional
        The aligned short reference (:func:`aligned_reference`; ``"calibrate"``).
    calibration : (frames, cue), optional
        The short protocol after the move (``"calibrate"``).
    rate_hz : float
        The recordings' rate.

    Returns
    -------
    bytes
        ``"none"``: the model; ``"calibrate"``: the model recalibrated by
        registration against the short reference aligned to the training recording
        (docs/adaptation.md); ``"online"``: the model with the novelty score of its
        training inputs, which the online adaptation minimises.
    """
    if adapt not in ADAPT:
        raise ValueError(f"adapt must be one of {ADAPT}; found {adapt!r}")
    if adapt == "none":
        return model
    if adapt == "online":
        return with_novelty(model, train_inputs)
    if reference is None or calibration is None:
        raise ValueError(
            "adapt='calibrate' needs the reference and calibration recordings"
        )
    frame = (N_ALONG, N_AROUND) if method == "RR" else None
    delay = round(MAX_DELAY_S * rate_hz)
    adapted, _ = recalibrate(
        model,
        calibration[0],
        calibration[1],
        frame_shape=frame,
        reference=reference,
        max_delay=delay,
        fit_gain=True,
    )
    return adapted


def adaptation_config(method: str) -> dict[str, Any]:
    """The ``adaptation`` of the controller's configuration for ``"online"``
    (defaults of docs/control.md; RR reads flattened frames of 8 rows)."""
    return {"enabled": True, "rows": N_ALONG if method == "RR" else 0}
