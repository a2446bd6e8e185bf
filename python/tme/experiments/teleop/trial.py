"""One trial of the teleoperation study: the controllers (the Rust control loop, the
oracle of true activations) and the closed loop of participant, controller, world."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ...datasets.tmg import TELEOP_MOVEMENTS
from .participant import (
    FINGERS_EXTENSION,
    POWER_GRASP,
    WRIST_EXTENSION,
    WRIST_FLEXION,
    ScriptedParticipant,
)
from .world import World

__all__ = [
    "OracleController",
    "TrialResult",
    "controller_config",
    "make_controller",
    "make_mapper",
    "run_trial",
]


def controller_config(
    rate_hz: float = 50.0,
    input_scale: float = 1.0,
    holding: bool = True,
    *,
    cutoff_hz: float | None = 1.0,
    threshold: float = 0.2,
    arm_gain: float = 0.25,
    max_velocity: float = 0.2,
    hand_gain: float = 1.5,
    max_rate: float = 1.0,
    release_threshold: float = 0.5,
) -> dict[str, Any]:
    """The :class:`tme.control.ControlConfig` of the study, as a dict (JSON).

    Outputs 0..3 are :data:`~tme.datasets.tmg.TELEOP_MOVEMENTS`: wrist flexion
    drives the arm forward, wrist extension backward (m/s), power grasp closes and
    fingers extension opens the hand (posture per s), each as ``gain * (a -
    threshold)`` above the threshold. All values are assumed: a 0.2 dead zone; full
    activation moves the arm at 0.2 m/s and closes the hand in about a second;
    releasing a held object takes a deliberate fingers extension above 0.5.

    Parameters
    ----------
    rate_hz : float, default=50.0
        Control rate.
    input_scale : float, default=1.0
        Factor from filtered counts to model inputs (1 / the training scale).
    holding : bool, default=True
        Holding assistance.
    cutoff_hz : float or None, default=1.0
        Low-pass of the frames (None: no filter, e.g. for an oracle).
    threshold, arm_gain, max_velocity, hand_gain, max_rate, release_threshold : float
        Command mapping.

    Returns
    -------
    dict

    Examples
    --------
    >>> from tme.experiments.teleop import controller_config
    >>> cfg = controller_config(100.0, 0.01, holding=False)
    >>> cfg["hand"]["close"]
    {'output': 2, 'threshold': 0.2, 'gain': 1.5}
    >>> cfg["holding"]
    {'enabled': False, 'release_threshold': 0.5}
    """

    def channel(output: int, gain: float) -> dict[str, Any]:
        return {"output": output, "threshold": float(threshold), "gain": float(gain)}

    return {
        "rate_hz": float(rate_hz),
        "filter": None if cutoff_hz is None else {"cutoff_hz": float(cutoff_hz)},
        "input_scale": float(input_scale),
        "arm": {
            "forward": channel(WRIST_FLEXION, arm_gain),
            "backward": channel(WRIST_EXTENSION, arm_gain),
            "max_velocity": float(max_velocity),
        },
        "hand": {
            "close": channel(POWER_GRASP, hand_gain),
            "open": channel(FINGERS_EXTENSION, hand_gain),
            "max_rate": float(max_rate),
            "posture_min": 0.0,
            "posture_max": 1.0,
            "initial_posture": 0.0,
        },
        "holding": {
            "enabled": bool(holding),
            "release_threshold": float(release_threshold),
        },
    }


def _control() -> Any:
    try:
        from ... import control
    except ImportError as exc:
        raise ImportError(
            f"tme.control (the Rust control loop) is not available: {exc}"
        ) from exc
    return control


def make_controller(model: bytes, config: dict[str, Any]) -> Any:
    """A :class:`tme.control.Controller` for model bytes and a configuration.

    The configuration goes through its JSON text (``ControlConfig.from_json``),
    as a file written by a user would.
    """
    control = _control()
    return control.Controller(
        model, control.ControlConfig.from_json(json.dumps(config))
    )


def make_mapper(config: dict[str, Any]) -> Any:
    """A :class:`tme.control.CommandMapper` for a configuration (the oracle's)."""
    control = _control()
    return control.CommandMapper(control.ControlConfig.from_dict(config))


class OracleController:
    """The command mapping fed with the participant's true muscle activations.

    A ceiling for the task: perfect decoding, no filter delay. ``mapper`` is a
    :class:`tme.control.CommandMapper` (or anything with ``step(activations,
    contact) -> command`` and ``reset()``).

    Parameters
    ----------
    mapper : CommandMapper
    participant : ScriptedParticipant
        Read at every step (its ``activation``).
    """

    def __init__(self, mapper: Any, participant: ScriptedParticipant) -> None:
        self.mapper = mapper
        self.participant = participant

    @property
    def activations(self) -> NDArray[np.float64]:
        """The activations of the last step (the true ones)."""
        return np.array(self.participant.activation)

    def step(self, frame: Any, contact: bool = False) -> Any:
        """Map the participant's current activation (the frame is ignored)."""
        return self.mapper.step(self.participant.activation, contact)

    def reset(self) -> None:
        """Reset the mapper."""
        self.mapper.reset()


@dataclass
class TrialResult:
    """One task done by one participant with one controller.

    Attributes
    ----------
    participant : int
    method : str
    task : str
        :attr:`Task.name`.
    obj, location : str
    holding : bool
    success : bool
    cause : str
        ``""`` for a success, else one of :data:`CAUSES`.
    completion_s : float
        Time of the release at the location (nan on failure).
    lift_s : float
        Time of the lift (nan if never lifted).
    grasp_attempts : int
        Contacts made before the lift (or in all, if never lifted).
    duration_s : float
        Simulated time of the trial.
    steps, invalid_inputs, failed_predictions : int
        The controller's counters (0 when it has none).
    decoding_rmse : float
        RMSE between decoded and true activations over the trial (nan if the
        controller does not expose ``activations``).
    trace : dict or None
        Per-step arrays when recorded: ``t``, ``intention``, ``activation``,
        ``decoded``, ``x``, ``posture``, ``held``, ``contact``, ``hold``.
    """

    participant: int
    method: str
    task: str
    obj: str
    location: str
    holding: bool
    success: bool
    cause: str
    completion_s: float
    lift_s: float
    grasp_attempts: int
    duration_s: float
    steps: int = 0
    invalid_inputs: int = 0
    failed_predictions: int = 0
    decoding_rmse: float = math.nan
    trace: dict[str, Any] | None = field(default=None, repr=False)


def run_trial(
    controller: Any,
    participant: ScriptedParticipant,
    world: World,
    rate_hz: float = 50.0,
    duration_s: float = 120.0,
    *,
    method: str = "",
    participant_id: int = 0,
    record: bool = False,
    return_s: float = 10.0,
) -> TrialResult:
    """Run one task in closed loop until the object is released or time is up.

    At each step: the participant's frame -> ``controller.step(frame, contact)``
    -> the world moves -> the participant sees it (delayed) and updates. After a
    successful release the loop continues up to ``return_s`` seconds (the
    participant returns to the start) and stops; after a failed one it stops.

    Parameters
    ----------
    controller : object
        ``step(frame, contact) -> command`` and ``reset()``, e.g. a
        :class:`tme.control.Controller`; optional ``activations`` and ``stats``.
    participant : ScriptedParticipant
    world : World
    rate_hz : float, default=50.0
        Control rate; must match the controller's.
    duration_s : float, default=120.0
        Time limit of the task (the paper: 2 minutes).
    method : str
        Label of the controller (for the result).
    participant_id : int
        Label of the participant (for the result).
    record : bool, default=False
        Keep per-step arrays in :attr:`TrialResult.trace`.
    return_s : float, default=10.0
        Simulated time after a success (not scored).

    Returns
    -------
    TrialResult
    """
    if not (np.isfinite(rate_hz) and rate_hz > 0):
        raise ValueError(f"rate_hz must be > 0; found {rate_hz!r}")
    if not (np.isfinite(duration_s) and duration_s > 0):
        raise ValueError(f"duration_s must be > 0; found {duration_s!r}")
    dt = 1.0 / rate_hz
    n_steps = round(duration_s * rate_hz)
    controller.reset()
    participant.reset()
    world.reset()
    has_act = hasattr(controller, "activations")
    sq_err = 0.0
    n_err = 0
    rows: dict[str, list[Any]] = {
        k: []
        for k in (
            "t",
            "intention",
            "activation",
            "decoded",
            "x",
            "posture",
            "held",
            "contact",
            "hold",
        )
    }
    stop_at = n_steps
    step = 0
    for step in range(1, n_steps + 1):
        frame = participant.frame()
        true_act = participant.activation
        cmd = controller.step(frame, world.contact)
        if has_act:
            decoded = np.asarray(controller.activations, dtype=np.float64)
            if decoded.shape == true_act.shape and np.all(np.isfinite(decoded)):
                sq_err += float(np.sum((decoded - true_act) ** 2))
                n_err += 1
        else:
            decoded = np.full(len(TELEOP_MOVEMENTS), np.nan)
        world.step(cmd, dt)
        if record:
            rows["t"].append(world.time)
            rows["intention"].append(participant.intention.copy())
            rows["activation"].append(true_act.copy())
            rows["decoded"].append(np.array(decoded, dtype=np.float64))
            rows["x"].append(world.x)
            rows["posture"].append(world.posture)
            rows["held"].append(world.held)
            rows["contact"].append(world.contact)
            rows["hold"].append(str(cmd.hold))
        participant.update(world.observe())
        if world.outcome is not None:
            if world.outcome != "success":
                break
            stop_at = min(stop_at, step + round(return_s * rate_hz))
            if participant.phase == "done" or step >= stop_at:
                break
    success = world.outcome == "success"
    cause = "" if success else (world.outcome or world.timeout_cause())
    stats = getattr(controller, "stats", None) or {}
    trace: dict[str, Any] | None = None
    if record:
        trace = {k: np.asarray(v) for k, v in rows.items() if k != "hold"}
        trace["hold"] = np.asarray(rows["hold"], dtype=str)
        trace["transitions"] = list(participant.transitions)
    return TrialResult(
        participant=int(participant_id),
        method=method,
        task=world.task.name,
        obj=world.task.obj.name,
        location=world.task.location,
        holding=world.task.holding,
        success=success,
        cause=cause,
        completion_s=world.outcome_time if success else math.nan,
        lift_s=world.lift_time,
        grasp_attempts=world.grasp_attempts,
        duration_s=step * dt,
        steps=int(stats.get("steps", 0)),
        invalid_inputs=int(stats.get("invalid_inputs", 0)),
        failed_predictions=int(stats.get("failed_predictions", 0)),
        decoding_rmse=math.sqrt(sq_err / (n_err * len(TELEOP_MOVEMENTS)))
        if n_err
        else math.nan,
        trace=trace,
    )
