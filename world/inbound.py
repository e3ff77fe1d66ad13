"""What the world takes in from the network: its receive checks (``wire.guard``), sans-IO.

The world shell (``world.process``) asks before it uses each frame; a frame that fails is
counted by kind in ``drops``. The world owns sim time, so its horizon is exact: no robot can
have stepped a tick the world has not published.

* **Commands** (``rc/<team>/world/cmd/<id>``): only from robot ``<id>`` of the team, never
  stamped after the world's own sim time, never older than the latest one taken.
* **Reports** (``rc/<team>/robot/<id>/trace``): only from robot ``<id>`` of the team, never
  stamped after the world's sim time, numbered at most ``REPORT_AHEAD_MAX`` beyond the count
  of that robot's reports received (a robot numbers them from 1; a forged number far ahead
  would be chased as a gap). A final report's ``n_reports`` (how many the robot sent, so how
  many the world asks again for) is clamped to the same bound, so the world's memory for
  missing reports is bounded by the team size times it, whatever a final claims.
* **Tokens** (``rc/<team>/alive/<id>``, ``rc/<team>/ready/<id>``): a key that is not a plain id
  or names no robot of the team is counted and ignored.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable
from typing import Any

from wire.body import Command
from wire.guard import (
    BAD_KEY,
    FAR_TIME,
    IMPLAUSIBLE,
    OUT_OF_ORDER,
    SEQ_JUMP,
    SPOOFED,
    Drops,
    key_id,
)
from wire.messages import Event
from wire.team import REPORT_FINAL, ROUTER_DROPS, ROUTER_DROPS_MAX, WORLD, robot_of

# Reports the world can fetch again after the end: a resend request names at most 60, sent at
# most every 0.1 s for the result timeout (3 s by default). Gaps beyond this many cannot be
# filled, so no real report is numbered further ahead of those received, and a final that
# claims more is clamped.
REPORT_AHEAD_MAX = 60 * 30
TIME_EPS_S = 1e-6


class WorldInbound:
    """The world's receive checks for a team of `robots`."""

    def __init__(self, robots: Iterable[int]) -> None:
        self.robots = frozenset(robots)
        self.drops = Drops()
        self._received: dict[int, int] = {}  # reports taken, per robot

    def _drop(self, kind: str) -> None:
        self.drops.add(kind)

    def _robot(self, key: str, sender: object, index: int = 3) -> int | None:
        robot = key_id(key, index)
        if robot is None:
            self._drop(BAD_KEY)
        elif robot != sender or robot not in self.robots:
            self._drop(SPOOFED)
        else:
            return robot
        return None

    def router_drops(self, msg: Any) -> int | None:
        """The count in a router's `ROUTER_DROPS` event, or None (counted implausible)."""
        n = msg.data.get("acl_denied") if type(msg) is Event and msg.name == ROUTER_DROPS else None
        if type(n) is not int or not 0 <= n <= ROUTER_DROPS_MAX:
            self._drop(IMPLAUSIBLE)
            return None
        return n

    def command(self, key: str, msg: Any, now_s: float, latest_s: float) -> bool:
        """True to take a command on `key` at sim time `now_s` (the robot's latest was
        stamped `latest_s`)."""
        if type(msg) is not Command:
            self._drop(SPOOFED)
            return False
        if self._robot(key, msg.sender, index=4) is None:  # rc/<team>/world/cmd/<id>
            return False
        if msg.t_s > now_s + TIME_EPS_S:
            self._drop(FAR_TIME)
        elif msg.t_s < latest_s:
            self._drop(OUT_OF_ORDER)
        else:
            return True
        return False

    def report(self, key: str, msg: Any, now_s: float) -> Event | None:
        """The report to take from `key` at sim time `now_s` (a final's count clamped), or
        None."""
        if type(msg) is not Event:
            self._drop(SPOOFED)
            return None
        robot = self._robot(key, msg.sender)
        if robot is None:
            return None
        if msg.t_s > now_s + TIME_EPS_S:
            self._drop(FAR_TIME)
            return None
        bound = self._received.get(robot, 0) + 1 + REPORT_AHEAD_MAX
        if msg.seq > bound:
            self._drop(SEQ_JUMP)
            return None
        self._received[robot] = self._received.get(robot, 0) + 1
        n = msg.data.get("n_reports")
        if msg.name == REPORT_FINAL and type(n) is int and n > bound:
            self._drop(IMPLAUSIBLE)
            return dataclasses.replace(msg, data={**msg.data, "n_reports": bound})
        return msg

    def token(self, key: str) -> int | None:
        """The team robot a liveliness key names, or None (counted unless it is the world's)."""
        robot = robot_of(key)
        if robot is None:
            if not key.endswith("/" + WORLD):
                self._drop(BAD_KEY)
            return None
        if robot not in self.robots:
            self._drop(SPOOFED)
            return None
        return robot
