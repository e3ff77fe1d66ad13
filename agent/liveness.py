"""Which teammates are up: liveliness tokens plus a heartbeat deadline in sim time (sans-IO).

Theory of operation
-------------------
Two signals, because each misses a failure the other catches:

* a **token** (a Zenoh liveliness token per robot) goes away at once when a process dies or
  its connection drops — but a hung process (an endless loop, SIGSTOP) keeps its token;
* a **heartbeat** is any ``State`` broadcast (the engine sends one every ``state_period_s``):
  a peer whose latest heartbeat was sent more than ``deadline_s`` of sim time ago is lost,
  hung or not. Every process shares the world's sim time (a heartbeat is stamped with its
  sender's; the receiver polls with the time of its latest observation), so the deadline
  scales with the world's real-time factor and stands still when the world does.

Nothing is reported twice: a lost peer is reported again only after it has come back, which
takes a ``State`` heard while its token is not known to be gone (messages a dead robot sent
before dying may still be in flight; its token is gone by then, so they do not revive it).

The deadline must be long enough that a lossy link does not fake a death:
``heartbeat_deadline_s`` picks enough periods that losing them all in a row has probability
below ``FALSE_LOSS_P`` (each state broadcast is lost independently with ``loss_p``).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

FALSE_LOSS_P = 1e-6
MISSES_MIN = 10


def heartbeat_deadline_s(period_s: float, loss_p: float) -> float:
    """A heartbeat deadline for state broadcasts every period_s over links losing loss_p."""
    if loss_p >= 1.0:
        return math.inf  # nothing is ever heard: only tokens can tell
    misses = MISSES_MIN
    if loss_p > 0.0:
        misses = max(misses, math.ceil(math.log(FALSE_LOSS_P) / math.log(loss_p)))
    return (misses + 1) * period_s  # one more period for the jitter of a real network


def lease_s(deadline_s: float, period_s: float) -> float:
    """The lease on exclusive roles (`agent.engine`) for a heartbeat deadline: two state
    periods shorter, so that it has lapsed before a peer that ran a little behind in sim time
    (a robot steps on its latest observation) can declare the holder lost."""
    return max(period_s, deadline_s - 2.0 * period_s)


@dataclass(frozen=True, slots=True)
class Change:
    """A peer lost (with the reason: "token" or "heartbeat") or back (reason "back")."""

    peer: int
    reason: str
    t_s: float

    @property
    def lost(self) -> bool:
        """True for a loss, False for a return."""
        return self.reason != "back"


class Liveness:
    """Tracks each peer from its token and its heartbeats; see the module docstring."""

    def __init__(self, peers: Iterable[int], deadline_s: float) -> None:
        self.deadline_s = deadline_s
        self._heard_s: dict[int, float | None] = {p: None for p in peers}
        self._token_gone: set[int] = set()
        self._lost: dict[int, str] = {}
        self._changes: list[Change] = []
        self._start_s: float | None = None
        self._now_s = 0.0

    @property
    def lost(self) -> dict[int, str]:
        """The peers lost now, with the reason each was lost."""
        return dict(self._lost)

    def is_lost(self, peer: int) -> bool:
        """True if peer is lost now."""
        return peer in self._lost

    def heard(self, peer: int, sent_s: float) -> None:
        """A heartbeat (State) from peer arrived; it was sent at sim time sent_s."""
        if peer not in self._heard_s:
            return
        last_s = self._heard_s[peer]
        self._heard_s[peer] = sent_s if last_s is None else max(last_s, sent_s)
        if peer in self._lost and peer not in self._token_gone:
            del self._lost[peer]
            self._changes.append(Change(peer, "back", max(sent_s, self._now_s)))

    def token(self, peer: int, alive: bool) -> None:
        """The peer's token appeared (alive) or went away."""
        if peer not in self._heard_s:
            return
        if alive:
            self._token_gone.discard(peer)
            return
        self._token_gone.add(peer)
        self._lose(peer, "token", self._now_s)

    def poll(self, now_s: float) -> list[Change]:
        """Advance to sim time now_s; every change since the last poll, in order."""
        if self._start_s is None:
            self._start_s = now_s
        self._now_s = max(self._now_s, now_s)
        for peer, heard_s in self._heard_s.items():
            since_s = self._start_s if heard_s is None else heard_s
            if peer not in self._lost and now_s - since_s > self.deadline_s:
                self._lose(peer, "heartbeat", now_s)
        changes, self._changes = self._changes, []
        return changes

    def _lose(self, peer: int, reason: str, now_s: float) -> None:
        if peer not in self._lost:
            self._lost[peer] = reason
            self._changes.append(Change(peer, reason, now_s))
