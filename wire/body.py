"""World-to-robot traffic: a robot's senses (``Observation``) and actuators (``Command``).

This traffic is the robot's own body, so it never passes through the lossy-link layer. The
world stamps every observation with its sim time; a robot steps its engine with that time and
answers with a command that the world applies on its next step.

Poses are (x_m, y_m, theta_rad) in the world frame; velocities (vx_mps, vy_mps, omega_radps) in
the world frame. The arm state is (dx_m, dy_m, ddx_mps, ddy_mps): the deflection of the
compliant arm in the robot's frame and its rate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

from wire.messages import (
    MessageError,
    check_count,
    check_float,
    check_header,
    check_id,
    check_name,
    check_vector,
)

NO_OBJECT = -1
# An obstacle seen with an id from here on is an arena wall, side = id - WALL_ID_BASE
# (0 bottom, 1 right, 2 top, 3 left); its point is the wall's nearest point.
WALL_ID_BASE = 65_000
SEEN_MAX = 256

EVENT_GRASPED = "grasped"
EVENT_RELEASED = "released"
EVENT_GRASP_BROKEN = "grasp_broken"  # the arm was over-deflected: the object was dropped
"""Names of the world's body events; an event string is ``"<name>:<object id>"``."""


def body_event(name: str, obj: int) -> str:
    """The event string for `name` about object `obj`."""
    return f"{name}:{obj}"


def forward_speed(pose: tuple[float, float, float], vel: tuple[float, float, float]) -> float:
    """Velocity along the heading (the paper's linear velocity), m/s, from a world-frame pose
    and velocity as observations and snapshots carry them."""
    return vel[0] * math.cos(pose[2]) + vel[1] * math.sin(pose[2])


def check_seen(name: str, items: tuple[object, ...], kind: type) -> None:
    """Raise MessageError unless items is a bounded tuple of `kind`."""
    if type(items) is not tuple or len(items) > SEEN_MAX:
        raise MessageError(f"{name}: must be a tuple of at most {SEEN_MAX} items")
    for item in items:
        if type(item) is not kind:
            raise MessageError(f"{name}: items must be {kind.__name__}")


@dataclass(frozen=True, slots=True)
class RobotSeen:
    """Another robot within sensing range."""

    id: int
    pose: tuple[float, float, float]

    def __post_init__(self) -> None:
        check_id("id", self.id)
        check_vector("pose", self.pose, 3)


@dataclass(frozen=True, slots=True)
class ObjectSeen:
    """An object within sensing range: k robots needed to move it, v its value."""

    id: int
    x: float
    y: float
    k: int
    v: float
    delivered: bool = False

    def __post_init__(self) -> None:
        check_id("id", self.id)
        check_float("x", self.x)
        check_float("y", self.y)
        check_count("k", self.k)
        check_float("v", self.v)


@dataclass(frozen=True, slots=True)
class ObstacleSeen:
    """The nearest point of an obstacle (or wall) within sensing range."""

    id: int
    x: float
    y: float
    distance_m: float

    def __post_init__(self) -> None:
        check_id("id", self.id)
        check_float("x", self.x)
        check_float("y", self.y)
        check_float("distance_m", self.distance_m)


@dataclass(frozen=True, slots=True)
class Observation:
    """What robot `robot` senses at sim time t_s; sent by the world (sender 0 by convention)."""

    TYPE: ClassVar[str] = "obs"
    sender: int
    seq: int
    t_s: float
    robot: int
    pose: tuple[float, float, float]
    vel: tuple[float, float, float]
    arm: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    grasping: int = NO_OBJECT
    obstacles: tuple[ObstacleSeen, ...] = ()
    objects: tuple[ObjectSeen, ...] = ()
    robots: tuple[RobotSeen, ...] = ()
    goal: tuple[float, float, float, float] | None = None  # (x_min, y_min, x_max, y_max)
    events: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        check_header(self.sender, self.seq, self.t_s)
        check_id("robot", self.robot)
        check_vector("pose", self.pose, 3)
        check_vector("vel", self.vel, 3)
        check_vector("arm", self.arm, 4)
        check_id("grasping", self.grasping, allow_broadcast=True)
        check_seen("obstacles", self.obstacles, ObstacleSeen)
        check_seen("objects", self.objects, ObjectSeen)
        check_seen("robots", self.robots, RobotSeen)
        if self.goal is not None:
            check_vector("goal", self.goal, 4)
        check_seen("events", self.events, str)
        for event in self.events:
            check_name("events", event)


@dataclass(frozen=True, slots=True)
class Command:
    """A robot's actuator command for the world's next step.

    `u` is (vx_mps, vy_mps, omega_radps) for a holonomic robot and (v_mps, 0, omega_radps) for
    a unicycle. `grasp` names an object to grasp, or NO_OBJECT to hold nothing (release).
    """

    TYPE: ClassVar[str] = "cmd"
    sender: int
    seq: int
    t_s: float
    u: tuple[float, float, float] = (0.0, 0.0, 0.0)
    grasp: int = NO_OBJECT

    def __post_init__(self) -> None:
        check_header(self.sender, self.seq, self.t_s)
        check_vector("u", self.u, 3)
        check_id("grasp", self.grasp, allow_broadcast=True)
