"""The simulated teleoperation study of the TME paper (Tables III and IV).

Jaquier, Haschke and Calinon (arXiv 1902.11104) let participants wearing the tactile
bracelet drive a robot arm and hand in real time: wrist flexion / extension move the
arm forward / backward, power grasp / fingers extension close / open the hand, each
proportionally above a threshold, and a *holding assistance* keeps the grasp once the
fingertips sense contact until a fingers-extension command releases it. Each
participant did 8 tasks of 2 minutes with 3 objects (a chips cylinder, a thin wood
stick, a PET bottle): each object to location A and to B with holding assistance,
and the bottle to A and B once more without it. The paper found TME usable for this
task. We cannot run people, so this module runs **virtual participants** in a
**simulated world**; its numbers are therefore not the paper's.

The world (:class:`World`, :class:`WorldConfig`)
-------------------------------------------------
A 1-D arm moves along the table: start at 0 m, the objects wait at the pick-up place
0.30 m, location A is 0.55 m (0.25 m beyond the pick-up place, reached by moving
*forward*, wrist flexion) and location B is 0.05 m (0.25 m back, wrist extension);
the arm is limited to [-0.10, 0.70] m. The arm integrates the commanded velocity.
The hand posture ``h`` (0 open .. 1 closed) is the controller's posture command; the
aperture between the fingers is ``0.11 m * (1 - h)``. Objects (:data:`OBJECTS`):
chips cylinder 7.5 cm, thin wood stick 1.5 cm, PET bottle 6.5 cm in diameter. An
object of diameter ``D`` touches the fingers at the contact posture
``h_c = 1 - D / 0.11``.

Rules (all *assumed*, stated once here and in :class:`WorldConfig`):

- **Enclosing and contact.** The hand encloses the object when it is within the
  grasp tolerance of the object's place, ``(0.11 m - D) / 2 + 1 cm`` (the object
  fits between the open fingers, which centre it as they close), with the fingers
  open wider than the object (``h < h_c``). Contact is reported (to the controller's
  holding assistance) while the hand encloses the object and ``h >= h_c``. Closing
  away from the object, or arriving with the hand already closed, gives no contact.
- **Grip.** In contact, a grip level ``F`` (0..1) follows a first-order response
  (time constant 0.2 s) towards 1 while the grip is *powered* and towards 0 while it
  is not. It is powered while the holding assistance holds the object (command
  ``hold == "holding"``) or, without it, while the command keeps closing the hand
  (``hand_rate >= 0.1 /s``: the close activation persists above the threshold and
  above the open activation). Without holding assistance a grasp therefore needs the
  close activation to persist; crosstalk that lowers the decoded close activation or
  raises the decoded open activation (e.g. from wrist movements) weakens the grip.
- **Grasp (lift).** The object is lifted when ``F >= 0.7`` and the fingers press
  into it, ``h >= h_c + 0.04`` (enough grasp activation, for long enough).
- **Drop / release.** A lifted object moves with the hand. It leaves the hand when
  the hand opens (``h < h_c``) or the grip weakens (``F < 0.3``, e.g. 0.24 s without
  power from full grip). Released within 5 cm of the task's location, the task
  succeeds; anywhere else it fails. A dropped object is not picked up again.
- **Failure causes** (Table IV): *grasping* when the object was never lifted in the
  time; *moving* when it left the hand (or the time ran out) before the arm had
  reached the location's 5 cm zone while holding it; *releasing* when the arm had
  reached the zone holding the object but the object was not released inside it.
- **Completion time**: from the start of the task to the release at the location.

The participant (:class:`ScriptedParticipant`, :class:`ParticipantSettings`)
-------------------------------------------------------------------------------
An :class:`~tme.datasets.tmg.Anatomy` of the four teleoperation movements
(:data:`~tme.datasets.tmg.TELEOP_MOVEMENTS`). The intention follows a plan — reach
the object (opening the hand first if needed), grasp, transport to A or B, release,
return to the start — with feedback on the world as seen ``lag_s`` (0.3 s) earlier.
One movement at a time where the task allows it. The arm is moved by intermittent
control: a wrist movement at a level that grows with the remaining distance
(predicted ``anticipation_s`` ahead from the seen velocity) until the arm is about
to reach the goal, then relax, wait until the arm is seen still and correct if
needed; the level of corrections is learned during the task (lowered after an
overshoot, raised when a correction does not move the arm). An action that makes no
visible progress (the arm does not move, the hand does not close or open) is pushed
harder, 0.1 more activation every 0.8 s. A grasp that does not lift the object
within a while, or once the hand is fully closed, is given up: the hand is opened
and the reach repeated. With holding assistance the participant relaxes the grasp
once the object is lifted; without it the participant keeps a holding activation
(0.7) on power grasp while moving the wrist (a combined contraction the training
data never contain). The muscles follow the intention (plus a small tremor, an
Ornstein-Uhlenbeck process) through a first-order response (``response_tau_s``,
0.3 s), and the frames are the anatomy's forward model of that activation with
sensor noise. For the task session the bracelet is displaced once, by a fresh draw
of the simulator's between-session shift (s.d. 0.5 taxel per axis), relative to the
training session. The participant's settings are the same for every method and
were chosen so that the tasks succeed with perfect decoding (the ``oracle``). Two
behaviours were added after the first closed-loop runs: the wait-and-correct arm
control (a continuous proportional policy oscillated around the goal with RR, whose
decoded activations overshoot) and the push on stalled actions (with TME's weaker
decoded wrist activations the arm crept for a minute); both are what a person would
do, and neither looks at which decoder is used.

Training (per participant, :func:`train_models`)
------------------------------------------------
A training recording of the teleoperation protocol
(:data:`~tme.datasets.tmg.TELEOP_PROTOCOL`: 4 movements x 3 repetitions, 2 s
transitions, 6 s activation, 4 s relaxation) at the control rate. Frames are
low-passed as online (1st-order Butterworth, 1 Hz, the controller's filter) and
divided by one scale (the std of the centred training frames); the estimators centre
the inputs themselves and store the mean in the model file. Models are fitted on the
activation and relaxation samples as in :mod:`tme.experiments.tmg` (whose grouped-CV
helper is reused): ``RR`` is vector ridge regression (:class:`tme.TensorRidge` on
flattened frames, ``alpha`` by 3-fold CV grouped by repetition) and ``TME`` is
:class:`tme.TensorMixtureOfExperts` on the 8 x 40 frames with 4 experts started from
the movement labels, (gate, expert) ranks fixed or by the same CV. Their test RMSE on
the recording's transitions is reported too.

The loop (:func:`run_trial`)
----------------------------
Each model is written to model bytes (``est.to_bytes()``) and loaded into a
:class:`tme.control.Controller` (filter -> Rust predictor -> command mapping with
holding assistance) configured by :func:`controller_config` (JSON); the same
configuration for both methods. At every step of the control rate (50 Hz) the
participant's frame goes to ``controller.step(frame, contact)``, the command moves
the world, and the participant updates its intention. An ``oracle`` controller
(:class:`OracleController`: the same command mapping fed with the participant's
true muscle activations) gives the ceiling of the task for this participant model.
Sensor noise and tremor are drawn from one stream per (participant, task), the same
for every method.

Command line::

    tme teleop [--participants N] [--quick] [--seed S] [--out DIR] [--quiet]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
import warnings
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from ..datasets.tmg import (
    TELEOP_MOVEMENTS,
    TELEOP_PROTOCOL,
    Anatomy,
    TMGParameters,
    preprocess,
    simulate_recording,
)
from ..mixture import TensorMixtureOfExperts
from ..ridge import TensorRidge
from ._report import markdown_table, progress_lines, pyplot, write_rows_csv
from .tmg import _choose, _even, _rmse

__all__ = [
    "CAUSES",
    "CSV_COLUMNS",
    "METHODS",
    "OBJECTS",
    "PLAN",
    "QUICK",
    "TASKS",
    "GraspObject",
    "Observation",
    "OracleController",
    "ParticipantSettings",
    "ScriptedParticipant",
    "Task",
    "TeleopResult",
    "TrainedModels",
    "TrialResult",
    "World",
    "WorldConfig",
    "controller_config",
    "describe",
    "failure_counts",
    "main",
    "make_controller",
    "plot_trial",
    "run_cli",
    "run_teleop",
    "run_trial",
    "table_failures",
    "table_rows",
    "table_success",
    "table_times",
    "table_training",
    "train_models",
    "write_csv",
]

#: Failure causes of Table IV.
CAUSES = ("grasping", "moving", "releasing")
# Output (stimulus column) of each degree of freedom.
_WF, _WE, _PG, _FE = (TELEOP_MOVEMENTS.index(m) for m in TELEOP_MOVEMENTS)
_N = len(TELEOP_MOVEMENTS)


# ----------------------------------------------------------------------- world


@dataclass(frozen=True)
class GraspObject:
    """An object of the tasks: a cylinder of a given diameter.

    Parameters
    ----------
    name : str
        Short name (in tables and files).
    diameter_m : float
        Diameter (m) the fingers close around.
    label : str
        Long name.
    """

    name: str
    diameter_m: float
    label: str


#: The three objects of the paper; diameters assumed (a chips can, a thin stick, a
#: 0.5 l bottle).
OBJECTS = (
    GraspObject("chips", 0.075, "chips cylinder"),
    GraspObject("stick", 0.015, "thin wood stick"),
    GraspObject("bottle", 0.065, "PET bottle"),
)


@dataclass(frozen=True)
class Task:
    """One task: bring ``obj`` to ``location`` ("A" or "B"), with or without
    holding assistance."""

    obj: GraspObject
    location: str
    holding: bool

    @property
    def name(self) -> str:
        """E.g. ``"bottle->A"`` or ``"bottle->A (no assist)"``."""
        return f"{self.obj.name}->{self.location}" + (
            "" if self.holding else " (no assist)"
        )


#: The paper's 8 tasks, in order: each object to A and B with holding assistance,
#: then the bottle to A and B without it.
TASKS = (
    *(Task(o, loc, True) for o in OBJECTS for loc in ("A", "B")),
    Task(OBJECTS[2], "A", False),
    Task(OBJECTS[2], "B", False),
)


@dataclass(frozen=True)
class WorldConfig:
    """Geometry and rules of the simulated world (module docstring; all assumed).

    Parameters
    ----------
    start_m, object_m, location_a_m, location_b_m : float
        Arm start, pick-up place, locations A and B along the table (m).
    arm_min_m, arm_max_m : float
        Limits of the arm (m).
    open_aperture_m : float
        Aperture of the open hand (m); posture ``h`` gives ``open * (1 - h)``.
    grasp_slack_m : float
        Added to ``(open - D) / 2`` for the grasp tolerance (m).
    place_tolerance_m : float
        Half-width of a location's zone (m).
    squeeze : float
        Posture beyond the contact posture needed to lift.
    grip_tau_s : float
        Time constant of the grip level (s).
    grip_lift, grip_hold : float
        Grip level needed to lift, and below which a held object slips.
    grip_rate : float
        Closing rate command (1/s) that powers the grip without holding assistance.

    Examples
    --------
    >>> from tme.experiments.teleop import OBJECTS, WorldConfig
    >>> w = WorldConfig()
    >>> round(w.contact_posture(OBJECTS[1]), 3), round(w.grasp_tolerance(OBJECTS[0]), 4)
    (0.864, 0.0275)
    """

    start_m: float = 0.0
    object_m: float = 0.30
    location_a_m: float = 0.55
    location_b_m: float = 0.05
    arm_min_m: float = -0.10
    arm_max_m: float = 0.70
    open_aperture_m: float = 0.11
    grasp_slack_m: float = 0.01
    place_tolerance_m: float = 0.05
    squeeze: float = 0.04
    grip_tau_s: float = 0.2
    grip_lift: float = 0.7
    grip_hold: float = 0.3
    grip_rate: float = 0.1

    def location(self, name: str) -> float:
        """Position (m) of location ``"A"`` or ``"B"``."""
        if name == "A":
            return self.location_a_m
        if name == "B":
            return self.location_b_m
        raise ValueError(f"location must be 'A' or 'B'; found {name!r}")

    def contact_posture(self, obj: GraspObject) -> float:
        """Posture at which the fingers touch ``obj``: ``1 - D / open``."""
        return 1.0 - obj.diameter_m / self.open_aperture_m

    def grasp_tolerance(self, obj: GraspObject) -> float:
        """Distance (m) from the object's place within which the hand encloses it."""
        return max(0.0, (self.open_aperture_m - obj.diameter_m) / 2) + (
            self.grasp_slack_m
        )


