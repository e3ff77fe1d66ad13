"""Bench mode: every robot's engine in one process, in lockstep, on virtual time.

Each tick: every robot's lossy receiver releases what is due, then every engine steps on the
same sim time, then every outbox is published. A message sent at tick k therefore arrives at
tick k+1 at the earliest, whatever the order of the robots, so a run depends only on its seed.
Robot-to-robot traffic crosses the lossy-link layer, the same links that team mode puts in
front of Zenoh, taken a broadcast at a time (``Netem.receive_many``) rather than a receiver at a
time: a message goes to the robots in its sender's communication range (``netem.reach``, fed
with the robots' positions each tick; the whole team by default), each copy queued for its
receiver as a ``netem.bus.LossyBus`` would queue it. A copy due at the time it was sent (no
delay) goes straight to its receiver's inbox for the next tick; a delayed copy waits in one heap
ordered by (deliver_at_s, arrival number), which gives every receiver the order its own
``LossyBus`` would. An ``Event`` or ``Ack`` for one robot is carried to every receiver as on
the bus (the same draws and counters), but only its robot's copies go into an inbox: every
other engine would drop it unread.
"""

from __future__ import annotations

import heapq
import itertools
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

from agent.engine import RoleEngine, StepResult
from netem.net import Netem
from netem.reach import UNLIMITED, Reach
from rolecast.sim.trace import Trace
from wire.body import Observation
from wire.messages import BROADCAST, PeerMessage, State


@dataclass
class BenchResult:
    """What a bench run produced."""

    trace: Trace
    ticks: int
    sim_time_s: float
    completed: bool
    counters: dict[str, int] = field(default_factory=dict)


def _dest(msg: PeerMessage) -> int:
    """Whom a message is for: an ``Event`` or ``Ack`` names its robot (or BROADCAST), a
    ``State`` is for everyone."""
    return BROADCAST if isinstance(msg, State) else msg.dest


def _reads(msg: PeerMessage, robot: int) -> bool:
    """Whether `robot`'s engine reads msg at all: an engine drops, unread, an ``Event`` or an
    ``Ack`` for another robot (``RoleEngine._receive``), so the bench leaves such copies out
    of its inbox. Each is still carried, drawn for and counted by its link (and in
    ``deliveries``), so every outcome is the same."""
    dest = _dest(msg)
    return dest in (BROADCAST, robot)


class Bench:
    """Steps a team of engines in lockstep over the in-memory bus and the lossy links."""

    def __init__(
        self,
        team: str,
        engines: Mapping[int, RoleEngine],
        netem: Netem,
        dt_s: float,
        reach: Reach | None = None,
    ) -> None:
        self.team = team
        self.engines = dict(sorted(engines.items()))
        self.netem = netem
        self.dt_s = dt_s
        self.reach = reach if reach is not None else Reach(dict.fromkeys(self.engines, UNLIMITED))
        self.tick = 0
        self.now_s = 0.0
        self.last_s = 0.0
        self.trace = Trace(initial={r: e.mode for r, e in self.engines.items()})
        self._inbox: dict[int, list[PeerMessage]] = {r: [] for r in self.engines}
        self._delayed: list[tuple[float, int, int, PeerMessage]] = []
        self._arrivals = 0
        self.deliveries = 0  # copies put in an inbox so far

    def step(
        self, observations: Mapping[int, Observation] | None = None, now_s: float | None = None
    ) -> list[StepResult]:
        """One lockstep tick (at now_s, else tick x dt_s); each robot's result in id order."""
        now_s = self.now_s if now_s is None else now_s
        self._release(now_s)
        results = []
        transitions, events = self.trace.transitions, self.trace.events
        for robot, engine in self.engines.items():
            inbox = self._inbox[robot]
            obs = observations.get(robot) if observations is not None else None
            if inbox:
                result = engine.step(now_s, obs, tuple(inbox))
                inbox.clear()
            else:
                result = engine.step(now_s, obs, ())
            if result.transitions:
                transitions.extend(result.transitions)
            if result.events:
                events.extend(result.events)
            results.append(result)
        for result in results:
            if result.outbox:
                self._publish(result, now_s)
        self.tick += 1
        self.now_s = self.tick * self.dt_s
        self.last_s = now_s
        return results

    def _release(self, now_s: float) -> None:
        """Move the delayed copies due by now_s into their receivers' inboxes, in time order."""
        delayed, inbox = self._delayed, self._inbox
        while delayed and delayed[0][0] <= now_s:
            _, _, dst, msg = heapq.heappop(delayed)
            if _reads(msg, dst):
                inbox[dst].append(msg)
            self.deliveries += 1

    def _publish(self, result: StepResult, now_s: float) -> None:
        inbox, receive_many, receivers = self._inbox, self.netem.receive_many, self.reach.receivers
        for msg in result.outbox:
            at_once, later = receive_many(now_s, msg, receivers(msg.sender))
            self.deliveries += len(at_once)
            dest = _dest(msg)
            if dest == BROADCAST:
                for dst in at_once:  # due at once: before any delayed copy still queued
                    inbox[dst].append(msg)
            elif dest in inbox:  # to one robot: only its copies are read (see `_reads`)
                inbox[dest].extend(itertools.repeat(msg, at_once.count(dest)))
            for dst, t_s in later:
                self._arrivals += 1
                heapq.heappush(self._delayed, (t_s, self._arrivals, dst, msg))

    def run(self, until: Callable[[Bench], bool], duration_s_max: float) -> BenchResult:
        """Tick until `until(self)` holds or duration_s_max of sim time has passed."""
        completed = until(self)
        while not completed and self.now_s < duration_s_max:
            self.step()
            completed = until(self)
        return BenchResult(self.trace, self.tick, self.now_s, completed, self.counters())

    def counters(self) -> dict[str, int]:
        """Totals over the team: messages sent, lost, retransmitted and the rest."""
        totals = self.netem.totals()
        sent = sum(e.counters["sent"] for e in self.engines.values())
        retx = sum(e.reliable.counters.retransmissions for e in self.engines.values())
        return {
            "messages_sent": sent,
            "messages_lost": totals.dropped,
            "messages_duplicated": totals.duplicated,
            "retransmissions": retx,
            "unhandled": sum(e.counters["unhandled"] for e in self.engines.values()),
        }

    def modes(self) -> dict[int, str]:
        """Each robot's current role."""
        return {r: e.mode for r, e in self.engines.items()}
