"""Bench mode: every robot's engine in one process, in lockstep, on virtual time.

Each tick: every robot's lossy receiver releases what is due, then every engine steps on the
same sim time, then every outbox is published. A message sent at tick k therefore arrives at
tick k+1 at the earliest, whatever the order of the robots, so a run depends only on its seed.
Robot-to-robot traffic crosses an in-memory bus through the lossy-link layer, exactly the
layer that team mode puts in front of Zenoh.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

from agent.engine import RoleEngine, StepResult
from netem.bus import LossyBus
from netem.net import Netem
from rolecast.sim.trace import Trace
from wire.body import Observation
from wire.bus import MemoryBus, event_key, state_key
from wire.messages import PeerMessage, State


@dataclass
class BenchResult:
    """What a bench run produced."""

    trace: Trace
    ticks: int
    sim_time_s: float
    completed: bool
    counters: dict[str, int] = field(default_factory=dict)


class Bench:
    """Steps a team of engines in lockstep over the in-memory bus and the lossy links."""

    def __init__(
        self, team: str, engines: Mapping[int, RoleEngine], netem: Netem, dt_s: float
    ) -> None:
        self.team = team
        self.engines = dict(sorted(engines.items()))
        self.netem = netem
        self.dt_s = dt_s
        self.bus = MemoryBus()
        self.tick = 0
        self.now_s = 0.0
        self.last_s = 0.0
        self.trace = Trace(initial={r: e.mode for r, e in self.engines.items()})
        self._inbox: dict[int, list[PeerMessage]] = {r: [] for r in self.engines}
        self._keys: dict[tuple[int, int], str] = {}  # (sender, 0 state | 1 event) -> key
        self._receivers = {r: self._receiver(r) for r in self.engines}

    def _receiver(self, robot: int) -> LossyBus:
        lossy = LossyBus(self.bus, self.netem, robot)
        inbox = self._inbox[robot]
        lossy.subscribe(state_key(self.team, "*"), lambda _k, m: inbox.append(m))
        lossy.subscribe(event_key(self.team, "*"), lambda _k, m: inbox.append(m))
        return lossy

    def step(
        self, observations: Mapping[int, Observation] | None = None, now_s: float | None = None
    ) -> list[StepResult]:
        """One lockstep tick (at now_s, else tick x dt_s); each robot's result in id order."""
        now_s = self.now_s if now_s is None else now_s
        for lossy in self._receivers.values():
            lossy.advance(now_s)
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
                self._publish(result)
        self.tick += 1
        self.now_s = self.tick * self.dt_s
        self.last_s = now_s
        return results

    def _publish(self, result: StepResult) -> None:
        keys = self._keys
        for msg in result.outbox:
            kind = 0 if type(msg) is State else 1
            key = keys.get((msg.sender, kind))
            if key is None:
                team = self.team
                key = keys[msg.sender, kind] = (state_key if kind == 0 else event_key)(
                    team, msg.sender
                )
            self.bus.publish(key, msg)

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
