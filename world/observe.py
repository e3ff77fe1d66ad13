"""Build robots' observations from one read of the world's state, and model odometry drift.

The world builds many observations per second from state it has just checked to be finite, so
it fills the frozen message dataclasses directly instead of running their per-field validation
(which guards what arrives from a network). `WorldSim(check_observations=True)` runs that
validation on every observation, and the tests do.

The messages are frozen, so equal ones may be one object: a robot seen by several robots in a
tick is one `RobotSeen`, and an object is one `ObjectSeen` for as long as it lies where it lay
(`SeenObjects`; most objects lie still, asleep, while robots look at them tick after tick).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from wire.body import SEEN_MAX, ObjectSeen, Observation, ObstacleSeen, RobotSeen
from world.sensing import ObstacleHit, Scan, in_rect

WORLD_SENDER = 0


Setter = Callable[[Any, Any], None]
_new = object.__new__


def _setters(cls: type) -> tuple[Setter, ...]:
    """The slot setters of a frozen slotted dataclass, in field order."""
    return tuple(getattr(cls, f.name).__set__ for f in dataclasses.fields(cls))


_rs_id, _rs_pose = _setters(RobotSeen)
_os_id, _os_x, _os_y, _os_k, _os_v, _os_delivered = _setters(ObjectSeen)
_ob_id, _ob_x, _ob_y, _ob_d = _setters(ObstacleSeen)
(_o_sender, _o_seq, _o_t, _o_robot, _o_pose, _o_vel, _o_arm, _o_grasping, _o_obstacles,
 _o_objects, _o_robots, _o_goal, _o_events) = _setters(Observation)  # fmt: skip


def _robot_seen(ident: int, pose: tuple[float, float, float]) -> RobotSeen:
    seen: RobotSeen = _new(RobotSeen)
    _rs_id(seen, ident)
    _rs_pose(seen, pose)
    return seen


def _object_seen(ident: int, x: float, y: float, k: int, v: float, delivered: bool) -> ObjectSeen:
    seen: ObjectSeen = _new(ObjectSeen)
    _os_id(seen, ident)
    _os_x(seen, x)
    _os_y(seen, y)
    _os_k(seen, k)
    _os_v(seen, v)
    _os_delivered(seen, delivered)
    return seen


def _obstacles_seen(hits: list[ObstacleHit]) -> tuple[ObstacleSeen, ...]:
    """One robot's obstacle hits as messages (one call for all of them)."""
    result = []
    for ident, x, y, distance_m in hits:
        seen: ObstacleSeen = _new(ObstacleSeen)
        _ob_id(seen, ident)
        _ob_x(seen, x)
        _ob_y(seen, y)
        _ob_d(seen, distance_m)
        result.append(seen)
    return tuple(result)


@dataclasses.dataclass(frozen=True, slots=True)
class ObjectInfo:
    """What sensing reports about an object besides its position."""

    id: int
    k: int
    v: float


@dataclasses.dataclass(slots=True)
class Frame:
    """Everything one sensing tick needs, as plain Python values, indexed by robot index."""

    t_s: float
    robot_ids: list[int]
    poses: list[list[float]] | None  # as each robot believes (odometry drift); None: true ones
    true_poses: list[tuple[float, float, float]]  # as others see them
    vels: list[tuple[float, float, float]]
    arms: list[tuple[float, float, float, float]]
    grasping: list[int]
    events: list[tuple[str, ...]]
    seq: int
    scan: Scan
    goal_seen: list[bool]
    goal: tuple[float, float, float, float] | None
    objects: SeenObjects
    obj_xy: list[list[float]]


def _nearest(seen: list[int], points: Sequence[Sequence[float]], p: Sequence[float]) -> list[int]:
    """The SEEN_MAX nearest of `seen`: an observation carries no more."""
    return sorted(seen, key=lambda j: (points[j][0] - p[0]) ** 2 + (points[j][1] - p[1]) ** 2)[
        :SEEN_MAX
    ]


