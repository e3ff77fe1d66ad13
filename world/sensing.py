"""What each robot senses, computed for all robots at once with numpy.

Ranges are measured from the robot's centre. A robot sees:

* another robot whose centre is within its sensing radius;
* an object any part of which (its bounding circle) is within the radius;
* for each obstacle or wall, its nearest point, if that point is within the radius
  (walls have ids ``WALL_ID_BASE + side``, sides 0..3 = bottom, right, top, left; obstacles
  have their index in the scenario's ``obstacles`` list);
* the goal rectangle, if its nearest point is within the radius (inside counts).

Robots and objects are one broadcast of squared distances against thresholds computed once, in
a small team; from ``DENSE_PAIRS_MAX`` robot-body pairs on (a large team), the bodies are binned
on a grid whose cell is the longest reach (sensing radius plus an object's radius), so only the
pairs in neighbouring cells are measured: the same hits, in the same order, at a cost that
grows with the team rather than its square. Obstacles and walls are pruned by a precomputed
grid (`world.obstacles`), a lookup per robot; in a large team with few obstacles, by their
bounding boxes, every robot against every box in one broadcast. Either way exact nearest points
are computed only for the few that may be in range, and only those are touched in Python.

In a small team (the dense case, with few obstacles) one broadcast does all of it (`sense`):
every robot against every *target*, a box given by its corners. A robot or an object is a box
of one point, an obstacle or wall its bounding box, the goal its rectangle. The distance from a
robot p to a box is the gap ``clip(p, low, high) - p`` per axis, squared and summed: for a
point box that is ``(t - p)² = (p - t)²`` bit for bit, and for a real box it is ``low - p`` or
``high - p``, the very differences (up to sign) the separate tests took, so every threshold
test gives the same answer as before. One table of thresholds per (robot, target) holds the
bodies' ranges (folded masks included), the obstacles' box reach and the goal's range. Numpy's
cost here is per call, not per element, so one pass of a dozen calls replaces three; and up to
``FEW_PAIRS_MAX`` pairs (a manipulation scene's few robots) the same tests run in plain floats,
the same subtractions and products in the same order, cheaper than the dozen calls.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np

from scenarios.schema import Scenario
from wire.body import WALL_ID_BASE
from world.obstacles import ObstacleGrid, StaticObstacle, static_obstacles

__all__ = ["WALL_ID_BASE", "ObstacleHit", "Scan", "Sensor", "in_rect"]

Point = tuple[float, float]
ObstacleHit = tuple[int, float, float, float]  # (obstacle id, x_m, y_m, distance_m)


Scan = tuple[list[list[int]], list[list[int]], list[list[ObstacleHit]]]
DENSE_PAIRS_MAX = 40_000  # robots x (robots + objects) up to which one broadcast is cheaper
BOX_MARGIN_M = 1e-6  # an obstacle's box within range + this: its exact distance is measured
BOX_ROBOTS_MIN = 64  # fewer robots: a grid lookup each costs less than the boxes' broadcast
FEW_PAIRS_MAX = 120  # (robot, target) pairs up to which plain floats beat the broadcast
_NEIGHBOURS = [(dx, dy) for dx in (-1, 0, 1) for dy in (-1, 0, 1)]


class Sensor:
    """Range queries of one scenario: robots, objects, obstacles and walls, goal."""

    def __init__(
        self,
        sc: Scenario,
        range_m: np.ndarray,
        obj_radius_m: np.ndarray,
        *,
        dense: bool | None = None,
    ) -> None:
        """`dense`: one broadcast of all pairs (True) or the grids (False); None: by size."""
        n = len(range_m)
        self._n = n
        self._range_m = range_m
        self._ranges: list[float] = range_m.tolist()
        pad = np.concatenate([np.zeros(n), obj_radius_m])
        self._pad = pad
        self._active = np.ones(len(pad), dtype=bool)
        self._dense = n * len(pad) <= DENSE_PAIRS_MAX if dense is None else dense
        if self._dense:  # a pair that is never reported (itself, retired) gets -1: d² >= 0
            self._thr2 = (range_m[:, None] + pad[None, :]) ** 2
            np.fill_diagonal(self._thr2[:, :n], -1.0)
        reach = float(range_m.max(initial=0.0) + pad.max(initial=0.0))
        self._cell_m = max(reach, 1e-3)
        self._obstacles = static_obstacles(sc)
        bounds = (0.0, 0.0, sc.arena.width_m, sc.arena.height_m)
        grids = {r: ObstacleGrid(self._obstacles, bounds, r) for r in sorted(set(range_m.tolist()))}
        self._grids = [grids[r] for r in range_m.tolist()]
        self._boxes: np.ndarray | None = None  # the obstacles' boxes, for a large team
        by_boxes = n >= BOX_ROBOTS_MIN and n * len(self._obstacles) <= DENSE_PAIRS_MAX
        if by_boxes if dense is None else dense:
            self._boxes = np.array([o.box for o in self._obstacles], dtype=float).reshape(-1, 4)
        self._box_reach2 = ((range_m + BOX_MARGIN_M) ** 2)[:, None]
        self._goal = None if sc.goal is None else (*sc.goal.min_m, *sc.goal.max_m)
        targets = len(pad) + len(self._obstacles) + (self._goal is not None)
        self._targets: _Targets | None = None
        if self._dense and n * targets <= DENSE_PAIRS_MAX:
            self._targets = _Targets(
                self._thr2, self._obstacles, self._box_reach2, range_m, self._goal
            )

    def retire(self, obj_index: int) -> None:
        """Stop reporting an object."""
        self._active[self._n + obj_index] = False
        if self._dense:
            self._thr2[:, self._n + obj_index] = -1.0
        if self._targets is not None:
            self._targets.retire(self._n + obj_index)

    def scan(self, xy: np.ndarray, obj_xy: np.ndarray) -> Scan:
        """Per robot: indices of robots seen, of objects seen, and obstacle/wall hits."""
        return self.sense(np.concatenate([xy, obj_xy]))[0]

    def sense(self, bodies_xy: np.ndarray) -> tuple[Scan, list[bool]]:
        """`scan` and `goal_seen` at once, from the positions of the robots then the objects."""
        xy = bodies_xy[: self._n]
        if self._targets is None:
            robots, objects = self._bodies(bodies_xy)
            return (robots, objects, self._obstacle_hits(xy)), self.goal_seen(xy)
        return self._sense_targets(self._targets, bodies_xy)

    def _sense_targets(self, targets: _Targets, bodies_xy: np.ndarray) -> tuple[Scan, list[bool]]:
        """One broadcast against every target (see the module docstring), then the hits sorted
        out by kind: robots, objects, obstacles that may be in range, the goal."""
        n, bodies, first_goal = self._n, len(bodies_xy), targets.first_goal
        robots: list[list[int]] = [[] for _ in range(n)]
        objects: list[list[int]] = [[] for _ in range(n)]
        candidates: list[tuple[int, int]] = []
        goal_seen = [False] * n
        width = targets.width
        for k in targets.hits(bodies_xy):
            r, c = divmod(k, width)
            if c < n:
                robots[r].append(c)
            elif c < bodies:
                objects[r].append(c - n)
            elif c < first_goal:
                candidates.append((r, c - bodies))
            else:
                goal_seen[r] = True
        if not candidates:
            return (robots, objects, [[] for _ in range(n)]), goal_seen
        hits = self._exact_hits(bodies_xy[:n].tolist(), candidates)
        return (robots, objects, hits), goal_seen

    def _bodies(self, targets: np.ndarray) -> tuple[list[list[int]], ...]:
        n = self._n
        xy = targets[:n]
        if self._dense:
            d2 = (xy[:, 0:1] - targets[:, 0]) ** 2 + (xy[:, 1:2] - targets[:, 1]) ** 2
            rows, cols = np.nonzero(d2 <= self._thr2)
        else:
            rows, cols = self._near_pairs(xy, targets)
        robots: list[list[int]] = [[] for _ in range(n)]
        objects: list[list[int]] = [[] for _ in range(n)]
        for r, c in zip(rows.tolist(), cols.tolist(), strict=True):
            if c < n:
                robots[r].append(c)
            else:
                objects[r].append(c - n)
        return robots, objects

    def _near_pairs(self, xy: np.ndarray, targets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(robot, body) index pairs in sensing range, sorted as np.nonzero sorts them, found
        among the bodies of the 3 x 3 grid cells round each robot."""
        n, cell_m = self._n, self._cell_m
        cells = np.floor(targets / cell_m).astype(np.int64)
        low = cells.min(axis=0) - 1
        cells -= low
        stride = int(cells[:, 1].max()) + 2
        keys = cells[:, 0] * stride + cells[:, 1]
        order = np.argsort(keys, kind="stable")
        sorted_keys = keys[order]
        rows_parts, cols_parts = [], []
        for dx, dy in _NEIGHBOURS:
            query = (cells[:n, 0] + dx) * stride + cells[:n, 1] + dy
            lo = np.searchsorted(sorted_keys, query, "left")
            count = np.searchsorted(sorted_keys, query, "right") - lo
            total = int(count.sum())
            if total == 0:
                continue
            starts = np.cumsum(count) - count
            offsets = np.arange(total) - np.repeat(starts, count)
            rows_parts.append(np.repeat(np.arange(n), count))
            cols_parts.append(order[np.repeat(lo, count) + offsets])
        if not rows_parts:
            return np.zeros(0, dtype=np.intp), np.zeros(0, dtype=np.intp)
        rows, cols = np.concatenate(rows_parts), np.concatenate(cols_parts)
        d = xy[rows] - targets[cols]
        thr = self._range_m[rows] + self._pad[cols]
        ok = (d[:, 0] ** 2 + d[:, 1] ** 2 <= thr * thr) & self._active[cols] & (rows != cols)
        rows, cols = rows[ok], cols[ok]
        by_row = np.lexsort((cols, rows))
        return rows[by_row], cols[by_row]

    def _obstacle_hits(self, xy: np.ndarray) -> list[list[ObstacleHit]]:
        if not self._obstacles:
            return [[] for _ in range(self._n)]
        points = xy.tolist()
        return self._exact_hits(points, self._obstacle_candidates(xy, points))

    def _exact_hits(
        self, points: list[list[float]], candidates: Iterable[tuple[int, int]]
    ) -> list[list[ObstacleHit]]:
        """Per robot, the candidate obstacles whose exact nearest point is within range."""
        hits: list[list[ObstacleHit]] = [[] for _ in range(self._n)]
        obstacles, ranges = self._obstacles, self._ranges
        for r, k in candidates:
            px, py = points[r]
            obstacle = obstacles[k]
            qx, qy = obstacle.nearest(px, py)
            dist = math.hypot(px - qx, py - qy)
            if dist <= ranges[r]:
                hits[r].append((obstacle.id, qx, qy, dist))
        return hits

    def _obstacle_candidates(
        self, xy: np.ndarray, points: list[list[float]]
    ) -> Iterable[tuple[int, int]]:
        """(robot, obstacle) pairs that may be within range, by robot, obstacles ascending: a
        few boxes against every robot in one broadcast (their bounding box within range, and
        a margin for rounding), else each robot's cell of the precomputed grid."""
        if self._boxes is None:
            return (
                (r, k)
                for r, (px, py) in enumerate(points)
                for k in self._grids[r].candidates(px, py)
            )
        b = self._boxes
        dx = np.maximum(np.maximum(b[:, 0] - xy[:, 0:1], xy[:, 0:1] - b[:, 2]), 0.0)
        dy = np.maximum(np.maximum(b[:, 1] - xy[:, 1:2], xy[:, 1:2] - b[:, 3]), 0.0)
        rows, cols = np.nonzero(dx * dx + dy * dy <= self._box_reach2)
        return zip(rows.tolist(), cols.tolist(), strict=True)

    def goal_seen(self, xy: np.ndarray) -> list[bool]:
        """Per robot: whether the goal's nearest point is within range."""
        if self._goal is None:
            return [False] * self._n
        g = self._goal
        dx = np.maximum(np.maximum(g[0] - xy[:, 0], xy[:, 0] - g[2]), 0.0)
        dy = np.maximum(np.maximum(g[1] - xy[:, 1], xy[:, 1] - g[3]), 0.0)
        seen: list[bool] = (dx * dx + dy * dy <= self._range_m**2).tolist()
        return seen


