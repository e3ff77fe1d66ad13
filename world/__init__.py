"""The world: 2D physics of robots, compliant arms and objects (pymunk only in `physics`),
sensing, and the sans-IO `WorldSim`."""

from wire.body import WALL_ID_BASE
from world.drive import DriveLimits, limit_command, ramp
from world.sim import (
    NO_COMMANDS,
    TIMEOUT,
    Monitor,
    WorldError,
    WorldSim,
    WorldView,
    monitor_all_objects_in_goal,
    monitor_object_in_goal,
)
from world.snapshot import (
    ArmState,
    ObjectState,
    ObstacleShape,
    RobotState,
    Snapshot,
    WorldEvent,
)

__all__ = [
    "NO_COMMANDS",
    "TIMEOUT",
    "WALL_ID_BASE",
    "ArmState",
    "DriveLimits",
    "Monitor",
    "ObjectState",
    "ObstacleShape",
    "RobotState",
    "Snapshot",
    "WorldError",
    "WorldEvent",
    "WorldSim",
    "WorldView",
    "limit_command",
    "monitor_all_objects_in_goal",
    "monitor_object_in_goal",
    "ramp",
]
