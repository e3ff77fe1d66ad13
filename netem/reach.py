"""Who hears whom: a radio's communication range, found on a grid without looking at every robot.

Theory of operation
-------------------
Each robot has a communication range (``math.inf``: unlimited, the paper's case). A message
reaches a robot within its *sender's* range, distances measured between the robots' true
positions at the tick it is sent; the sender always hears itself (loopback). ``place(ids, xy)``
is fed every robot's position once per tick; ``receivers(sender)`` answers with the ids in
range, in ascending order, as a plain bus would deliver them.

With every range unlimited, ``receivers`` is the whole team and ``place`` does nothing. Else
the robots are binned on a square grid whose cell is the largest finite range, so the robots a
sender can reach lie in its own cell and the eight around it: a query looks at those few cells,
not the team. A sender of unlimited range reaches the whole team. Answers are cached until the
next ``place``, since a robot may send several messages in one tick.

Sans-IO and deterministic: no clock, no randomness, no iteration over sets.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping, Sequence

import numpy as np

UNLIMITED = math.inf


class Reach:
    """The receivers in range of each sender, from the positions of the latest tick."""

    def __init__(self, ranges_m: Mapping[int, float]) -> None:
        for robot, range_m in ranges_m.items():
            if not range_m > 0.0:
                raise ValueError(f"comm_range_m: robot {robot}: must be > 0, got {range_m!r}")
        self.ids = tuple(sorted(ranges_m))
        self._range_m = {r: float(ranges_m[r]) for r in self.ids}
        finite = [v for v in self._range_m.values() if math.isfinite(v)]
        self.limited = bool(finite)
        self.cell_m = max(finite) if finite else UNLIMITED
        self._index = {r: i for i, r in enumerate(self.ids)}
        self._ids = np.array(self.ids, dtype=np.int64)
        self._xy = np.zeros((len(self.ids), 2))
        self._cells: dict[tuple[int, int], np.ndarray] = {}
        self._cell_of: list[tuple[int, int]] = []
        self._cache: dict[int, tuple[int, ...]] = {}

    def range_m(self, robot: int) -> float:
        """Robot's communication range (inf: unlimited)."""
        return self._range_m[robot]

    def place(self, ids: Sequence[int], xy: np.ndarray) -> None:
        """Every robot's position now (rows of xy in the order of ids; others keep theirs)."""
        if not self.limited:
            return
        rows = [self._index[r] for r in ids]
        self._xy[rows] = xy
        cells = np.floor(self._xy / self.cell_m).astype(np.int64)
        order = np.lexsort((cells[:, 1], cells[:, 0]))  # stable: ids ascend within a cell
        keys = cells[order]
        starts = np.flatnonzero(np.any(np.diff(keys, axis=0) != 0, axis=1)) + 1
        bounds = [0, *starts.tolist(), len(order)]
        self._cells = {
            (int(keys[a, 0]), int(keys[a, 1])): order[a:b]
            for a, b in itertools.pairwise(bounds)
            if b > a
        }
        self._cell_of = [(int(cx), int(cy)) for cx, cy in cells.tolist()]
        self._cache = {}

    def receivers(self, sender: int) -> tuple[int, ...]:
        """Ids of the robots that sender's message reaches now, ascending (sender included)."""
        hit = self._cache.get(sender)
        if hit is None:
            hit = self._cache[sender] = self._find(sender)
        return hit

    def in_range(self, sender: int, dst: int) -> bool:
        """True if a message from sender reaches dst now."""
        return dst in self.receivers(sender)

    def _find(self, sender: int) -> tuple[int, ...]:
        range_m = self._range_m.get(sender, UNLIMITED)
        if not math.isfinite(range_m):
            return self.ids
        i = self._index[sender]
        cx, cy = self._cell_of[i]
        near = [
            rows
            for dx in (-1, 0, 1)
            for dy in (-1, 0, 1)
            if (rows := self._cells.get((cx + dx, cy + dy))) is not None
        ]
        rows = np.concatenate(near)
        d = self._xy[rows] - self._xy[i]
        hit = rows[(d[:, 0] ** 2 + d[:, 1] ** 2) <= range_m * range_m]
        return tuple(sorted(self._ids[hit].tolist()))