class _Targets:
    """The boxes of a small team's one broadcast (see the module docstring): columns are the
    robots and objects (boxes of one point, filled in on every call), the obstacles' bounding
    boxes, then the goal; ``thr2`` is the squared reach of each (robot, target) pair."""

    def __init__(
        self,
        body_thr2: np.ndarray,
        obstacles: list[StaticObstacle],
        box_reach2: np.ndarray,
        range_m: np.ndarray,
        goal: tuple[float, float, float, float] | None,
    ) -> None:
        bodies = body_thr2.shape[1]
        boxes = [o.box for o in obstacles] + ([] if goal is None else [goal])
        corners = np.array(boxes, dtype=float).reshape(-1, 4).T  # x_min, y_min, x_max, y_max
        self.width = bodies + len(boxes)
        self.first_goal = bodies + len(obstacles)  # the goal's column, if it has one
        self.low = np.zeros((2, 1, self.width))  # axes x, y; one row against every robot
        self.high = np.zeros((2, 1, self.width))
        self.low[:, 0, bodies:], self.high[:, 0, bodies:] = corners[:2], corners[2:]
        reach2 = [body_thr2, np.repeat(box_reach2, len(obstacles), axis=1)]
        if goal is not None:  # as goal_seen tests it: the range itself, squared
            reach2.append((range_m**2)[:, None])
        self.thr2 = np.concatenate(reach2, axis=1)
        self.few = self.thr2.size <= FEW_PAIRS_MAX  # then in plain floats (`_hits_few`)
        self._thr2_rows: list[list[float]] = self.thr2.tolist()
        self._boxes = corners.T.tolist()  # (x_min, y_min, x_max, y_max) of each box target

    def retire(self, column: int) -> None:
        """Never report the target of `column` again."""
        self.thr2[:, column] = -1.0
        for row in self._thr2_rows:
            row[column] = -1.0

    def hits(self, bodies_xy: np.ndarray) -> list[int]:
        """Flat indices (robot x width + target) of the pairs within reach, in order."""
        if self.few:
            return self._hits_few(bodies_xy.tolist())
        n = self.thr2.shape[0]
        axes = bodies_xy.T
        self.low[:, 0, : len(bodies_xy)] = axes
        self.high[:, 0, : len(bodies_xy)] = axes
        p = axes[:, :n, None]  # both axes at once: each call does x and y
        gap = np.minimum(np.maximum(p, self.low), self.high) - p
        gap *= gap
        near = gap[0] + gap[1] <= self.thr2
        found: list[int] = near.ravel().nonzero()[0].tolist()
        return found

    def _hits_few(self, points: list[list[float]]) -> list[int]:
        """`hits` for a few pairs, in plain floats: numpy's per-call cost exceeds the work.
        Each gap is the broadcast's ``clip(p, low, high) - p``, the same subtraction."""
        found, width, boxes = [], self.width, self._boxes
        for r, thr2 in enumerate(self._thr2_rows):
            px, py = points[r]
            base = r * width
            for c, (tx, ty) in enumerate(points):  # robots and objects: boxes of one point
                gx, gy = tx - px, ty - py
                if gx * gx + gy * gy <= thr2[c]:
                    found.append(base + c)
            c = len(points)
            for x0, y0, x1, y1 in boxes:
                gx = x0 - px if px < x0 else x1 - px if px > x1 else px - px
                gy = y0 - py if py < y0 else y1 - py if py > y1 else py - py
                if gx * gx + gy * gy <= thr2[c]:
                    found.append(base + c)
                c += 1
        return found


def in_rect(p: Point, rect: tuple[float, float, float, float] | None) -> bool:
    """Whether point p lies in the rectangle (x_min, y_min, x_max, y_max); False if none."""
    return rect is not None and rect[0] <= p[0] <= rect[2] and rect[1] <= p[1] <= rect[3]
