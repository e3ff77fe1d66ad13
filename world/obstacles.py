"""Static obstacles and walls for sensing: exact nearest points, and a grid that prunes them.

The grid is built once per sensing radius: each cell lists the obstacles whose bounding box
comes within (radius + half the cell's diagonal) of the cell's centre, a superset of those
within the radius of any point in the cell. A query is then one cell lookup and an exact
nearest-point test of the few candidates.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from scenarios.geometry import Circle, obstacle_footprint
from scenarios.schema import Scenario
from wire.body import WALL_ID_BASE

CELLS_MAX = 40_000

Point = tuple[float, float]
Edge = tuple[float, float, float, float, float]  # (ax, ay, ux, uy, 1 / |u|^2)
Box = tuple[float, float, float, float]  # (x_min, y_min, x_max, y_max)


def _edge(a: Point, b: Point) -> Edge:
    ux, uy = b[0] - a[0], b[1] - a[1]
    return (a[0], a[1], ux, uy, 1.0 / ((ux * ux + uy * uy) or 1e-18))


def nearest_on_edges(px: float, py: float, edges: tuple[Edge, ...]) -> Point:
    """The point of a chain of edges nearest to (px, py)."""
    best, best_d2 = (px, py), math.inf
    for ax, ay, ux, uy, inv in edges:
        t = ((px - ax) * ux + (py - ay) * uy) * inv
        t = 0.0 if t < 0.0 else 1.0 if t > 1.0 else t
        qx, qy = ax + t * ux, ay + t * uy
        d2 = (px - qx) * (px - qx) + (py - qy) * (py - qy)
        if d2 < best_d2:
            best, best_d2 = (qx, qy), d2
    return best


@dataclass(frozen=True, slots=True)
class StaticObstacle:
    """An obstacle or wall as sensing sees it: edges (polygon, wall) or a disc."""

    id: int
    edges: tuple[Edge, ...]  # empty for a disc
    center: Point
    radius_m: float  # a disc's radius
    box: Box

    def nearest(self, px: float, py: float) -> Point:
        """The obstacle's boundary point nearest to (px, py)."""
        if self.edges:
            return nearest_on_edges(px, py, self.edges)
        dx, dy = px - self.center[0], py - self.center[1]
        scale = self.radius_m / (math.hypot(dx, dy) or 1e-12)
        return (self.center[0] + dx * scale, self.center[1] + dy * scale)


def _from_scenario(i: int, sc: Scenario) -> StaticObstacle:
    shape = obstacle_footprint(sc.obstacles[i])
    if isinstance(shape, Circle):
        box = (shape.x - shape.r, shape.y - shape.r, shape.x + shape.r, shape.y + shape.r)
        return StaticObstacle(i, (), (shape.x, shape.y), shape.r, box)
    vs = shape.vertices
    edges = tuple(_edge(vs[k], vs[(k + 1) % len(vs)]) for k in range(len(vs)))
    xs, ys = [v[0] for v in vs], [v[1] for v in vs]
    return StaticObstacle(i, edges, (0.0, 0.0), 0.0, (min(xs), min(ys), max(xs), max(ys)))


def static_obstacles(sc: Scenario) -> list[StaticObstacle]:
    """The scenario's obstacles (ids = index), then its walls (ids WALL_ID_BASE + side)."""
    found = [_from_scenario(i, sc) for i in range(len(sc.obstacles))]
    if sc.arena.walls:
        w, h = sc.arena.width_m, sc.arena.height_m
        corners = ((0.0, 0.0), (w, 0.0), (w, h), (0.0, h))  # sides: bottom, right, top, left
        for side in range(4):
            a, b = corners[side], corners[(side + 1) % 4]
            box = (min(a[0], b[0]), min(a[1], b[1]), max(a[0], b[0]), max(a[1], b[1]))
            found.append(StaticObstacle(WALL_ID_BASE + side, (_edge(a, b),), a, 0.0, box))
    return found


class ObstacleGrid:
    """For each cell of the arena, the obstacles that may lie within `range_m` of it."""

    def __init__(self, obstacles: list[StaticObstacle], bounds: Box, range_m: float) -> None:
        x0, y0, x1, y1 = bounds
        self._x0, self._y0 = x0, y0
        self._cell = max(0.5, math.sqrt((x1 - x0) * (y1 - y0) / CELLS_MAX))
        self._nx = max(1, math.ceil((x1 - x0) / self._cell))
        self._ny = max(1, math.ceil((y1 - y0) / self._cell))
        self._all = tuple(range(len(obstacles)))
        cx = x0 + (np.arange(self._nx) + 0.5) * self._cell
        cy = y0 + (np.arange(self._ny) + 0.5) * self._cell
        px, py = (a.ravel()[:, None] for a in np.meshgrid(cx, cy, indexing="ij"))
        box = np.array([o.box for o in obstacles], dtype=float).reshape(-1, 4)
        dx = np.maximum(np.maximum(box[None, :, 0] - px, px - box[None, :, 2]), 0.0)
        dy = np.maximum(np.maximum(box[None, :, 1] - py, py - box[None, :, 3]), 0.0)
        reach = range_m + self._cell * math.sqrt(2) / 2
        near = dx * dx + dy * dy <= reach * reach
        self._cells = [tuple(np.flatnonzero(row).tolist()) for row in near]

    def candidates(self, x: float, y: float) -> tuple[int, ...]:
        """Indices of the obstacles that may be within range of (x, y)."""
        i, j = int((x - self._x0) // self._cell), int((y - self._y0) // self._cell)
        if 0 <= i < self._nx and 0 <= j < self._ny:
            return self._cells[i * self._ny + j]
        return self._all  # outside the arena: test them all