class Observation(NamedTuple):
    """What the participant sees of the world at one instant."""

    time: float
    x: float
    v: float
    posture: float
    held: bool
    contact: bool
    object_x: float


class World:
    """The arm, the hand and one object, stepped by controller commands.

    Parameters
    ----------
    task : Task
    config : WorldConfig, optional

    Attributes
    ----------
    x, v : float
        Arm position (m) and velocity (m/s).
    posture : float
        Hand posture command (0 open, 1 closed).
    object_x : float
        Position of the object (its place, the hand's while held, or where it fell).
    held, contact, lifted, reached : bool
        Object in the hand; fingers on the object (reported to the controller);
        the object was lifted once; the arm reached the location's zone holding it.
    grip : float
        Grip level (0..1).
    outcome : str or None
        ``"success"`` or a cause of :data:`CAUSES` once the object left the hand.
    grasp_attempts : int
        Contacts made with the object before the lift.

    Examples
    --------
    >>> from types import SimpleNamespace as Cmd
    >>> from tme.experiments.teleop import TASKS, World
    >>> world = World(TASKS[0])              # chips to A, holding assistance
    >>> world.x = world.config.object_m      # the hand at the object, open
    >>> close = Cmd(arm_velocity=0.0, hand_rate=1.0, hand_posture=0.1,
    ...             hold="free", valid=True)
    >>> world.step(close, 0.02), world.contact
    (None, False)
    >>> holding = Cmd(arm_velocity=0.0, hand_rate=0.0, hand_posture=0.5,
    ...               hold="holding", valid=True)
    >>> events = [world.step(holding, 0.02) for _ in range(50)]
    >>> "lift" in events, world.held
    (True, True)
    """

    def __init__(self, task: Task, config: WorldConfig | None = None) -> None:
        self.task = task
        self.config = WorldConfig() if config is None else config
        c = self.config
        self.target_x = c.location(task.location)
        self.contact_posture = c.contact_posture(task.obj)
        self.tolerance = c.grasp_tolerance(task.obj)
        self.reset()

    def reset(self) -> None:
        """Arm at the start, hand open, object at its place."""
        c = self.config
        self.time = 0.0
        self.x = c.start_m
        self.v = 0.0
        self.posture = 0.0
        self.object_x = c.object_m
        self.held = False
        self.contact = False
        self.around = False
        self.grip = 0.0
        self.lifted = False
        self.reached = False
        self.outcome: str | None = None
        self.outcome_time = math.nan
        self.lift_time = math.nan
        self.release_x = math.nan
        self.grasp_attempts = 0

    def observe(self) -> Observation:
        """The current state as seen by the participant."""
        return Observation(
            self.time,
            self.x,
            self.v,
            self.posture,
            self.held,
            self.contact,
            self.object_x,
        )

    def step(self, command: Any, dt: float) -> str | None:
        """Apply one command for ``dt`` seconds.

        Parameters
        ----------
        command : object
            With ``arm_velocity`` (m/s), ``hand_rate`` (1/s), ``hand_posture``
            (0..1), ``hold`` (``"free"``, ``"holding"`` or ``"releasing"``) and
            ``valid`` (a :class:`tme.control.Command`).
        dt : float
            Step (s).

        Returns
        -------
        str or None
            ``"lift"`` when the object is lifted, ``"release"`` when it leaves
            the hand, else None.
        """
        c = self.config
        self.time += dt
        v = float(command.arm_velocity) if command.valid else 0.0
        x = min(max(self.x + v * dt, c.arm_min_m), c.arm_max_m)
        self.v = (x - self.x) / dt
        self.x = x
        h = float(command.hand_posture)
        self.posture = h
        hc = self.contact_posture
        powered = command.hold == "holding" or command.hand_rate >= c.grip_rate
        k = 1.0 - math.exp(-dt / c.grip_tau_s) if c.grip_tau_s > 0 else 1.0
        if self.held:
            self.object_x = x
            self.grip += ((1.0 if powered else 0.0) - self.grip) * k
            if abs(x - self.target_x) <= c.place_tolerance_m:
                self.reached = True
            if h < hc or self.grip < c.grip_hold:
                self.held = self.contact = self.around = False
                self.grip = 0.0
                self.release_x = x
                self.outcome_time = self.time
                if abs(x - self.target_x) <= c.place_tolerance_m:
                    self.outcome = "success"
                else:
                    self.outcome = "releasing" if self.reached else "moving"
                return "release"
            return None
        if self.outcome is not None:  # the object lies where it fell
            self.contact = False
            return None
        if abs(x - self.object_x) > self.tolerance:
            self.around = False
        elif h < hc:
            self.around = True
        was = self.contact
        self.contact = self.around and h >= hc
        if not self.contact:
            self.grip = 0.0
            return None
        if not was:
            self.grasp_attempts += 1
        self.grip += ((1.0 if powered else 0.0) - self.grip) * k
        if self.grip >= c.grip_lift and h - hc >= c.squeeze:
            self.held = self.lifted = True
            self.lift_time = self.time
            return "lift"
        return None

    def timeout_cause(self) -> str:
        """Failure cause when the time runs out with no outcome."""
        if not self.lifted:
            return "grasping"
        return "releasing" if self.reached else "moving"


