"""Assemble `Snapshot`s from the physics state."""

from __future__ import annotations

import numpy as np

from scenarios.geometry import Circle, obstacle_footprint
from scenarios.schema import BoxObject, Scenario
from wire.body import WALL_ID_BASE
from world.drive import SetPoint
from world.physics import Physics
from world.snapshot import ArmState, ObjectState, ObstacleShape, RobotState, Snapshot, WorldEvent


def static_shapes(sc: Scenario) -> tuple[ObstacleShape, ...]:
    """Obstacles (ids = their index) and walls (ids WALL_ID_BASE + side) of a scenario."""
    shapes = []
    for i, obstacle in enumerate(sc.obstacles):
        fp = obstacle_footprint(obstacle)
        if isinstance(fp, Circle):
            shapes.append(ObstacleShape(i, "disc", center_m=(fp.x, fp.y), radius_m=fp.r))
        else:
            shapes.append(ObstacleShape(i, "polygon", vertices_m=fp.vertices))
    if sc.arena.walls:
        w, h = sc.arena.width_m, sc.arena.height_m
        corners = ((0.0, 0.0), (w, 0.0), (w, h), (0.0, h))
        for side in range(4):
            ends = (corners[side], corners[(side + 1) % 4])
            shapes.append(ObstacleShape(WALL_ID_BASE + side, "wall", vertices_m=ends))
    return tuple(shapes)


class SnapshotBuilder:
    """Builds snapshots; holds what never changes during a run."""

    def __init__(self, sc: Scenario, physics: Physics) -> None:
        self._physics = physics
        self._obstacles = static_shapes(sc)
        self._arena = (sc.arena.width_m, sc.arena.height_m)
        self._goal = None if sc.goal is None else (*sc.goal.min_m, *sc.goal.max_m)
        self._drives = [sc.robot_type(r).drive.value for r in sc.robots]
        self._sizes = [
            o.size_m if isinstance(o, BoxObject) else (2 * o.radius_m, 2 * o.radius_m)
            for o in sc.objects
        ]
        self._shapes = [o.shape for o in sc.objects]

    def _robots(self, rows: list[list[float]], setpoints: list[SetPoint]) -> list[RobotState]:
        physics = self._physics
        result = []
        for i, (robot, row) in enumerate(zip(physics.robots, rows, strict=True)):
            grip = physics.grips.get(i)
            held = -1 if grip is None else physics.objects[grip.obj].id
            pose, vel = (row[0], row[1], row[2]), (row[3], row[4], row[5])
            arm = physics.arm_state(i)
            drive = self._drives[i]
            result.append(
                RobotState(robot.id, drive, robot.radius_m, pose, vel, setpoints[i], held, arm)
            )
        return result

    def _objects(self, rows: list[list[float]], in_goal: list[bool]) -> list[ObjectState]:
        result = []
        for j, (obj, row) in enumerate(zip(self._physics.objects, rows, strict=True)):
            pose, vel = (row[0], row[1], row[2]), (row[3], row[4], row[5])
            size, shape = self._sizes[j], self._shapes[j]
            state = ObjectState(
                obj.id, shape, size, obj.k, obj.v, pose, vel, in_goal[j], obj.retired
            )
            result.append(state)
        return result

    def _arms(self) -> list[ArmState]:
        physics = self._physics
        arms = []
        for i, grip in physics.grips.items():
            latch, anchor = physics.arm_points(i)
            arms.append(ArmState(physics.robots[i].id, physics.objects[grip.obj].id, latch, anchor))
        return arms

    def build(
        self,
        t_s: float,
        step: int,
        state: np.ndarray,
        setpoints: list[SetPoint],
        in_goal: list[bool],
        events: tuple[WorldEvent, ...],
    ) -> Snapshot:
        """The snapshot of `state` (rows: robots then objects, as `Physics.read_state`)."""
        n = len(self._physics.robots)
        rows = state.tolist()
        return Snapshot(
            t_s=t_s,
            step=step,
            robots=tuple(self._robots(rows[:n], setpoints)),
            objects=tuple(self._objects(rows[n:], in_goal)),
            arms=tuple(self._arms()),
            obstacles=self._obstacles,
            arena_m=self._arena,
            goal=self._goal,
            events=events,
        )