class SeenObjects:
    """Each object's `ObjectSeen`, made once and kept while the object stays where it was: its
    other fields never change (``delivered``: its centre in the goal). A coordinate of 0.0 is
    never trusted to match (0.0 and -0.0 compare equal)."""

    def __init__(
        self, info: list[ObjectInfo], goal: tuple[float, float, float, float] | None
    ) -> None:
        self._info, self._goal = info, goal
        self._made: list[tuple[float, float, ObjectSeen] | None] = [None] * len(info)

    def seen(self, indices: list[int], obj_xy: list[list[float]]) -> tuple[ObjectSeen, ...]:
        """The objects of `indices`, at the positions `obj_xy` (by object index)."""
        made, result = self._made, []
        for j in indices:
            x, y = obj_xy[j]
            last = made[j]
            if last is not None and last[0] == x and last[1] == y and x and y:
                result.append(last[2])
                continue
            info = self._info[j]
            item = _object_seen(info.id, x, y, info.k, info.v, in_rect((x, y), self._goal))
            made[j] = (x, y, item)
            result.append(item)
        return tuple(result)


def observations(f: Frame) -> dict[int, Observation]:
    """Every robot's observation, keyed by robot id (an object seen by several is shared).

    One loop over the robots, its reads hoisted: the world builds one per robot per tick. A
    robot seen by several is one `RobotSeen`, made when first seen.
    """
    objects, obj_xy = f.objects, f.obj_xy
    ids, true_poses, seq, t_s, goal = f.robot_ids, f.true_poses, f.seq, f.t_s, f.goal
    poses = true_poses if f.poses is None else [tuple(p) for p in f.poses]
    robots_of, objects_of, hits_of = f.scan
    robot_seen: list[RobotSeen | None] = [None] * len(ids)
    out: dict[int, Observation] = {}
    for i, (rid, pose, vel, arm, grasping, events, goal_seen) in enumerate(
        zip(ids, poses, f.vels, f.arms, f.grasping, f.events, f.goal_seen, strict=True)
    ):
        robots_seen, objects_seen, hits = robots_of[i], objects_of[i], hits_of[i]
        obs: Observation = _new(Observation)
        _o_sender(obs, WORLD_SENDER)
        _o_seq(obs, seq)
        _o_t(obs, t_s)
        _o_robot(obs, rid)
        _o_pose(obs, pose)
        _o_vel(obs, vel)
        _o_arm(obs, arm)
        _o_grasping(obs, grasping)
        if hits:
            if len(hits) > SEEN_MAX:
                hits = sorted(hits, key=lambda hit: hit[3])[:SEEN_MAX]
            _o_obstacles(obs, _obstacles_seen(hits))
        else:
            _o_obstacles(obs, ())
        if objects_seen:
            if len(objects_seen) > SEEN_MAX:
                objects_seen = _nearest(objects_seen, obj_xy, true_poses[i])
            _o_objects(obs, objects.seen(objects_seen, obj_xy))
        else:
            _o_objects(obs, ())
        if robots_seen:
            if len(robots_seen) > SEEN_MAX:
                robots_seen = _nearest(robots_seen, true_poses, true_poses[i])
            items = []
            for j in robots_seen:
                item = robot_seen[j]
                if item is None:
                    item = robot_seen[j] = _robot_seen(ids[j], true_poses[j])
                items.append(item)
            _o_robots(obs, tuple(items))
        else:
            _o_robots(obs, ())
        _o_goal(obs, goal if goal_seen else None)
        _o_events(obs, events)
        out[rid] = obs
    return out


class Odometry:
    """Dead-reckoning drift: a world-frame random walk whose steps grow with distance travelled.

    On each sensing tick, a robot that moved distance s since the last tick adds to its pose
    error normal noise of sd position_sd_m_per_m * s (x and y) and heading_sd_rad_per_m * s.
    """

    def __init__(self, sd_xy: np.ndarray, sd_theta: np.ndarray, rng: np.random.Generator) -> None:
        self.enabled = bool(np.any(sd_xy > 0) or np.any(sd_theta > 0))
        self._sd = np.stack([sd_xy, sd_xy, sd_theta], axis=1)
        self._rng = rng
        self._error = np.zeros((len(sd_xy), 3))
        self._last_xy: np.ndarray | None = None

    def reported(self, poses: np.ndarray) -> np.ndarray | None:
        """The poses each robot believes it has, given the true ones (n x 3); None if no drift."""
        if not self.enabled:
            return None
        last = poses[:, :2] if self._last_xy is None else self._last_xy
        travelled = np.hypot(*(poses[:, :2] - last).T)
        self._error += self._rng.standard_normal(self._error.shape) * self._sd * travelled[:, None]
        self._last_xy = poses[:, :2].copy()
        believed: np.ndarray = poses + self._error
        believed[:, 2] = (believed[:, 2] + np.pi) % (2 * np.pi) - np.pi
        return believed
