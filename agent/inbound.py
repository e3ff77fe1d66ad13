"""What a robot takes in from the network: its receive checks (``wire.guard``), sans-IO.

The robot shell (``agent.process``) asks before it uses each frame; a frame that fails is
counted by kind in ``drops`` and goes no further. Times are sim seconds, except ``wall_s``,
a monotonic wall clock the shell reads and passes in.

* **Peer frames** (States, Events, Acks on ``rc/<team>/robot/<id>/state|event``): the key's id
  must be plain digits, equal the frame's sender and name a robot of the team; an Event may
  not be named ``peer_lost`` (the shell makes those itself, for its engine only); the frame's
  sim time may not be beyond the horizon; a State's seq must move forward by a bounded step
  (``wire.guard.SeqGuard``).
* **Observations**: only the world (sender 0), only for this robot, only once this robot has
  said it is ready, and no later than the horizon.
* **Tokens** (``alive/<id>``): a key that is not a plain id, or names a robot outside the team.
* **Results**: only from the world, no later than the horizon. The shell also takes a result
  back if a newer observation follows it (``revoked``): the world observes nothing after the
  end, so that result was not the world's.

The horizon is the latest sim time the world can have reached: rtf × the wall time since
this robot said it was ready, plus a margin (``wire.guard.horizon_s``); a robot not told its
world's rtf (``rolecast robot`` without ``--rtf``) assumes the most any team runs at.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

from wire.body import Observation
from wire.guard import (
    BAD_KEY,
    EARLY,
    FAR_TIME,
    HORIZON_SLACK_S,
    SPOOFED,
    Drops,
    SeqGuard,
    horizon_s,
)
from wire.messages import Ack, Event, State
from wire.team import RESEND, RESULT, WORLD, WORLD_ID, robot_of

PEER_LOST = "peer_lost"  # the event the shell injects when a peer is lost; never sent


class RobotInbound:
    """The receive checks of robot `robot` of `team`, in a world paced at `rtf`."""

    def __init__(self, robot: int, team: Iterable[int], rtf: float | None) -> None:
        self.robot = robot
        self.team = frozenset(team) | {robot}
        self.rtf = rtf
        self.drops = Drops()
        self.seqs = SeqGuard()
        self.ready_wall_s: float | None = None  # when this robot said it was ready
        self.revoked = 0  # results taken back because an observation followed them

    def horizon_s(self, wall_s: float) -> float:
        """The latest sim time a real frame can carry at `wall_s`."""
        if self.ready_wall_s is None:  # sim time has not started: the world waits for us
            return HORIZON_SLACK_S
        return horizon_s(self.rtf, wall_s - self.ready_wall_s)

    def _drop(self, kind: str) -> bool:
        self.drops.add(kind)
        return False

    def peer(self, key: str, msg: Any, now_s: float, wall_s: float) -> bool:
        """True to take a peer frame on `key` (not this robot's own); else counted."""
        return self.origin(key, msg) and self.timing(msg, now_s, wall_s)

    def origin(self, key: str, msg: Any) -> bool:
        """The checks of a peer frame that need no clock: its key, sender and kind (the shell
        runs them on arrival, before the lossy layer, so that a forged frame never draws on a
        link's seeded stream nor counts as link traffic)."""
        sender = robot_of(key)
        if sender is None:
            return self._drop(BAD_KEY)
        if type(msg) not in (State, Event, Ack) or sender != msg.sender:
            return self._drop(SPOOFED)
        if sender not in self.team or (type(msg) is Event and msg.name == PEER_LOST):
            return self._drop(SPOOFED)
        return True

    def timing(self, msg: State | Event | Ack, now_s: float, wall_s: float) -> bool:
        """The checks of a peer frame at its delivery, at sim time `now_s`: its stamp, and a
        State's seq."""
        if msg.t_s > self.horizon_s(wall_s):
            return self._drop(FAR_TIME)
        if type(msg) is State:
            kind = self.seqs.check(msg.sender, msg.seq, now_s)
            if kind is not None:
                return self._drop(kind)
        return True

    def observation(self, obs: Any, wall_s: float) -> bool:
        """True to take an observation from this robot's key; else counted."""
        if type(obs) is not Observation or obs.sender != WORLD_ID or obs.robot != self.robot:
            return self._drop(SPOOFED)
        if self.ready_wall_s is None:
            return self._drop(EARLY)
        if obs.t_s > self.horizon_s(wall_s):
            return self._drop(FAR_TIME)
        return True

    def result(self, msg: Any, wall_s: float) -> bool:
        """True to take a frame on the world's result key (a result, or a resend request)."""
        if type(msg) is not Event or msg.sender != WORLD_ID or msg.name not in (RESULT, RESEND):
            return self._drop(SPOOFED)
        if msg.t_s > self.horizon_s(wall_s):
            return self._drop(FAR_TIME)
        return True

    def token(self, key: str) -> int | None:
        """The team robot an ``alive/<id>`` key names, or None (counted, unless the world's)."""
        robot = robot_of(key)
        if robot is None:
            if not key.endswith("/" + WORLD):
                self.drops.add(BAD_KEY)
            return None
        if robot not in self.team:
            self.drops.add(SPOOFED)
            return None
        return robot

    def counters(self) -> dict[str, int]:
        """The drop counters, as the final report carries them."""
        return {**self.drops.as_data(), "results_revoked": self.revoked}