# ----------------------------------------------------------------- participant


@dataclass(frozen=True)
class ParticipantSettings:
    """How the scripted participant acts (module docstring; all assumed).

    Parameters
    ----------
    lag_s : float
        Visual feedback delay (s): the participant acts on the world as it was.
    response_tau_s : float
        Time constant (s) of the muscles following the intention.
    anticipation_s : float
        The participant predicts the arm this far ahead (s) from its seen velocity.
    move_min, move_max : float
        Wrist activation near and far (beyond ``slow_m``) from the goal.
    slow_m, stop_m : float
        Distances (m): full level beyond ``slow_m``; relax within ``stop_m``.
    arrive_m, still_mps, settle_s : float
        At the goal: within ``arrive_m`` (m) of it and seen slower than
        ``still_mps`` (m/s) for ``settle_s`` (s). A new movement also starts only
        once the arm has settled (intermittent control: move, stop, look, correct).
    correction_level : float
        Wrist activation of a correction (goal nearer than ``slow_m``); multiplied
        by ``correction_down`` after a correction that overshoots and by
        ``correction_up`` after one that does not move the arm (the participant
        learns the interface's gain during the task).
    correction_min, correction_max : float
        Bounds of the learned correction level.
    stall_s, effort_step : float
        When an action makes no visible progress for ``stall_s`` (s) — the arm
        does not move, the hand does not close or open — the participant pushes
        harder: ``effort_step`` is added to the action's level (up to 1). The
        extra effort is dropped when the next action starts.
    grasp_level, hold_level, open_level : float
        Power grasp to close, power grasp kept while moving without holding
        assistance, fingers extension to open or release.
    open_posture : float
        The hand counts as open below this posture.
    closed_wait_s, grasp_timeout_s : float
        A grasp is given up after this long fully closed without a lift, or after
        this long in all.
    tremor_sd, tremor_tau_s : float
        Ornstein-Uhlenbeck fluctuation added to each active intention.

    Examples
    --------
    >>> from tme.experiments.teleop import ParticipantSettings
    >>> ParticipantSettings().hold_level
    0.7
    """

    lag_s: float = 0.3
    response_tau_s: float = 0.3
    anticipation_s: float = 0.6
    move_min: float = 0.45
    move_max: float = 0.85
    slow_m: float = 0.10
    stop_m: float = 0.01
    arrive_m: float = 0.02
    still_mps: float = 0.01
    settle_s: float = 0.3
    correction_level: float = 0.45
    correction_down: float = 0.8
    correction_up: float = 1.2
    correction_min: float = 0.22
    correction_max: float = 0.85
    stall_s: float = 0.8
    effort_step: float = 0.1
    grasp_level: float = 0.85
    hold_level: float = 0.7
    open_level: float = 0.8
    open_posture: float = 0.1
    closed_wait_s: float = 1.0
    grasp_timeout_s: float = 6.0
    tremor_sd: float = 0.03
    tremor_tau_s: float = 0.5

    @classmethod
    def from_parameters(cls, parameters: TMGParameters) -> ParticipantSettings:
        """Settings with the simulator's lag and response time constant."""
        return cls(lag_s=parameters.lag_s, response_tau_s=parameters.response_tau_s)


#: Phases of the plan, in order (``reopen`` interrupts a failed grasp).
PLAN = ("reach", "grasp", "reopen", "transport", "release", "return", "done")


