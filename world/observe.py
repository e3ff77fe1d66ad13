"""Build robots' observations from one read of the world's state, and model odometry drift.

The world builds many observations per second from state it has just checked to be finite, so
it fills the frozen message dataclasses directly instead of running their per-field validation
(which guards what arrives from a network). `WorldSim(check_observations=True)` runs that
validation on every observation, and the tests do.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from wire.body import SEEN_MAX, ObjectSeen, Observation, ObstacleSeen, RobotSeen
from world.sensing import Scan, in_rect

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


def _obstacle_seen(ident: int, x: float, y: float, distance_m: float) -> ObstacleSeen:
    seen: ObstacleSeen = _new(ObstacleSeen)
    _ob_id(seen, ident)
    _ob_x(seen, x)
    _ob_y(seen, y)
    _ob_d(seen, distance_m)
    return seen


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
    poses: list[list[float]]  # as each robot believes (odometry drift included)
    true_poses: list[tuple[float, float, float]]  # as others see them
    vels: list[list[float]]
    arms: list[tuple[float, float, float, float]]
    grasping: list[int]
    events: list[tuple[str, ...]]
    seq: int
    scan: Scan
    goal_seen: list[bool]
    goal: tuple[float, float, float, float] | None
    obj_info: list[ObjectInfo]
    obj_xy: list[list[float]]


def _objects_seen(
    f: Frame, seen: list[int], cache: dict[int, ObjectSeen]
) -> tuple[ObjectSeen, ...]:
    result = []
    for j in seen:
        item = cache.get(j)
        if item is None:
            info, (x, y) = f.obj_info[j], f.obj_xy[j]
            item = _object_seen(info.id, x, y, info.k, info.v, in_rect((x, y), f.goal))
            cache[j] = item
        result.append(item)
    return tuple(result)


def _nearest(seen: list[int], points: Sequence[Sequence[float]], p: Sequence[float]) -> list[int]:
    """The SEEN_MAX nearest of `seen`: an observation carries no more."""
    return sorted(seen, key=lambda j: (points[j][0] - p[0]) ** 2 + (points[j][1] - p[1]) ** 2)[
        :SEEN_MAX
    ]


def _observation(f: Frame, i: int, cache: dict[int, ObjectSeen]) -> Observation:
    robots_seen, objects_seen, hits = f.scan[0][i], f.scan[1][i], f.scan[2][i]
    ids, poses = f.robot_ids, f.true_poses
    if len(robots_seen) > SEEN_MAX:
        robots_seen = _nearest(robots_seen, poses, poses[i])
    if len(objects_seen) > SEEN_MAX:
        objects_seen = _nearest(objects_seen, f.obj_xy, poses[i])
    if len(hits) > SEEN_MAX:
        hits = sorted(hits, key=lambda hit: hit[3])[:SEEN_MAX]
    obs: Observation = _new(Observation)
    _o_sender(obs, WORLD_SENDER)
    _o_seq(obs, f.seq)
    _o_t(obs, f.t_s)
    _o_robot(obs, ids[i])
    _o_pose(obs, tuple(f.poses[i]))
    _o_vel(obs, tuple(f.vels[i]))
    _o_arm(obs, f.arms[i])
    _o_grasping(obs, f.grasping[i])
    _o_obstacles(obs, tuple([_obstacle_seen(*hit) for hit in hits]))
    _o_objects(obs, _objects_seen(f, objects_seen, cache) if objects_seen else ())
    _o_robots(obs, tuple([_robot_seen(ids[j], poses[j]) for j in robots_seen]))
    _o_goal(obs, f.goal if f.goal_seen[i] else None)
    _o_events(obs, f.events[i])
    return obs


def observations(frame: Frame) -> dict[int, Observation]:
    """Every robot's observation, keyed by robot id (an object seen by several is shared)."""
    cache: dict[int, ObjectSeen] = {}
    return {rid: _observation(frame, i, cache) for i, rid in enumerate(frame.robot_ids)}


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
