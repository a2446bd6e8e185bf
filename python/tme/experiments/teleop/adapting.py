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
from ...recalibration import recalibrate, with_reference

__all__ = ["ADAPT", "SHORT_PROTOCOL", "adaptation_config", "adapted_model"]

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


def adapted_model(
    method: str,
    model: bytes,
    adapt: str,
    training: tuple[NDArray, NDArray, NDArray],
    reference: tuple[NDArray, NDArray] | None,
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
    training : (frames, cue, training inputs)
        Every frame of the training recording as model inputs (rows x columns),
        its cue, and the inputs the model was fitted on (its own shape).
    reference, calibration : (frames, cue), optional
        The short protocol in the training session and after the move
        (``"calibrate"``).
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
        return with_novelty(model, training[2])
    if reference is None or calibration is None:
        raise ValueError(
            "adapt='calibrate' needs the reference and calibration recordings"
        )
    frame = (N_ALONG, N_AROUND) if method == "RR" else None
    delay = round(MAX_DELAY_S * rate_hz)
    kept = with_reference(
        model, reference[0], reference[1], frame, delay, (training[0], training[1])
    )
    adapted, _ = recalibrate(
        kept,
        calibration[0],
        calibration[1],
        frame_shape=frame,
        max_delay=delay,
        fit_gain=True,
    )
    return adapted


def adaptation_config(method: str) -> dict[str, Any]:
    """The ``adaptation`` of the controller's configuration for ``"online"``
    (defaults of docs/control.md; RR reads flattened frames of 8 rows)."""
    return {"enabled": True, "rows": N_ALONG if method == "RR" else 0}