class ScriptedParticipant:
    """A virtual participant doing one task: plan, feedback, muscles and frames.

    Parameters
    ----------
    anatomy : Anatomy
        The participant's forearm under the bracelet in the task session, with
        the movements :data:`~tme.datasets.tmg.TELEOP_MOVEMENTS`.
    task : Task
    rate_hz : float
        Control rate (one :meth:`update` per step).
    settings : ParticipantSettings, optional
    random_state : numpy Generator, int or None
        Tremor and sensor noise.
    config : WorldConfig, optional
        The world the participant knows (places, tolerances).

    Attributes
    ----------
    phase : str
        Current phase of :data:`PLAN`.
    intention, activation : ndarray of shape (4,)
        Intended and actual muscle activation (:data:`TELEOP_MOVEMENTS` order).

    Examples
    --------
    >>> import numpy as np
    >>> from tme.datasets.tmg import TELEOP_MOVEMENTS, Anatomy
    >>> from tme.experiments.teleop import TASKS, ScriptedParticipant, World
    >>> anatomy = Anatomy.draw(0, random_state=0, movements=TELEOP_MOVEMENTS)
    >>> person = ScriptedParticipant(anatomy, TASKS[0], 50.0, random_state=0)
    >>> world = World(TASKS[0])
    >>> person.frame().shape
    (8, 40)
    >>> for _ in range(50):                  # one second at 50 Hz
    ...     person.update(world.observe())
    >>> person.phase, bool(person.activation[0] > 0.5)   # flexing the wrist
    ('reach', True)
    """

    def __init__(
        self,
        anatomy: Anatomy,
        task: Task,
        rate_hz: float = 50.0,
        settings: ParticipantSettings | None = None,
        random_state: Any = None,
        config: WorldConfig | None = None,
    ) -> None:
        if tuple(anatomy.movements) != TELEOP_MOVEMENTS:
            raise ValueError(
                f"the anatomy must have the movements {TELEOP_MOVEMENTS}; found "
                f"{anatomy.movements}"
            )
        if not (np.isfinite(rate_hz) and rate_hz > 0):
            raise ValueError(f"rate_hz must be > 0; found {rate_hz!r}")
        self.anatomy = anatomy
        self.task = task
        self.settings = ParticipantSettings() if settings is None else settings
        self.config = WorldConfig() if config is None else config
        self.rng = np.random.default_rng(random_state)
        self.dt = 1.0 / float(rate_hz)
        s = self.settings
        self._lag = max(0, round(s.lag_s * rate_hz))
        self._alpha = (
            1.0 - math.exp(-self.dt / s.response_tau_s) if s.response_tau_s > 0 else 1.0
        )
        decay = math.exp(-self.dt / s.tremor_tau_s) if s.tremor_tau_s > 0 else 0.0
        self._tremor_decay = decay
        self._tremor_scale = s.tremor_sd * math.sqrt(1.0 - decay * decay)
        self._target = self.config.location(task.location)
        self._tolerance = self.config.grasp_tolerance(task.obj)
        self.reset()

    def reset(self) -> None:
        """Back to the start of the plan, muscles at rest."""
        self.phase = "reach"
        self.phase_time = 0.0
        self.intention = np.zeros(_N)
        self.activation = np.zeros(_N)
        self._tremor = np.zeros(_N)
        self._history: deque[Observation] = deque(maxlen=self._lag + 1)
        self._closed_time = 0.0
        self._still_time = 0.0
        self._move_dir = 0  # +1 forward, -1 backward, 0 stopped
        self._move_correction = False
        self._move_start = 0.0
        self._last_dir = 0
        self._last_correction = False
        self._correction = self.settings.correction_level
        self._effort = 0.0
        self._stall_time = 0.0
        self._seen_posture = 0.0
        self._moving = self._closing = self._opening = False
        self.transitions: list[tuple[float, str]] = [(0.0, "reach")]
        self._time = 0.0

    def frame(self) -> NDArray[np.float64]:
        """The bracelet's raw frame (8, 40) for the current activation."""
        return self.anatomy.frames(self.activation, self.rng)

    def _enter(self, phase: str) -> None:
        self.phase = phase
        self.phase_time = 0.0
        self._closed_time = 0.0
        self._effort = self._stall_time = 0.0
        self.transitions.append((self._time, phase))

    def _push(self, progress: bool) -> float:
        """Extra effort of the current action: grows while it makes no progress."""
        if progress:
            self._stall_time = 0.0
        else:
            self._stall_time += self.dt
            if self._stall_time > self.settings.stall_s:
                self._effort += self.settings.effort_step
                self._stall_time = 0.0
        return self._effort

    def _arm(self, goal: float, o: Observation) -> tuple[float, float, bool]:
        """Wrist flexion / extension levels towards ``goal``, and arrived?

        Intermittent control: a movement runs until the arm, predicted
        ``anticipation_s`` ahead, is within ``stop_m`` of the goal or past it;
        then the participant relaxes and waits for the arm to settle before
        judging the position and, if needed, correcting.
        """
        s = self.settings
        settled = self._still_time >= s.settle_s
        d_now = goal - o.x
        if self._move_dir != 0:
            d = goal - (o.x + o.v * s.anticipation_s)
            if abs(d) <= s.stop_m or (d > 0) != (self._move_dir > 0):
                self._last_dir, self._last_correction = (
                    self._move_dir,
                    self._move_correction,
                )
                self._move_dir = 0
            else:
                if self._move_correction:
                    level = self._correction
                else:
                    level = s.move_min + (s.move_max - s.move_min) * min(
                        1.0, (abs(d) - s.stop_m) / s.slow_m
                    )
                level = min(1.0, level + self._push(self._moving))
                return (level, 0.0, False) if d > 0 else (0.0, level, False)
        if abs(d_now) <= s.arrive_m:
            return 0.0, 0.0, settled
        if settled:
            if self._last_correction:  # learn from the last correction
                if (d_now > 0) != (self._last_dir > 0):
                    self._correction *= s.correction_down
                elif abs(o.x - self._move_start) < 0.25 * s.arrive_m:
                    self._correction *= s.correction_up
                self._correction = min(
                    max(self._correction, s.correction_min), s.correction_max
                )
                self._last_correction = False
            self._move_dir = 1 if d_now > 0 else -1
            self._move_correction = abs(d_now) < s.slow_m
            self._move_start = o.x
            self._effort = self._stall_time = 0.0
        return 0.0, 0.0, False

    def decide(self, o: Observation) -> NDArray[np.float64]:
        """Intention (4,) for the seen world ``o``; may move to the next phase."""
        s = self.settings
        i = np.zeros(_N)
        ph = self.phase
        if ph == "reach":
            if o.posture > s.open_posture:  # one movement at a time: open first
                i[_FE] = min(1.0, s.open_level + self._push(self._opening))
            else:
                i[_WF], i[_WE], arrived = self._arm(o.object_x, o)
                if arrived:
                    self._enter("grasp")
        elif ph == "grasp":
            if o.held:
                self._enter("transport")
                return self.decide(o)
            i[_PG] = min(1.0, s.grasp_level + self._push(self._closing))
            if o.posture >= 0.97:
                self._closed_time += self.dt
            drifted = not o.contact and abs(o.x - o.object_x) > self._tolerance
            if (
                drifted
                or self._closed_time > s.closed_wait_s
                or self.phase_time > s.grasp_timeout_s
            ):
                self._enter("reopen")
        elif ph == "reopen":
            i[_FE] = min(1.0, s.open_level + self._push(self._opening))
            if o.posture < s.open_posture:
                self._enter("reach")
        elif ph == "transport":
            if not o.held:
                self._enter("return")
                return self.decide(o)
            i[_WF], i[_WE], arrived = self._arm(self._target, o)
            if not self.task.holding:
                i[_PG] = s.hold_level
            if arrived:
                self._enter("release")
        elif ph == "release":
            if not o.held:
                self._enter("return")
                return self.decide(o)
            if abs(o.x - self._target) > 0.8 * self.config.place_tolerance_m:
                self._enter("transport")
                return self.decide(o)
            i[_FE] = min(1.0, s.open_level + self._push(self._opening))
        elif ph == "return":
            i[_WF], i[_WE], arrived = self._arm(self.config.start_m, o)
            if arrived:
                self._enter("done")
        return i

    def update(self, observation: Observation) -> None:
        """One control step: see the world (delayed), decide, move the muscles."""
        self._history.append(observation)
        seen = self._history[0]  # lag steps ago (the oldest at the start)
        s = self.settings
        still = abs(seen.v) <= s.still_mps
        self._still_time = self._still_time + self.dt if still else 0.0
        # Visible progress of the current action, for the effort (_push).
        self._moving = not still
        self._closing = seen.posture > self._seen_posture + 1e-9 or seen.held
        self._opening = seen.posture < self._seen_posture - 1e-9
        self._seen_posture = seen.posture
        self.intention = self.decide(seen)
        self._tremor = self._tremor_decay * self._tremor + (
            self._tremor_scale * self.rng.standard_normal(_N)
        )
        active = self.intention > 0
        target = np.clip(self.intention + self._tremor * active, 0.0, 1.0)
        self.activation = self.activation + self._alpha * (target - self.activation)
        self.phase_time += self.dt
        self._time += self.dt


