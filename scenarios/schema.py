"""The scenario schema: pydantic models of a scenario file, with units in the field names.

A scenario file is TOML. `scenarios.load.load_scenario` parses it with `tomllib`, validates it
against `Scenario` (strictly: unknown keys, wrong types and out-of-range values are errors),
then checks what a schema cannot say (overlaps, references, ids; see `scenarios.checks`).

Lengths are metres, angles radians, poses ``[x_m, y_m, theta_rad]`` in the world frame. The arena
is the rectangle ``[0, width_m] x [0, height_m]``; walls, when present, lie just outside it.

The ``[task]`` table belongs to the task code: the world reads only ``kind`` (a name) and
passes ``params`` (a free-form table) through untouched.
"""

from __future__ import annotations

from enum import StrEnum
from typing import Annotated, Any, Literal

from pydantic import BaseModel, BeforeValidator, ConfigDict, Field

ID_MAX = 65_535
TEAM_PATTERN = r"^[A-Za-z0-9_-]{1,32}$"


def _fixed_length(n: int) -> BeforeValidator:
    """Validator that gives a clear message when an array has the wrong number of items."""

    def check(value: object) -> object:
        if not isinstance(value, list | tuple):
            return value
        if len(value) != n:
            raise ValueError(f"must have {n} items, not {len(value)}")
        return tuple(value)  # strict mode takes only tuples once a validator has run

    return BeforeValidator(check)


PosFloat = Annotated[float, Field(gt=0)]
NonNegFloat = Annotated[float, Field(ge=0)]
Vec2 = Annotated[tuple[float, float], _fixed_length(2)]
Size2 = Annotated[tuple[PosFloat, PosFloat], _fixed_length(2)]
Pose = Annotated[tuple[float, float, float], _fixed_length(3)]
Rect = Annotated[tuple[float, float, float, float], _fixed_length(4)]
RobotId = Annotated[int, Field(ge=1, le=ID_MAX)]
ObjectId = Annotated[int, Field(ge=0, le=ID_MAX)]


class Model(BaseModel):
    """Base of every scenario table: frozen, strict, unknown keys rejected."""

    model_config = ConfigDict(extra="forbid", strict=True, frozen=True, allow_inf_nan=False)


class Drive(StrEnum):
    """How a robot moves: holonomic (vx, vy, omega) or unicycle (v, omega; paper eq. 6)."""

    HOLONOMIC = "holonomic"
    UNICYCLE = "unicycle"


class Arm(Model):
    """The compliant arm: a damped spring from a latch point on the robot to a grasp anchor.

    `rest_length_m` is the arm's reach beyond the robot's rim: a grasp succeeds when the anchor
    lies within it, and the spring latches there with zero deflection. Past `deflection_m_max`
    the grasp breaks. A robot pulling at full traction T deflects its arm by T / stiffness, so
    `deflection_m_max` should exceed that unless pulling hard is meant to drop the object. The
    default damping is about critical for the default robot (2 sqrt(500 N/m x 10 kg) = 141).
    """

    stiffness_npm: PosFloat = 500.0
    damping_nspm: NonNegFloat = 150.0
    rest_length_m: PosFloat = 0.10
    deflection_m_max: PosFloat = 0.10


class OdometryNoise(Model):
    """Dead-reckoning drift: per step of travel, an error with this sd per metre travelled."""

    position_sd_m_per_m: NonNegFloat = 0.0
    heading_sd_rad_per_m: NonNegFloat = 0.0


class RobotType(Model):
    """A kind of robot: body, drive, limits, senses, radio and arm.

    `comm_range_m` is the radio's range: a message from a robot of this type reaches only the
    robots within it (unset: unlimited, the paper's case).
    """

    drive: Drive
    diameter_m: PosFloat = 0.30
    mass_kg: PosFloat = 10.0
    traction_n: PosFloat = 20.0
    speed_mps_max: PosFloat = 0.5
    accel_mps2_max: PosFloat = 1.0
    omega_radps_max: PosFloat = 2.0
    alpha_radps2_max: PosFloat = 6.0
    turn_radius_m_min: NonNegFloat = 0.0
    sensing_radius_m: PosFloat = 2.0
    comm_range_m: PosFloat | None = None
    odometry_noise: OdometryNoise = OdometryNoise()
    arm: Arm = Arm()


PRESET_TYPES: dict[str, RobotType] = {
    "xr4000": RobotType(drive=Drive.HOLONOMIC),
    "labmate": RobotType(drive=Drive.UNICYCLE, omega_radps_max=1.5),
}
"""Robot types a scenario may name without defining them (after the paper's two robots)."""


class Robot(Model):
    """One robot: its id (>= 1; 0 is the world), type name, initial pose, optional arm."""

    id: RobotId
    type: str
    pose: Pose
    arm: Arm | None = None


class PolygonObstacle(Model):
    """A static convex polygon, vertices in the world frame."""

    shape: Literal["polygon"]
    vertices_m: tuple[Vec2, ...] = Field(min_length=3)


