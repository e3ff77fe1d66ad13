"""Team mode's radio range, judged by one receiver from what it hears (bench mode: `netem.reach`).

No numpy here: a robot process stays lean.
"""

from __future__ import annotations

import math
from collections.abc import Mapping


class HeardReach:
    """The range rule of `netem.reach`, applied by one receiver on receive (`agent.process`).

    A robot process does not see the others' positions, so it judges by what it hears: a
    ``State`` carries its sender's pose when it was sent, exact; any other message is judged by
    its sender's latest ``State`` (every shell sends one at least every heartbeat period, so
    that position is at most a heartbeat period old) and dropped while none has come in. The
    receiver's own position is that of its latest observation.
    """

    def __init__(self, robot: int, ranges_m: Mapping[int, float]) -> None:
        self.robot = robot
        self._range_m = {r: float(v) for r, v in ranges_m.items() if math.isfinite(v)}
        self._peer_xy: dict[int, tuple[float, float]] = {}
        self._xy: tuple[float, float] | None = None
        self.dropped = 0

    def moved(self, xy: tuple[float, float]) -> None:
        """This robot's own position now."""
        self._xy = xy

    def admits(self, sender: int, pose: tuple[float, ...] | None) -> bool:
        """True if a message from sender (`pose`: its State's, else None) is in range."""
        if pose is not None:
            self._peer_xy[sender] = (pose[0], pose[1])
        range_m = self._range_m.get(sender)
        if range_m is None or sender == self.robot:
            return True
        at, me = self._peer_xy.get(sender), self._xy
        ok = at is not None and me is not None and _within(at, me, range_m)
        self.dropped += not ok
        return ok


def _within(a: tuple[float, float], b: tuple[float, float], range_m: float) -> bool:
    return (a[0] - b[0]) ** 2 + (a[1] - b[1]) ** 2 <= range_m * range_m