# ------------------------------------------------------------------ controllers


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
            "forward": channel(_WF, arm_gain),
            "backward": channel(_WE, arm_gain),
            "max_velocity": float(max_velocity),
        },
        "hand": {
            "close": channel(_PG, hand_gain),
            "open": channel(_FE, hand_gain),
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
        from .. import control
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


# ----------------------------------------------------------------------- trial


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
            decoded = np.full(_N, np.nan)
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
        decoding_rmse=math.sqrt(sq_err / (n_err * _N)) if n_err else math.nan,
        trace=trace,
    )


# -------------------------------------------------------------------- training


@dataclass
class TrainedModels:
    """The models of one participant, trained on its teleoperation recording.

    Attributes
    ----------
    models : dict
        Method -> fitted estimator (``"TME"``, ``"RR"``).
    model_bytes : dict
        Method -> model file bytes (``est.to_bytes()``).
    scale : float
        Divisor of the filtered counts (model input = filtered / scale).
    hyperparameters : dict
        Method -> chosen hyperparameters.
    cv : dict
        Method -> how they were chosen.
    offline_rmse : dict
        Method -> RMSE on the recording's transitions (the paper's offline test).
    train_time : dict
        Method -> seconds (CV included).
    warnings : dict
        Method -> warning categories raised while fitting.
    n_train : int
        Training samples used.
    """

    models: dict[str, Any]
    model_bytes: dict[str, bytes]
    scale: float
    hyperparameters: dict[str, dict[str, Any]]
    cv: dict[str, str]
    offline_rmse: dict[str, float]
    train_time: dict[str, float]
    warnings: dict[str, tuple[str, ...]]
    n_train: int


def train_models(
    anatomy: Anatomy,
    rate_hz: float = 50.0,
    random_state: Any = None,
    *,
    rr_alphas: Sequence[float] = (1e-2, 1e-1, 1.0, 10.0, 100.0),
    tme_ranks: Sequence[tuple[int, int]] = ((2, 2),),
    cv_folds: int = 3,
    max_train: int | None = None,
    cutoff_hz: float = 1.0,
    seed: int | None = 0,
) -> TrainedModels:
    """Record the teleoperation protocol and fit TME and RR on it.

    Parameters
    ----------
    anatomy : Anatomy
        The participant (teleoperation movements), in the training session.
    rate_hz : float, default=50.0
        Rate of the recording (the control rate, so that the filter matches).
    random_state : numpy Generator, int or None
        Session shifts and sensor noise of the recording.
    rr_alphas : sequence of float
        Penalties tried for RR (grouped CV when more than one).
    tme_ranks : sequence of (int, int), default=((2, 2),)
        (gate, expert) ranks tried for TME.
    cv_folds : int, default=3
        Folds, grouped by repetition of the movement sequence.
    max_train : int or None, default=None
        Training samples used at most, evenly in time (None: all, 6000 at 50 Hz).
    cutoff_hz : float, default=1.0
        Low-pass of the frames (the controller's).
    seed : int or None, default=0
        Seed of the estimators.

    Returns
    -------
    TrainedModels
    """
    rec = simulate_recording(anatomy, TELEOP_PROTOCOL, rate_hz, random_state)
    X = preprocess(rec, cutoff_hz=cutoff_hz, center=False)
    train = rec.phase != "transition"
    Xtr, Ytr, labels = X[train], rec.stimulus[train], rec.movement[train]
    stamps = rec.timestamps[train]
    rows = _even(len(Xtr), max_train)
    Xtr, Ytr, labels, stamps = Xtr[rows], Ytr[rows], labels[rows], stamps[rows]
    scale = float((Xtr - Xtr.mean(axis=0)).std()) or 1.0
    Xtr = Xtr / scale
    Xte, Yte = X[~train] / scale, rec.stimulus[~train]
    cycle = np.floor(stamps / TELEOP_PROTOCOL.cycle_s).astype(np.int64)
    groups = cycle // len(TELEOP_MOVEMENTS)
    n = len(Xtr)
    out = TrainedModels({}, {}, scale, {}, {}, {}, {}, {}, n)
    k = len(TELEOP_MOVEMENTS)
    specs: dict[str, tuple[Callable[..., Any], list[dict[str, Any]], NDArray, dict]] = {
        "TME": (
            lambda **kw: TensorMixtureOfExperts(
                n_experts=k, init="labels", random_state=seed, **kw
            ),
            [{"gate_rank": int(g), "expert_rank": int(e)} for g, e in tme_ranks],
            Xtr,
            {"init_labels": labels},
        ),
        "RR": (
            lambda **kw: TensorRidge(rank=1, random_state=seed, **kw),
            [{"alpha": float(a)} for a in rr_alphas],
            Xtr.reshape(n, -1),
            {},
        ),
    }
    for method, (make, grid, Xin, fit_params) in specs.items():
        if not grid:
            raise ValueError(f"the candidate grid of {method} is empty")
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            t0 = time.perf_counter()
            est, params, cv = _choose(
                make, grid, Xin, Ytr, groups, cv_folds, fit_params
            )
            out.train_time[method] = time.perf_counter() - t0
        out.warnings[method] = tuple(sorted({w.category.__name__ for w in caught}))
        out.models[method] = est
        out.model_bytes[method] = est.to_bytes()
        out.hyperparameters[method] = params
        out.cv[method] = cv
        test_in = Xte if method == "TME" else Xte.reshape(len(Xte), -1)
        out.offline_rmse[method] = _rmse(est.predict(test_in), Yte)
    return out


# ------------------------------------------------------------------------- run


