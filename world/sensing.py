"""What each robot senses, computed for all robots at once with numpy.

Ranges are measured from the robot's centre. A robot sees:

* another robot whose centre is within its sensing radius;
* an object any part of which (its bounding circle) is within the radius;
* for each obstacle or wall, its nearest point, if that point is within the radius
  (walls have ids ``WALL_ID_BASE + side``, sides 0..3 = bottom, right, top, left; obstacles
  have their index in the scenario's ``obstacles`` list);
* the goal rectangle, if its nearest point is within the radius (inside counts).

Robots and objects are one broadcast of squared distances against thresholds computed once.
Obstacles and walls are pruned by a precomputed grid (`world.obstacles`), so exact nearest
points are computed only for the few that may be in range. Only hits are touched in Python.
"""

from __future__ import annotations

import math

import numpy as np

from scenarios.schema import Scenario
from wire.body import WALL_ID_BASE
from world.obstacles import ObstacleGrid, static_obstacles

__all__ = ["WALL_ID_BASE", "ObstacleHit", "Scan", "Sensor", "in_rect"]

Point = tuple[float, float]
ObstacleHit = tuple[int, float, float, float]  # (obstacle id, x_m, y_m, distance_m)


Scan = tuple[list[list[int]], list[list[int]], list[list[ObstacleHit]]]


class Sensor:
    """Range queries of one scenario: robots, objects, obstacles and walls, goal."""

    def __init__(self, sc: Scenario, range_m: np.ndarray, obj_radius_m: np.ndarray) -> None:
        n = len(range_m)
        self._n = n
        self._range_m = range_m
        pad = np.concatenate([np.zeros(n), obj_radius_m])
        self._thr2 = (range_m[:, None] + pad[None, :]) ** 2
        self._mask = np.ones((n, n + len(obj_radius_m)), dtype=bool)
        np.fill_diagonal(self._mask[:, :n], False)
        self._obstacles = static_obstacles(sc)
        bounds = (0.0, 0.0, sc.arena.width_m, sc.arena.height_m)
        grids = {r: ObstacleGrid(self._obstacles, bounds, r) for r in sorted(set(range_m.tolist()))}
        self._grids = [grids[r] for r in range_m.tolist()]
        self._goal = None if sc.goal is None else (*sc.goal.min_m, *sc.goal.max_m)

    def retire(self, obj_index: int) -> None:
        """Stop reporting an object."""
        self._mask[:, self._n + obj_index] = False

    def scan(self, xy: np.ndarray, obj_xy: np.ndarray) -> Scan:
        """Per robot: indices of robots seen, of objects seen, and obstacle/wall hits."""
        robots, objects = self._bodies(xy, obj_xy)
        return robots, objects, self._obstacle_hits(xy)

    def _bodies(self, xy: np.ndarray, obj_xy: np.ndarray) -> tuple[list[list[int]], ...]:
        n = self._n
        targets = np.concatenate([xy, obj_xy])
        d2 = (xy[:, None, 0] - targets[None, :, 0]) ** 2 + (
            xy[:, None, 1] - targets[None, :, 1]
        ) ** 2
        rows, cols = np.nonzero((d2 <= self._thr2) & self._mask)
        robots: list[list[int]] = [[] for _ in range(n)]
        objects: list[list[int]] = [[] for _ in range(n)]
        for r, c in zip(rows.tolist(), cols.tolist(), strict=True):
            if c < n:
                robots[r].append(c)
            else:
                objects[r].append(c - n)
        return robots, objects

    def _obstacle_hits(self, xy: np.ndarray) -> list[list[ObstacleHit]]:
        hits: list[list[ObstacleHit]] = [[] for _ in range(self._n)]
        obstacles, ranges = self._obstacles, self._range_m.tolist()
        for r, (px, py) in enumerate(xy.tolist()):
            for k in self._grids[r].candidates(px, py):
                obstacle = obstacles[k]
                qx, qy = obstacle.nearest(px, py)
                dist = math.hypot(px - qx, py - qy)
                if dist <= ranges[r]:
                    hits[r].append((obstacle.id, qx, qy, dist))
        return hits

    def goal_seen(self, xy: np.ndarray) -> list[bool]:
        """Per robot: whether the goal's nearest point is within range."""
        if self._goal is None:
            return [False] * self._n
        g = self._goal
        dx = np.maximum(np.maximum(g[0] - xy[:, 0], xy[:, 0] - g[2]), 0.0)
        dy = np.maximum(np.maximum(g[1] - xy[:, 1], xy[:, 1] - g[3]), 0.0)
        seen: list[bool] = (dx * dx + dy * dy <= self._range_m**2).tolist()
        return seen


def in_rect(p: Point, rect: tuple[float, float, float, float] | None) -> bool:
    """Whether point p lies in the rectangle (x_min, y_min, x_max, y_max); False if none."""
    return rect is not None and rect[0] <= p[0] <= rect[2] and rect[1] <= p[1] <= rect[3]
