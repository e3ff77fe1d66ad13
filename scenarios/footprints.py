"""Footprints binned on a grid, so that an overlap query looks at the few nearby, not all.

Placing a thousand robots and as many objects at random, and checking a scenario's placements,
would otherwise compare every footprint with every other. Each footprint is filed under every
grid cell its bounding box touches; two footprints that overlap share a cell, so ``near(shape)``
returns every footprint that may overlap `shape` (and some that do not), in the order they
were added.
"""

from __future__ import annotations

import math
from collections.abc import Iterator

from scenarios.geometry import Circle, Footprint

CELL_M = 2.0


def _box(shape: Footprint) -> tuple[float, float, float, float]:
    if isinstance(shape, Circle):
        return shape.x - shape.r, shape.y - shape.r, shape.x + shape.r, shape.y + shape.r
    xs = [x for x, _ in shape.vertices]
    ys = [y for _, y in shape.vertices]
    return min(xs), min(ys), max(xs), max(ys)


class FootprintGrid:
    """Footprints in the order added, with the grid cells their bounding boxes touch."""

    def __init__(self, cell_m: float = CELL_M) -> None:
        self.cell_m = cell_m
        self.items: list[Footprint] = []
        self._cells: dict[tuple[int, int], list[int]] = {}

    def _keys(self, shape: Footprint) -> Iterator[tuple[int, int]]:
        x0, y0, x1, y1 = _box(shape)
        c = self.cell_m
        for i in range(math.floor(x0 / c), math.floor(x1 / c) + 1):
            for j in range(math.floor(y0 / c), math.floor(y1 / c) + 1):
                yield i, j

    def add(self, shape: Footprint) -> None:
        """File one more footprint."""
        index = len(self.items)
        self.items.append(shape)
        for key in self._keys(shape):
            self._cells.setdefault(key, []).append(index)

    def near(self, shape: Footprint) -> list[int]:
        """Indices of the footprints that may overlap `shape`, ascending."""
        found = {k for key in self._keys(shape) for k in self._cells.get(key, ())}
        return sorted(found)