@dataclass
class TeleopResult:
    """Settings, per-participant training and every trial of a study.

    Attributes
    ----------
    n_participants, methods, rate_hz, task_s, seed, tme_ranks, rr_alphas, max_train
        The arguments of :func:`run_teleop`.
    trials : list of TrialResult
        Participants, then methods, then tasks, in order.
    training : list of dict
        Per participant: hyperparameters, offline RMSE, training time, warnings.
    traces : dict
        Method -> trace of the plotted trial (participant 0, ``plot_task``).
    plot_task : str
        The task whose traces were recorded.
    total_time : float
        Seconds of the whole run.
    """

    n_participants: int
    methods: tuple[str, ...]
    rate_hz: float
    task_s: float
    seed: int | None
    tme_ranks: tuple[tuple[int, int], ...]
    rr_alphas: tuple[float, ...]
    max_train: int | None
    trials: list[TrialResult] = field(default_factory=list)
    training: list[dict[str, Any]] = field(default_factory=list)
    traces: dict[str, dict[str, Any]] = field(default_factory=dict, repr=False)
    plot_task: str = ""
    total_time: float = 0.0


#: Methods of the study, in table order (``oracle``: true activations).
METHODS = ("TME", "RR", "oracle")
#: Settings of ``--quick``.
QUICK: dict[str, Any] = {
    "n_participants": 1,
    "task_s": 40.0,
    "max_train": 1000,
    "rr_alphas": (1.0,),
    "tme_ranks": ((2, 2),),
}


def _check_int(name: str, value: Any, low: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"{name} must be an integer; found {value!r}")
    if value < low:
        raise ValueError(f"{name} must be >= {low}; found {value}")
    return int(value)


def run_teleop(
    n_participants: int = 9,
    methods: Sequence[str] = METHODS,
    rate_hz: float = 50.0,
    task_s: float = 120.0,
    seed: int | None = 0,
    *,
    tasks: Sequence[Task] = TASKS,
    tme_ranks: Sequence[tuple[int, int]] = ((2, 2),),
    rr_alphas: Sequence[float] = (1e-2, 1e-1, 1.0, 10.0, 100.0),
    max_train: int | None = None,
    parameters: TMGParameters | None = None,
    settings: ParticipantSettings | None = None,
    world: WorldConfig | None = None,
    controller_factory: Callable[[bytes, dict[str, Any]], Any] | None = None,
    mapper_factory: Callable[[dict[str, Any]], Any] | None = None,
    plot_task: int = 7,
    progress: Callable[[str], None] | None = None,
) -> TeleopResult:
    """Train TME and RR per virtual participant and run the 8 tasks with each.

    Parameters
    ----------
    n_participants : int, default=9
        Virtual participants 0 .. n - 1 (teleoperation anatomies).
    methods : sequence of str, default=("TME", "RR", "oracle")
        Controllers; ``"oracle"`` maps the true activations (no training).
    rate_hz : float, default=50.0
        Control rate (and rate of the training recording).
    task_s : float, default=120.0
        Time limit per task (the paper: 2 minutes).
    seed : int or None, default=0
        Participant ``p`` is ``SeedSequence(seed, spawn_key=(p,))`` (anatomy and
        training recording, as :func:`tme.datasets.tmg.simulate_participant` with
        :data:`~tme.datasets.tmg.TELEOP_PROTOCOL`); its task-session shift
        ``spawn_key=(p, 1)``; tremor and sensor noise of task ``i``
        ``spawn_key=(p, 2, i)``, the same for every method.
    tasks : sequence of Task, default=TASKS
    tme_ranks, rr_alphas, max_train
        See :func:`train_models`.
    parameters : TMGParameters, optional
        Simulator parameters.
    settings : ParticipantSettings, optional
        Defaults to :meth:`ParticipantSettings.from_parameters`.
    world : WorldConfig, optional
    controller_factory : callable, optional
        ``(model_bytes, config_dict) -> controller``; default
        :func:`make_controller` (a :class:`tme.control.Controller`).
    mapper_factory : callable, optional
        ``config_dict -> mapper`` for the oracle; default
        :class:`tme.control.CommandMapper`.
    plot_task : int, default=7
        Index of the task whose traces are recorded for participant 0.
    progress : callable, optional
        Called with a summary line after each participant (e.g. a
        ``tme.experiments._report.progress_lines`` callback).

    Returns
    -------
    TeleopResult

    Raises
    ------
    ValueError
        For an unknown method or a non-positive count, rate or duration.
    """
    t_start = time.perf_counter()
    n_participants = _check_int("n_participants", n_participants, 1)
    methods = tuple(methods)
    unknown = [m for m in methods if m not in METHODS]
    if unknown or not methods or len(set(methods)) != len(methods):
        raise ValueError(
            f"methods must be distinct names from {METHODS}; found {methods!r}"
        )
    for name, value in (("rate_hz", rate_hz), ("task_s", task_s)):
        if not (isinstance(value, (int, float)) and np.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be > 0; found {value!r}")
    tasks = tuple(tasks)
    if not tasks:
        raise ValueError("tasks is empty")
    p = TMGParameters() if parameters is None else parameters
    settings = ParticipantSettings.from_parameters(p) if settings is None else settings
    wcfg = WorldConfig() if world is None else world
    make = make_controller if controller_factory is None else controller_factory
    if mapper_factory is None:

        def mapper_factory(cfg: dict[str, Any]) -> Any:
            control = _control()
            return control.CommandMapper(control.ControlConfig.from_dict(cfg))

    result = TeleopResult(
        n_participants=n_participants,
        methods=methods,
        rate_hz=float(rate_hz),
        task_s=float(task_s),
        seed=seed,
        tme_ranks=tuple((int(g), int(e)) for g, e in tme_ranks),
        rr_alphas=tuple(float(a) for a in rr_alphas),
        max_train=max_train,
        plot_task=tasks[plot_task % len(tasks)].name,
    )
    for pid in range(n_participants):
        t_part = time.perf_counter()
        rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(pid,)))
        anatomy = Anatomy.draw(pid, rng, p, TELEOP_MOVEMENTS)
        models = None
        if any(m != "oracle" for m in methods):
            models = train_models(
                anatomy,
                rate_hz,
                rng,
                rr_alphas=rr_alphas,
                tme_ranks=tme_ranks,
                max_train=max_train,
                seed=seed,
            )
            result.training.append(
                {
                    "participant": pid,
                    "hyperparameters": models.hyperparameters,
                    "offline_rmse": models.offline_rmse,
                    "train_time": models.train_time,
                    "warnings": models.warnings,
                    "n_train": models.n_train,
                    "scale": models.scale,
                }
            )
        t_trials = time.perf_counter()
        shift_rng = np.random.default_rng(
            np.random.SeedSequence(seed, spawn_key=(pid, 1))
        )
        session = anatomy.shifted(shift_rng.normal(0, p.session_shift, 2))
        scale = models.scale if models is not None else 1.0
        for method in methods:
            for ti, task in enumerate(tasks):
                person = ScriptedParticipant(
                    session,
                    task,
                    rate_hz,
                    settings,
                    np.random.default_rng(
                        np.random.SeedSequence(seed, spawn_key=(pid, 2, ti))
                    ),
                    wcfg,
                )
                if method == "oracle":
                    cfg = controller_config(rate_hz, 1.0, task.holding, cutoff_hz=None)
                    ctrl: Any = OracleController(mapper_factory(cfg), person)
                else:
                    assert models is not None
                    cfg = controller_config(rate_hz, 1.0 / scale, task.holding)
                    ctrl = make(models.model_bytes[method], cfg)
                record = pid == 0 and ti == plot_task % len(tasks)
                trial = run_trial(
                    ctrl,
                    person,
                    World(task, wcfg),
                    rate_hz,
                    task_s,
                    method=method,
                    participant_id=pid,
                    record=record,
                )
                if record:
                    result.traces[method] = trial.trace or {}
                    trial.trace = None
                result.trials.append(trial)
        if progress is not None:
            done = [t for t in result.trials if t.participant == pid]
            summary = ", ".join(
                f"{m} {sum(t.success for t in done if t.method == m)}/"
                f"{sum(1 for t in done if t.method == m)}"
                for m in methods
            )
            now = time.perf_counter()
            progress(
                f"participant {pid}: successes {summary} (training "
                f"{t_trials - t_part:.1f} s, trials {now - t_trials:.1f} s)"
            )
    result.total_time = time.perf_counter() - t_start
    return result


