"""The scripted participant of the teleoperation study: a plan with delayed visual
feedback, muscles and the bracelet's frames (its behaviour: docs/control.md)."""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ...datasets.tmg import TELEOP_MOVEMENTS, Anatomy, TMGParameters
from .world import Observation, Task, WorldConfig

__all__ = [
    "FINGERS_EXTENSION",
    "PLAN",
    "POWER_GRASP",
    "WRIST_EXTENSION",
    "WRIST_FLEXION",
    "ParticipantSettings",
    "ScriptedParticipant",
]

#: Index of each movement in the intention, the activation and the decoders'
#: outputs (the stimulus columns of the teleoperation protocol).
WRIST_FLEXION = TELEOP_MOVEMENTS.index("wrist_flexion")
WRIST_EXTENSION = TELEOP_MOVEMENTS.index("wrist_extension")
POWER_GRASP = TELEOP_MOVEMENTS.index("power_grasp")
FINGERS_EXTENSION = TELEOP_MOVEMENTS.index("fingers_extension")


@dataclass(frozen=True)
class ParticipantSettings:
    """How the scripted participant acts (docs/control.md; all assumed).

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
        self.intention = np.zeros(len(TELEOP_MOVEMENTS))
        self.activation = np.zeros(len(TELEOP_MOVEMENTS))
        self._tremor = np.zeros(len(TELEOP_MOVEMENTS))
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
        i = np.zeros(len(TELEOP_MOVEMENTS))
        ph = self.phase
        if ph == "reach":
            if o.posture > s.open_posture:  # one movement at a time: open first
                i[FINGERS_EXTENSION] = min(
                    1.0, s.open_level + self._push(self._opening)
                )
            else:
                i[WRIST_FLEXION], i[WRIST_EXTENSION], arrived = self._arm(o.object_x, o)
                if arrived:
                    self._enter("grasp")
        elif ph == "grasp":
            if o.held:
                self._enter("transport")
                return self.decide(o)
            i[POWER_GRASP] = min(1.0, s.grasp_level + self._push(self._closing))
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
            i[FINGERS_EXTENSION] = min(1.0, s.open_level + self._push(self._opening))
            if o.posture < s.open_posture:
                self._enter("reach")
        elif ph == "transport":
            if not o.held:
                self._enter("return")
                return self.decide(o)
            i[WRIST_FLEXION], i[WRIST_EXTENSION], arrived = self._arm(self._target, o)
            if not self.task.holding:
                i[POWER_GRASP] = s.hold_level
            if arrived:
                self._enter("release")
        elif ph == "release":
            if not o.held:
                self._enter("return")
                return self.decide(o)
            if abs(o.x - self._target) > 0.8 * self.config.place_tolerance_m:
                self._enter("transport")
                return self.decide(o)
            i[FINGERS_EXTENSION] = min(1.0, s.open_level + self._push(self._opening))
        elif ph == "return":
            i[WRIST_FLEXION], i[WRIST_EXTENSION], arrived = self._arm(
                self.config.start_m, o
            )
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
            self._tremor_scale * self.rng.standard_normal(len(TELEOP_MOVEMENTS))
        )
        active = self.intention > 0
        target = np.clip(self.intention + self._tremor * active, 0.0, 1.0)
        self.activation = self.activation + self._alpha * (target - self.activation)
        self.phase_time += self.dt
        self._time += self.dt