class DiscObstacle(Model):
    """A static disc."""

    shape: Literal["disc"]
    center_m: Vec2
    radius_m: PosFloat


class BoxObstacle(Model):
    """A static rectangle, rotated by angle_rad about its centre."""

    shape: Literal["box"]
    center_m: Vec2
    size_m: Size2
    angle_rad: float = 0.0


Obstacle = Annotated[PolygonObstacle | DiscObstacle | BoxObstacle, Field(discriminator="shape")]


class ObjectBase(Model):
    """What every object to carry has: k robots needed, value v, mass, pose, grasp anchors.

    `anchors_m` are grasp points in the object's frame; without them a robot grasps the point
    of the object's boundary nearest to it.
    """

    shape: str
    id: ObjectId
    mass_kg: PosFloat
    k: int = Field(ge=1, le=64)
    v: NonNegFloat = 1.0
    pose: Pose
    anchors_m: tuple[Vec2, ...] = ()


class BoxObject(ObjectBase):
    """A box to carry, size_m = (length along its x axis, width)."""

    shape: Literal["box"]
    size_m: Size2


class DiscObject(ObjectBase):
    """A disc to carry."""

    shape: Literal["disc"]
    radius_m: PosFloat


CarriedObject = Annotated[BoxObject | DiscObject, Field(discriminator="shape")]


class Arena(Model):
    """The rectangle [0, width_m] x [0, height_m], walled unless walls = false."""

    width_m: PosFloat
    height_m: PosFloat
    walls: bool = True
    wall_thickness_m: PosFloat = 0.1


class Goal(Model):
    """The goal region, an axis-aligned rectangle."""

    min_m: Vec2
    max_m: Vec2


class Physics(Model):
    """Solver settings and the traction that object friction is sized against.

    Idle free objects sleep after `sleep_time_s` (0: never), which pymunk undoes on contact.
    `traction_n_ref` (default: the smallest traction of the scenario's robot types) sizes each
    object's ground friction at (k - 1/2) x traction_n_ref, so k robots move it and k - 1 do not.
    """

    solver_iterations: int = Field(default=10, ge=1, le=100)
    sleep_time_s: NonNegFloat = 0.5
    contact_friction: NonNegFloat = 0.5
    traction_n_ref: PosFloat | None = None


class RandomRobots(Model):
    """Place `count` robots of one type at random (ids from id_start, default next free)."""

    type: str
    count: int = Field(ge=0, le=1000)
    region_m: Rect | None = None
    id_start: RobotId | None = None


class RandomObjects(Model):
    """Place `count` objects at random, k and v drawn uniformly from their integer ranges."""

    count: int = Field(ge=0, le=1000)
    shape: Literal["box", "disc"] = "disc"
    radius_m: PosFloat = 0.4
    size_m: Size2 = (0.8, 0.8)
    mass_kg: PosFloat = 10.0
    k_min: int = Field(default=2, ge=1, le=64)
    k_max: int = Field(default=5, ge=1, le=64)
    v_min: int = Field(default=1, ge=0)
    v_max: int = Field(default=5, ge=0)
    region_m: Rect | None = None
    id_start: ObjectId | None = None


class RandomPlacement(Model):
    """Things placed by the run's seed; resolving a scenario turns them into robots/objects."""

    robots: tuple[RandomRobots, ...] = ()
    objects: tuple[RandomObjects, ...] = ()
    clearance_m: NonNegFloat = 0.1
    objects_outside_goal: bool = True


class Task(Model):
    """The task section, owned by the task code: a kind and free-form params."""

    kind: str = Field(min_length=1, max_length=64)
    params: dict[str, Any] = {}


class Scenario(Model):
    """A whole scenario: timing, arena, obstacles, goal, robots, objects, task."""

    team: str = Field(default="rolecast", pattern=TEAM_PATTERN)
    dt_s: float = Field(default=0.01, gt=0, le=0.1)
    substeps: int = Field(default=2, ge=1, le=100)
    sense_every_steps: int = Field(default=10, ge=1, le=100_000)
    duration_s_max: PosFloat = 600.0
    physics: Physics = Physics()
    arena: Arena
    obstacles: tuple[Obstacle, ...] = ()
    goal: Goal | None = None
    robot_types: dict[str, RobotType] = {}
    robots: tuple[Robot, ...] = ()
    objects: tuple[CarriedObject, ...] = ()
    random: RandomPlacement | None = None
    task: Task | None = None

    def robot_type(self, robot: Robot) -> RobotType:
        """The type of `robot`: defined in the file, else a preset (KeyError if neither)."""
        if robot.type in self.robot_types:
            return self.robot_types[robot.type]
        return PRESET_TYPES[robot.type]

    def arm_of(self, robot: Robot) -> Arm:
        """The robot's own arm if it has one, else its type's."""
        return robot.arm if robot.arm is not None else self.robot_type(robot).arm

    def type_known(self, name: str) -> bool:
        """True if `name` is a defined robot type or a preset."""
        return name in self.robot_types or name in PRESET_TYPES