# ---------------------------------------------------------------------- tables


def _tasks_in(result: TeleopResult) -> list[str]:
    seen: list[str] = []
    for t in result.trials:
        if t.task not in seen:
            seen.append(t.task)
    return seen


def table_success(result: TeleopResult) -> str:
    """Table III: successes / trials per task (object, location, assistance).

    Parameters
    ----------
    result : TeleopResult

    Returns
    -------
    str
        Markdown, one row per task and a total row, one column per method.
    """
    methods = result.methods
    rows: list[list[str]] = []

    def cell(trials: list[TrialResult]) -> str:
        n = len(trials)
        k = sum(t.success for t in trials)
        return f"{k}/{n} ({100.0 * k / n:.0f} %)" if n else "-"

    for name in _tasks_in(result):
        first = next(t for t in result.trials if t.task == name)
        label = next(o.label for o in OBJECTS if o.name == first.obj)
        cells = [
            cell([t for t in result.trials if t.task == name and t.method == m])
            for m in methods
        ]
        holds = "yes" if first.holding else "no"
        rows.append([name, label, first.location, holds, *cells])
    for holding in (True, False):
        cells = [
            cell([t for t in result.trials if t.method == m and t.holding is holding])
            for m in methods
        ]
        name = f"all, {'with' if holding else 'without'} assistance"
        rows.append([name, "", "", "", *cells])
    cells = [cell([t for t in result.trials if t.method == m]) for m in methods]
    rows.append(["**all**", "", "", "", *cells])
    header = ["task", "object", "location", "holding assistance", *methods]
    return markdown_table(header, rows)


def failure_counts(result: TeleopResult) -> list[dict[str, Any]]:
    """Per method and assistance: trials, successes and failures by cause."""
    rows = []
    for m in result.methods:
        for holding in (True, False):
            trials = [
                t for t in result.trials if t.method == m and t.holding is holding
            ]
            if not trials:
                continue
            row: dict[str, Any] = {
                "method": m,
                "holding": holding,
                "trials": len(trials),
                "successes": sum(t.success for t in trials),
            }
            for c in CAUSES:
                row[c] = sum(t.cause == c for t in trials)
            rows.append(row)
    return rows


def table_failures(result: TeleopResult) -> str:
    """Table IV: failures by cause (grasping, moving, releasing) per method.

    Parameters
    ----------
    result : TeleopResult

    Returns
    -------
    str
        Markdown; per method and holding assistance the trials, the successes and
        the failures per cause (successes + failures = trials).
    """
    rows = [
        [
            row["method"],
            "yes" if row["holding"] else "no",
            row["trials"],
            row["successes"],
            *(row[c] for c in CAUSES),
        ]
        for row in failure_counts(result)
    ]
    header = ["method", "holding assistance", "trials", "successes", *CAUSES]
    return markdown_table(header, rows)


def table_times(result: TeleopResult) -> str:
    """Task completion times (s) of the successful trials, per task and method.

    Parameters
    ----------
    result : TeleopResult

    Returns
    -------
    str
        Markdown; mean +- std (ddof 0) and the number of successes per cell.
    """
    methods = result.methods
    rows: list[list[str]] = []

    def cell(trials: list[TrialResult]) -> str:
        times = np.array([t.completion_s for t in trials if t.success])
        if not times.size:
            return "-"
        return f"{times.mean():.1f} +- {times.std():.1f} (n={times.size})"

    for name in _tasks_in(result):
        cells = [
            cell([t for t in result.trials if t.task == name and t.method == m])
            for m in methods
        ]
        rows.append([name, *cells])
    cells = [cell([t for t in result.trials if t.method == m]) for m in methods]
    rows.append(["**all**", *cells])
    return markdown_table(["task", *methods], rows)


def table_training(result: TeleopResult) -> str:
    """Per-method training summary: offline RMSE on the transitions, time, choices."""
    trained = [m for m in result.methods if m != "oracle"]
    rows: list[list[str]] = []
    for m in result.methods:
        dec = np.array(
            [t.decoding_rmse for t in result.trials if t.method == m], dtype=float
        )
        dec_s = f"{np.nanmean(dec):.3f}" if np.isfinite(dec).any() else "-"
        if m not in trained:
            rows.append([m, "-", "-", "true activations", dec_s, "-"])
            continue
        rmse = np.array([tr["offline_rmse"][m] for tr in result.training])
        secs = np.array([tr["train_time"][m] for tr in result.training])
        hp = sorted({json.dumps(tr["hyperparameters"][m]) for tr in result.training})
        warned = sorted({w for tr in result.training for w in tr["warnings"][m]})
        rows.append(
            [
                m,
                f"{rmse.mean():.4f} +- {rmse.std():.4f}",
                f"{secs.mean():.1f} +- {secs.std():.1f}",
                "; ".join(hp),
                dec_s,
                ", ".join(warned) or "none",
            ]
        )
    header = [
        "method",
        "offline RMSE (transitions, mean +- std)",
        "training time (s)",
        "hyperparameters",
        "closed-loop decoding RMSE",
        "fit warnings",
    ]
    return markdown_table(header, rows)


def describe(result: TeleopResult) -> str:
    """Settings of a run, as a few markdown lines."""
    w = WorldConfig()
    used = "all" if result.max_train is None else f"at most {result.max_train}"
    return "\n".join(
        [
            "Simulated teleoperation (virtual participants of tme.datasets.tmg, NOT "
            f"the paper's): {result.n_participants} participant"
            f"{'s' if result.n_participants != 1 else ''} x "
            f"{len(_tasks_in(result))} tasks x {len(result.methods)} controllers "
            f"({', '.join(result.methods)}); {result.rate_hz:g} Hz control, "
            f"{result.task_s:g} s per task; seed {result.seed}.",
            f"World: start {w.start_m} m, objects at {w.object_m} m, A at "
            f"{w.location_a_m} m, B at {w.location_b_m} m (zone +-"
            f"{w.place_tolerance_m} m); objects "
            + ", ".join(f"{o.label} {100 * o.diameter_m:g} cm" for o in OBJECTS)
            + ".",
            "Training: teleoperation protocol (4 movements x 3, 2 s transitions), "
            f"activation and relaxation samples ({used}); TME 4 "
            f"experts from the movement labels, ranks {list(result.tme_ranks)}; RR "
            f"alpha in {list(result.rr_alphas)} (grouped CV when > 1).",
            f"Total time {result.total_time:.1f} s.",
        ]
    )


#: Columns of :func:`table_rows` and :func:`write_csv`.
CSV_COLUMNS = (
    "participant",
    "method",
    "task",
    "object",
    "location",
    "holding",
    "success",
    "cause",
    "completion_s",
    "lift_s",
    "grasp_attempts",
    "duration_s",
    "steps",
    "invalid_inputs",
    "failed_predictions",
    "decoding_rmse",
)


