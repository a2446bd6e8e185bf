"""The simulated world of the teleoperation study: a 1-D arm along a table, a hand
and one object to bring to a location (its rules: docs/control.md)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, NamedTuple

__all__ = [
    "CAUSES",
    "OBJECTS",
    "TASKS",
    "GraspObject",
    "Observation",
    "Task",
    "World",
    "WorldConfig",
]

#: Failure causes of Table IV.
CAUSES = ("grasping", "moving", "releasing")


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
    """Geometry and rules of the simulated world (docs/control.md; all assumed).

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