def table_rows(result: TeleopResult) -> list[dict[str, Any]]:
    """One dict per trial, keys :data:`CSV_COLUMNS`."""
    return [
        {
            "participant": t.participant,
            "method": t.method,
            "task": t.task,
            "object": t.obj,
            "location": t.location,
            "holding": t.holding,
            "success": t.success,
            "cause": t.cause,
            "completion_s": float(t.completion_s),
            "lift_s": float(t.lift_s),
            "grasp_attempts": t.grasp_attempts,
            "duration_s": float(t.duration_s),
            "steps": t.steps,
            "invalid_inputs": t.invalid_inputs,
            "failed_predictions": t.failed_predictions,
            "decoding_rmse": float(t.decoding_rmse),
        }
        for t in result.trials
    ]


def write_csv(result: TeleopResult, path: str | Path) -> Path:
    """Write :func:`table_rows` as CSV (floats in full precision).

    Parameters
    ----------
    result : TeleopResult
    path : str or path-like

    Returns
    -------
    pathlib.Path
    """
    return write_rows_csv(table_rows(result), CSV_COLUMNS, path)


# -------------------------------------------------------------------- figures


def plot_trial(
    traces: dict[str, dict[str, Any]], path: str | Path, title: str = ""
) -> Path:
    """One trial per method: activations (true vs decoded), arm and hand.

    Parameters
    ----------
    traces : dict
        Method -> trace of :func:`run_trial` (``record=True``).
    path : str or path-like
        Output PNG.
    title : str
        Figure title.

    Returns
    -------
    pathlib.Path

    Raises
    ------
    ValueError
        When ``traces`` is empty.
    """
    traces = {m: tr for m, tr in traces.items() if tr}
    if not traces:
        raise ValueError("no trace to plot")
    plt = pyplot()
    rows = _N + 2
    fig, axes = plt.subplots(
        rows,
        len(traces),
        figsize=(5 * len(traces), 11),
        sharex="col",
        squeeze=False,
        layout="constrained",
    )
    w = WorldConfig()
    for col, (method, tr) in enumerate(traces.items()):
        t = np.asarray(tr["t"])
        for j in range(_N):
            ax = axes[j, col]
            ax.plot(t, tr["intention"][:, j], color="0.6", lw=0.8, label="intended")
            ax.plot(t, tr["activation"][:, j], color="k", lw=1.1, label="muscle")
            dec = tr["decoded"][:, j]
            if np.isfinite(dec).any():
                ax.plot(t, dec, color="C3", lw=0.9, label="decoded")
            ax.axhline(0.2, color="C0", lw=0.5, ls=":")
            ax.set_ylim(-0.3, 1.5)
            ax.grid(True, alpha=0.3)
            if col == 0:
                ax.set_ylabel(TELEOP_MOVEMENTS[j].replace("_", "\n"), fontsize=8)
        axes[0, col].set_title(method, fontsize=10)
        axes[0, col].legend(fontsize=7, loc="upper right", ncol=3)
        ax = axes[_N, col]
        ax.plot(t, tr["x"], color="k", lw=1.1)
        for y, name in (
            (w.object_m, "object"),
            (w.location_a_m, "A"),
            (w.location_b_m, "B"),
        ):
            ax.axhline(y, color="C2", lw=0.6, ls="--")
            ax.text(t[0], y, f" {name}", fontsize=7, va="bottom", color="C2")
        held = np.asarray(tr["held"], dtype=bool)
        if held.any():
            ax.fill_between(
                t, -0.1, 0.7, where=held, color="C1", alpha=0.15, label="held"
            )
            ax.legend(fontsize=7, loc="upper right")
        ax.set_ylim(-0.1, 0.7)
        ax.grid(True, alpha=0.3)
        if col == 0:
            ax.set_ylabel("arm (m)", fontsize=8)
        ax = axes[_N + 1, col]
        ax.plot(t, tr["posture"], color="k", lw=1.1, label="posture")
        holding = np.asarray(tr["hold"]) == "holding"
        if holding.any():
            ax.fill_between(
                t, 0, 1, where=holding, color="C0", alpha=0.15, label="holding"
            )
        ax.set_ylim(-0.05, 1.05)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7, loc="upper right")
        ax.set_xlabel("time (s)")
        if col == 0:
            ax.set_ylabel("hand posture\n(0 open, 1 closed)", fontsize=8)
    if title:
        fig.suptitle(title, fontsize=10)
    path = Path(path)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


# ------------------------------------------------------------------------ CLI


def run_cli(
    participants: int | None = None,
    quick: bool = False,
    seed: int = 0,
    out: str | Path | None = None,
    quiet: bool = False,
    stream: Any = None,
) -> TeleopResult:
    """What ``tme teleop`` does: run the study, print the tables, write the files.

    Parameters
    ----------
    participants : int, optional
        Participants (default 9, or 1 with ``quick``).
    quick : bool, default=False
        :data:`QUICK` settings (CI).
    seed : int, default=0
    out : path, optional
        Folder for ``teleop_trials.csv`` and ``teleop_trial.png``.
    quiet : bool, default=False
        No progress bar, no printed tables.
    stream : file-like, optional
        Where the tables go (default: standard output).

    Returns
    -------
    TeleopResult
    """
    kwargs: dict[str, Any] = {"seed": seed}
    if quick:
        kwargs.update(QUICK)
    if participants is not None:
        kwargs["n_participants"] = participants
    n = _check_int("participants", kwargs.get("n_participants", 9), 1)
    folder = None if out is None else Path(out)
    if folder is not None:
        folder.mkdir(parents=True, exist_ok=True)
    with progress_lines(n, "teleop participants", quiet) as progress:
        result = run_teleop(progress=progress, **kwargs)
    write = (
        (lambda *a: None)
        if quiet
        else (lambda *a: print(*a, file=stream or sys.stdout, flush=True))
    )
    write(describe(result))
    write()
    write("Success per task (Table III-like)")
    write(table_success(result))
    write()
    write("Failure causes (Table IV-like)")
    write(table_failures(result))
    write()
    write("Completion time of the successful tasks (s)")
    write(table_times(result))
    write()
    write("Models")
    write(table_training(result))
    if folder is not None:
        write()
        write("wrote", write_csv(result, folder / "teleop_trials.csv"))
        try:
            title = (
                f"participant 0, {result.plot_task}: activations, arm and hand "
                "(simulated)"
            )
            write(
                "wrote", plot_trial(result.traces, folder / "teleop_trial.png", title)
            )
        except (ImportError, ValueError) as exc:
            write(f"figure skipped: {exc}")
    return result


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m tme.experiments.teleop``: the same options as ``tme teleop``."""
    parser = argparse.ArgumentParser(
        prog="python -m tme.experiments.teleop",
        description="Simulated teleoperation study (TME vs RR, the paper's 8 tasks).",
    )
    parser.add_argument("--participants", type=int, help="participants (default 9)")
    parser.add_argument("--quick", action="store_true", help="1 participant, 40 s")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, help="directory for CSV and figure")
    parser.add_argument("--quiet", action="store_true")
    args = parser.parse_args(argv)
    run_cli(args.participants, args.quick, args.seed, args.out, args.quiet)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
