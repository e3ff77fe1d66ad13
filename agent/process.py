"""The robot process: one robot's unchanged RoleEngine in an asyncio program on a Zenoh bus.

Theory of operation
-------------------
The shell owns everything the engine must not: the bus, the wall clock, the event loop.

*Stepping.* The world sends this robot an ``Observation`` stamped with sim time. On each one
the shell advances the lossy-link layer to that time (``LossyBus.advance``: robot-to-robot
messages that arrived since the last step become due, faults applied on receive, seeded from
the root seed exactly as in bench mode), steps the engine with ``now = obs.t_s``, and publishes
the outbox (States on the robot's state key, Events and Acks on its event key) and then the
command. So a message sent at tick k reaches a peer's engine at tick k+1 at the earliest, as in
bench mode, and the world knows that a robot whose command came in has sent its messages too.
Handlers run on the loop thread (``ZenohBus`` hands each batch of samples over there), so a
step is never interrupted by a message. Peer messages do not wake the loop (``wake=False``):
they are only used at the next step, and are taken in when the robot's heartbeat timer wakes
it mid-tick and late in each tick (``FLUSH_PHASE`` of the world's schedule, as
``agent.timeline.TickClock`` estimates it), so that what an observation waits behind is only
what arrived after that; at the latest, they are taken in just before the next observation.

*Failure detection* (``agent.liveness``). Every robot declares a liveliness token and watches
its peers' tokens; its State broadcasts are its heartbeats, checked against a deadline in sim
time. A task whose engine broadcasts no states (``state_period_s=None``) gets heartbeat States
from the shell instead (every ``heartbeat_period_s`` of sim time, each robot at its own phase
of the world's tick, after the burst of steps, so that the team's heartbeats do not land while
every robot is stepping),
through the same lossy layer; they are not handed to its engine (in bench mode it never sees a
State either), and their link counters are reported apart. A lost
peer is logged, reported on the trace key, forgotten by the engine and announced to the role
code by an injected ``peer_lost`` event whose sender is the lost robot; its messages are
dropped until it is back. The engine holds exclusive roles on a lease two state periods
shorter than the deadline (`agent.liveness.lease_s`), so a robot in such a role has given it up
before any peer can declare it lost; a peer lost by its token (its process is gone) is
forgotten as dead, one lost by its heartbeat only as unheard (it may be stopped or cut off).

*Stalls.* A robot stopped for a while (SIGSTOP, a host that did not run it) finds, on waking,
the observations and peer messages of the whole stall queued, in an order across connections
that Zenoh does not promise: stepping each old observation in turn would act on stale
positions and judge its peers' heartbeats before their queued States are in. So when an
observation comes more than ``STALL_WALL_S`` of wall time after the previous one, the robot
steps none for ``CATCH_UP_WALL_S``, takes in everything that arrives meanwhile, and then steps
the newest observation only (counted: ``stalls``, ``obs_skipped``).

*Start and end.* A robot declares its ready token (``wire.team.ready_key``) once it has
subscribed and sees the world's token and those of the peers it expects; the world starts sim
time when every robot is ready, so no robot misses the first broadcasts. When the world
publishes the result, the robot sends its final reports (re-sent if the result comes again),
answers the world's requests for reports that did not arrive, and ends when the world's token
goes away (or ``linger_wall_s`` after the result, at the latest). It also ends on ``stop()``
(the CLI calls it on SIGTERM/SIGINT), when the world's token goes away before the result, or
when no observation comes within ``start_timeout_wall_s``.

*Receive checks* (``agent.inbound``). Every peer frame, observation and result is checked
before use (its key, sender, seq and sim time) and a failing one is counted by kind, never
raised. A robot steps each sim time once; observations before it is ready are not the world's;
a result that a newer observation follows was not the world's either, and is taken back (the
run goes on, and the robot's final reports are sent again for the real one).

*Reports* (``wire.team``): each transition and engine event as it happens, peer losses, and at
the end the counters the run's summary needs (messages, lossy-layer counters, latencies).

*Hooks.* ``on_step(obs, result)``, if the composition root gives one, runs after each step and
its publications, outside the step's timing: a recording of the run, say. The shell knows
nothing of what it does, so a robot that records nothing imports nothing for it.
"""

from __future__ import annotations

import asyncio
import itertools
import logging
import math
import time
import uuid
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any, Protocol

from agent.engine import EngineEvent, RoleEngine, StepResult, Transition
from agent.inbound import PEER_LOST, RobotInbound
from agent.liveness import Change, Liveness, lease_s
from agent.timeline import TickClock, TickPhases
from netem.bus import LossyBus
from netem.heard import HeardReach
from netem.link import LinkCounters
from netem.net import Netem
from wire.body import Observation
from wire.bus import (
    Bus,
    Handler,
    Subscription,
    alive_key,
    cmd_key,
    event_key,
    instance_key,
    obs_key,
    state_key,
)
from wire.guard import SPOOFED
from wire.latency import Histogram
from wire.messages import STR_LEN_MAX, Event, PeerMessage, Scalar, State
from wire.team import (
    REPORT_EVENT,
    REPORT_FINAL,
    REPORT_LATENCY,
    REPORT_PEER_BACK,
    REPORT_PEER_LOST,
    REPORT_PHASE,
    REPORT_SENT_BY_NAME,
    REPORT_STATE,
    REPORT_TRANSITIONS,
    RESEND,
    TRANSITIONS_PER_REPORT,
    WORLD,
    WORLD_ID,
    MirrorValue,
    encode_state,
    ready_key,
    result_key,
    robot_of,
    trace_key,
    transitions_data,
    usage,
)
from wire.zenoh_bus import ZenohSettings, process_bus

log = logging.getLogger(__name__)

AliveHandler = Callable[[str, bool], None]
StepHook = Callable[[Observation, StepResult], None]
HOLD_MAX_S = 1.0
KEPT_MAX = 20_000  # reports kept for resending (a few MB at most)
PROBE_KEY = "tx_wall_s"  # stamped into State data when probing latency
HEARTBEAT_PERIOD_S = 0.25  # sim s, for tasks whose engine broadcasts no states
STALL_WALL_S = 0.5  # wall time between two observations after which the robot was stalled
UNIQUE_WALL_S = 0.5  # wall time to hear of another process with this id before joining
EXIT_DUPLICATE = 2
CATCH_UP_WALL_S = 0.2  # then this long taking in the backlog before the next step
# Phases of the world's tick (``agent.timeline.TickClock``): heartbeats go out over the quiet
# part, after the burst of steps, and peer traffic is taken in before the next observation.
BEAT_FIRST, BEAT_LAST = 0.35, 0.75
FLUSH_PHASE = 0.85


class TeamBus(Protocol):
    """What the shell needs of a bus (``wire.zenoh_bus.ZenohBus`` has it all)."""

    def publish(self, key: str, msg: Any) -> None: ...

    def subscribe(self, key_expr: str, handler: Handler, *, wake: bool = True) -> Subscription: ...

    def declare_alive(self, key: str) -> Subscription: ...

    def watch_alive(self, key_expr: str, on_change: AliveHandler) -> Subscription: ...

    def flush(self) -> None:
        """Deliver now what waits for a wake-up (``wake=False`` subscriptions)."""


@dataclass(frozen=True, slots=True)
class RobotConfig:
    """One robot process's settings; times in sim seconds unless they say wall."""

    team: str
    robot: int
    expect: tuple[int, ...]  # peers that must be up before this robot says it is ready
    deadline_s: float  # heartbeat deadline (sim s since the peer's latest state was sent)
    start_timeout_wall_s: float = 60.0
    settle_wall_s: float = 0.2  # after seeing every peer, for their subscriptions to land
    linger_wall_s: float = 5.0  # after the result, at most, for the world's resend requests
    heartbeat_period_s: float = HEARTBEAT_PERIOD_S  # for tasks whose engine sends no states
    probe: bool = False  # stamp States with the wall clock and histogram peers' latencies
    mirror: tuple[str, ...] = ()  # engine variables to report (with the mode) when they change
    rtf: float | None = None  # the world's real-time factor, if known: bounds frames' sim times
    comm_range_m: tuple[tuple[int, float], ...] = ()  # (robot, radio range) of limited radios


class Reporter:
    """Publishes this robot's reports on its trace key, numbered from 1."""

    def __init__(self, bus: TeamBus, team: str, robot: int) -> None:
        self._bus, self._key, self._robot = bus, trace_key(team, robot), robot
        self._seq = itertools.count(1)
        self._kept: dict[int, Event] = {}
        self.sent = 0

    def send(self, name: str, t_s: float, data: Mapping[str, Scalar]) -> None:
        """Publish one report (and keep it, should the world ask for it again)."""
        self.sent += 1
        event = Event(self._robot, next(self._seq), t_s, WORLD_ID, name, data=data)
        if len(self._kept) < KEPT_MAX:
            self._kept[event.seq] = event
        self._bus.publish(self._key, event)

    def resend(self, request: Event) -> None:
        """Publish again the reports a ``resend`` request names."""
        for seq in request.data.values():
            event = self._kept.get(seq) if type(seq) is int else None
            if event is not None:
                self._bus.publish(self._key, event)

    def transitions(self, ts: Sequence[Transition]) -> None:
        """Report a step's transitions, in order: one report for up to
        ``TRANSITIONS_PER_REPORT`` of them at one time, rather than one each (a robot takes a
        self-transition on most messages it hears: a put saved per message)."""
        for _t_s, same in itertools.groupby(ts, key=lambda t: t.t_s):
            batch = list(same)
            for i in range(0, len(batch), TRANSITIONS_PER_REPORT):
                chunk = batch[i : i + TRANSITIONS_PER_REPORT]
                rows = [(t.source, t.target, t.kind.value, t.reason) for t in chunk]
                self.send(REPORT_TRANSITIONS, chunk[0].t_s, transitions_data(rows))

    def event(self, e: EngineEvent) -> None:
        """Report one engine event."""
        self.send(REPORT_EVENT, e.t_s, {"kind": _short(e.kind), "detail": _short(e.detail)})

    def state(self, t_s: float, mode: str, values: Mapping[str, MirrorValue]) -> None:
        """Report the engine's mode and mirrored variables (``wire.team.encode_state``)."""
        self.send(REPORT_STATE, t_s, encode_state(mode, values))


def _due(inbox: list[PeerMessage], now_s: float) -> tuple[list[PeerMessage], list[PeerMessage]]:
    """(due, held): a message sent at sim time t is due at the first step after t, as in
    bench mode, even when its sender stepped on tick t before this robot did. A message
    stamped implausibly far ahead is not held (it cannot come from this run's lockstep)."""
    due = [m for m in inbox if m.t_s < now_s or m.t_s > now_s + HOLD_MAX_S]
    if len(due) == len(inbox):
        return inbox, []
    return due, [m for m in inbox if now_s <= m.t_s <= now_s + HOLD_MAX_S]


def _slot(robot: int, peers: tuple[int, ...]) -> float:
    """This robot's place in [0, 1) among its team's heartbeats (evenly, by id)."""
    team = sorted({robot, *peers})
    return team.index(robot) / len(team)


def _beat_at(slot: float, ticks: int) -> tuple[int, float]:
    """(tick, phase) of a heartbeat slot when a heartbeat period spans `ticks` ticks: which
    of them (0..ticks-1) and where in its quiet part, [BEAT_FIRST, BEAT_LAST). The team's
    beats are spread over every tick of the period, not all sent in one of them."""
    tick, within = divmod(slot * ticks, 1.0)
    return int(tick), BEAT_FIRST + (BEAT_LAST - BEAT_FIRST) * within


def _short(text: str) -> str:
    return text[:STR_LEN_MAX]


class _ProbedBus:
    """A bus whose subscriptions time each probed State from its send to its arrival in this
    process: the bus's ``arrival_wall_s`` (stamped by its receiving thread) if it has one, or
    else the clock when the handler runs; ``timed(sent_wall_s, latency_s)`` gets each."""

    def __init__(
        self, inner: TeamBus, timed: Callable[[float, float], None], clock: Callable[[], float]
    ) -> None:
        self._inner, self._timed, self._clock = inner, timed, clock

    def publish(self, key: str, msg: Any) -> None:
        self._inner.publish(key, msg)

    def subscribe(self, key_expr: str, handler: Handler, *, wake: bool = True) -> Subscription:
        inner = self._inner

        def timed(key: str, msg: Any) -> None:
            if type(msg) is State and PROBE_KEY in msg.data:
                arrived_s = getattr(inner, "arrival_wall_s", None) or self._clock()
                sent_s = float(msg.data[PROBE_KEY])
                self._timed(sent_s, arrived_s - sent_s)
            handler(key, msg)

        return inner.subscribe(key_expr, timed, wake=wake)


class _Admitted:
    """A bus whose subscriptions get only what ``admit(key, msg)`` lets through."""

    def __init__(self, inner: Bus, admit: Callable[[str, Any], bool]) -> None:
        self._inner, self._admit = inner, admit

    def publish(self, key: str, msg: Any) -> None:
        self._inner.publish(key, msg)

    def subscribe(self, key_expr: str, handler: Handler, *, wake: bool = True) -> Subscription:
        admit = self._admit

        def admitted(key: str, msg: Any) -> None:
            if admit(key, msg):
                handler(key, msg)

        return self._inner.subscribe(key_expr, admitted, wake=wake)


class RobotProcess:
    """The shell around one robot's engine; see the module docstring."""

    def __init__(
        self,
        cfg: RobotConfig,
        engine: RoleEngine,
        bus: TeamBus,
        netem: Netem,
        *,
        wall_clock: Callable[[], float] = time.time,
        on_step: StepHook | None = None,
    ) -> None:
        self.cfg, self.engine, self.bus, self.netem = cfg, engine, bus, netem
        self._wall = wall_clock
        self._on_step = on_step
        self.latency = Histogram()
        self.clock = TickClock(cfg.rtf)
        self.phases = TickPhases(self.clock)
        self.inbound = RobotInbound(cfg.robot, engine.peers, cfg.rtf)
        inner = _ProbedBus(bus, self._timed, wall_clock) if cfg.probe else bus
        self.lossy = LossyBus(_Admitted(inner, self._admit), netem, cfg.robot)
        self.reach = HeardReach(cfg.robot, dict(cfg.comm_range_m))
        self.liveness = Liveness(engine.peers, cfg.deadline_s)
        if engine.lease_s is None:
            period_s = engine.state_period_s or cfg.heartbeat_period_s
            engine.lease_s = lease_s(cfg.deadline_s, period_s)
        self.reporter = Reporter(bus, cfg.team, cfg.robot)
        unknown = sorted(set(cfg.mirror) - set(engine.vars))
        if unknown:
            raise ValueError(f"robot {cfg.robot}: mirror: no engine variable {unknown[0]!r}")
        # The (mode, mirrored values) last reported; None before the first step's report.
        self._mirrored: tuple[str, tuple[MirrorValue, ...]] | None = None
        self.counters = {
            "steps": 0,
            "obs_stale": 0,
            "from_lost": 0,
            "stalls": 0,
            "obs_skipped": 0,
            "peer_in": 0,  # peer messages taken in from the bus
            "peer_in_step": 0,  # ... while a step was under way (nothing drains the bus then)
        }
        self._stepping = False
        self._obs_wall_s: float | None = None  # when the latest observation arrived
        self._obs_arrived_s = self._cmd_wall_s = 0.0  # the same by the wall clock; its command
        self._backlog: Observation | None = None  # the newest observation while catching up
        self.exit_code = 0
        self.step_s_max = self.step_s_total = 0.0  # wall time inside steps, for the benchmark
        self._inbox: list[PeerMessage] = []
        self._alive: set[int] = set()
        self._world_seen = False
        self._ready_pending = False
        self._result: Event | None = None
        self._linger: asyncio.TimerHandle | None = None
        self._stepped_t_s = -math.inf  # sim time of the latest observation stepped
        self._subs: list[Subscription] = []
        self._seq = itertools.count(1)
        # A task without state broadcasts (state_period_s None) gets heartbeats from the shell.
        self._own_heartbeat = engine.state_period_s is None
        self._next_beat_s = 0.0
        self._beats = 0
        self._beat_pending: tuple[asyncio.TimerHandle, Observation] | None = None
        self._beat_slot = _slot(cfg.robot, engine.peers)
        self._beat_phase = _beat_at(self._beat_slot, 1)[1]  # set when the tick is known
        self._flush_pending: asyncio.TimerHandle | None = None
        self._started = asyncio.Event()
        # Ordered by start time: of two processes with one id, the later one gives way.
        self._instance = f"{time.time_ns():020d}-{uuid.uuid4().hex[:8]}"
        self._cpu0_s = self._wall0_s = 0.0
        self._done = asyncio.Event()
        self._loop: asyncio.AbstractEventLoop | None = None

    # -- lifecycle -------------------------------------------------------------------------

    async def run(self) -> int:
        """Join the team, step on every observation until the run ends; the exit code."""
        self._loop = asyncio.get_running_loop()
        self._subscribe()
        try:
            await asyncio.wait_for(self._started_or_done(), self.cfg.start_timeout_wall_s)
        except TimeoutError:
            if not self._done.is_set():
                log.error(
                    "robot %d: no observation from the world within %.0f s "
                    "(is the world running, and are the --connect endpoints right?)",
                    self.cfg.robot,
                    self.cfg.start_timeout_wall_s,
                )
                return 1
        await self._done.wait()
        self._close_subscriptions()
        return self.exit_code

    async def _started_or_done(self) -> None:
        started = asyncio.ensure_future(self._started.wait())
        done = asyncio.ensure_future(self._done.wait())
        try:
            await asyncio.wait((started, done), return_when=asyncio.FIRST_COMPLETED)
        finally:
            started.cancel()
            done.cancel()

    def stop(self, code: int = 0) -> None:
        """End the run (from a signal handler, say); idempotent."""
        if not self._done.is_set():
            self.exit_code = code
            self._done.set()

    def _subscribe(self) -> None:
        team, me = self.cfg.team, self.cfg.robot
        self._subs += [
            # Peer messages wait for a wake-up (see the module docstring): only a step uses them.
            self.lossy.subscribe(state_key(team, "*"), self._on_peer, wake=False),
            self.lossy.subscribe(event_key(team, "*"), self._on_peer, wake=False),
            self.bus.subscribe(obs_key(team, me), self._on_obs),
            self.bus.subscribe(result_key(team), self._on_result),
            self.bus.watch_alive(alive_key(team, "*"), self._on_alive),
            self.bus.watch_alive(instance_key(team, me, "*"), self._on_instance),
            self.bus.declare_alive(instance_key(team, me, self._instance)),
        ]
        if self._loop is None:  # stepped by hand (tests): no wait for a duplicate
            self._join()
        else:
            self._loop.call_later(UNIQUE_WALL_S, self._join)

    def _join(self) -> None:
        """Declare this robot alive: after the subscriptions, so a peer that sees it can already
        reach them, and once another process running this robot would have been heard of."""
        if not self._done.is_set():
            self._subs.append(self.bus.declare_alive(alive_key(self.cfg.team, self.cfg.robot)))

    def _on_instance(self, key: str, alive: bool) -> None:
        """Another process runs this robot: the one started later gives way (exit 2)."""
        other = key.rsplit("/", 1)[-1]
        if alive and other < self._instance and not self._done.is_set():
            log.error(
                "robot %d: another process already runs robot %d in team %s "
                "(ids must be unique); this one stops",
                self.cfg.robot,
                self.cfg.robot,
                self.cfg.team,
            )
            self.stop(EXIT_DUPLICATE)

    def _close_subscriptions(self) -> None:
        for sub in reversed(self._subs):
            sub.close()
        self._subs.clear()

    # -- readiness and liveliness ----------------------------------------------------------

    def _on_alive(self, key: str, alive: bool) -> None:
        peer = self.inbound.token(key)
        if peer is None:
            if key.endswith("/" + WORLD):
                self._on_world_token(alive)
            return
        if peer == self.cfg.robot or self._result is not None:  # after the end: nothing to do
            return
        if alive:
            self._alive.add(peer)
        else:
            self._alive.discard(peer)
        self.liveness.token(peer, alive)
        self._apply(self.liveness.poll(self.lossy.now_s))
        self._maybe_ready()

    def _on_world_token(self, alive: bool) -> None:
        if alive:
            self._world_seen = True
            self._maybe_ready()
        elif self._result is not None:
            self.stop()  # the world has everything it wanted
        elif self._world_seen:
            log.error("robot %d: the world has gone before the run ended", self.cfg.robot)
            self.stop(1)

    def _maybe_ready(self) -> None:
        if self._ready_pending or not self._world_seen or self._loop is None:
            return
        if set(self.cfg.expect) <= self._alive:
            self._ready_pending = True
            self._loop.call_later(self.cfg.settle_wall_s, self._declare_ready)

    def _declare_ready(self) -> None:
        if not self._done.is_set():
            self.inbound.ready_wall_s = time.monotonic()
            self._subs.append(self.bus.declare_alive(ready_key(self.cfg.team, self.cfg.robot)))
            log.info("robot %d: ready", self.cfg.robot)

    # -- receiving and stepping ------------------------------------------------------------

    def _own(self, key: str, msg: Any) -> bool:
        me = self.cfg.robot
        return getattr(msg, "sender", None) == me and robot_of(key) == me

    def _admit(self, key: str, msg: Any) -> bool:
        self.counters["peer_in"] += 1  # decoded and handed over by the bus just now
        self.counters["peer_in_step"] += self._stepping
        # Our own messages pass, as in bench mode, where the lossy layer sees them too.
        if self._own(key, msg):
            return True
        if not self.inbound.origin(key, msg):
            return False
        pose = msg.pose if type(msg) is State else None
        return self.reach.admits(msg.sender, pose)

    def _timed(self, sent_wall_s: float, latency_s: float) -> None:
        self.latency.add(latency_s)
        self.phases.peer(sent_wall_s, latency_s)

    def _on_peer(self, key: str, msg: Any) -> None:
        if self._own(key, msg):
            return  # our own, back from the bus
        if self.inbound.timing(msg, self.lossy.now_s, time.monotonic()):
            self._inbox.append(msg)

    def _on_obs(self, key: str, obs: Any) -> None:
        if not self.inbound.observation(obs, time.monotonic()):
            return
        if obs.t_s < self.lossy.now_s or obs.t_s <= self._stepped_t_s or self._done.is_set():
            self.counters["obs_stale"] += 1
            return
        if self._result is not None and obs.t_s > self._result.t_s:
            self._revoke_result()
        if not self._started.is_set():
            self._started.set()
            self._cpu0_s, self._wall0_s = time.process_time(), time.monotonic()
        self._obs_arrived_s = getattr(self.bus, "arrival_wall_s", 0.0) or self._wall()
        self.clock.observed(obs.t_s, self._obs_arrived_s)
        if self._backlog is not None:  # catching up after a stall: keep only the newest
            self.counters["obs_skipped"] += 1
            if obs.t_s >= self._backlog.t_s:
                self._backlog = obs
            return
        wall_s = time.monotonic()
        stalled = self._obs_wall_s is not None and wall_s - self._obs_wall_s > STALL_WALL_S
        self._obs_wall_s = wall_s
        if stalled and self._loop is not None:
            self.counters["stalls"] += 1
            self._backlog = obs
            self._loop.call_later(CATCH_UP_WALL_S, self._caught_up)
            return
        self._step(obs)

    def _caught_up(self) -> None:
        self.bus.flush()  # what is queued yet (peer messages, newer observations) comes first
        obs, self._backlog = self._backlog, None
        self._obs_wall_s = time.monotonic()
        if obs is None or self._done.is_set() or obs.t_s < self.lossy.now_s:
            return
        log.warning("robot %d: stalled; resumes at t=%.2f s", self.cfg.robot, obs.t_s)
        self._step(obs)

    def _step(self, obs: Observation) -> None:
        began_wall_s = self._wall()
        began = time.perf_counter()
        self._stepping = True
        try:
            result = self._step_engine(obs)
        finally:
            self._stepping = False
        took_s = time.perf_counter() - began
        if self.cfg.probe:
            self.phases.stepped(self._obs_arrived_s, began_wall_s, self._cmd_wall_s)
        self.step_s_max = max(self.step_s_max, took_s)
        self.step_s_total += took_s
        if self._on_step is not None:
            self._on_step(obs, result)

    def _step_engine(self, obs: Observation) -> StepResult:
        now_s = self._stepped_t_s = obs.t_s
        self.reach.moved((obs.pose[0], obs.pose[1]))
        self.lossy.advance(now_s)
        inbox, self._inbox = _due(self._inbox, now_s)
        for msg in inbox:
            if type(msg) is State:  # its own stamp: the deadline runs from when it was sent
                self.liveness.heard(msg.sender, min(msg.t_s, now_s))
        self._apply(self.liveness.poll(now_s))
        live = [m for m in inbox if not self.liveness.is_lost(m.sender)]
        self.counters["from_lost"] += len(inbox) - len(live)
        if self._own_heartbeat:  # the task sends no states, so it is given none
            live = [m for m in live if type(m) is not State]
        result = self.engine.step(now_s, obs, live)
        self._send(result)
        if self._own_heartbeat:
            self._heartbeat(obs)
        self._flush_late(now_s)
        self.counters["steps"] += 1
        return result

    def _heartbeat(self, obs: Observation) -> None:
        """Send this step's heartbeat if one is due, at this robot's phase of the tick.

        The whole team steps at once on each tick's observations; heartbeats sent then would
        all arrive while every robot is busy. Each robot sends its own at its phase of the
        world's tick (robots spread evenly over the quiet part of the ticks a heartbeat
        period spans: with beats every 0.25 s and ticks every 0.2 s, half the team beats in
        one tick and half in the next), timed from the
        tick's publication (``agent.timeline.TickClock``), not from this robot's step, which
        the burst itself delays. A beat whose time had not come by the next observation
        (the robot ran late) gives way to that tick's, at its phase: never sent in the burst;
        nor is the first, before the schedule is known (it waits for the next observation).
        The stamp is still the step's sim time.
        """
        pending = self._beat_pending
        if pending is not None:
            pending[0].cancel()
            self._beat_pending = None
        elif obs.t_s < self._next_beat_s:
            return
        if self._loop is not None and not self.clock.ready:
            return  # no schedule to find a phase in yet (one observation): the next step's beat
        if self._beats == 0 and self.clock.ready:  # the first: its tick and phase, known now
            ticks = self._ticks_per_beat()
            tick, self._beat_phase = _beat_at(self._beat_slot, ticks)
            if round(obs.t_s / (self.clock.tick_sim_s or 1.0)) % ticks != tick:
                return
        self._next_beat_s = obs.t_s + self.cfg.heartbeat_period_s
        delay_s = self._until_phase(obs.t_s, self._beat_phase)
        if self._loop is None or delay_s <= 0.0:
            self._beat(obs)
        else:
            self._beat_pending = (self._loop.call_later(delay_s, self._beat, obs), obs)

    def _ticks_per_beat(self) -> int:
        """How many ticks a heartbeat period spans (1 until the tick is known)."""
        tick_s = self.clock.tick_sim_s
        return max(1, math.ceil(self.cfg.heartbeat_period_s / tick_s - 1e-9)) if tick_s else 1

    def _until_phase(self, t_s: float, phase: float) -> float:
        """Wall seconds from now to `phase` (0..1) of tick `t_s` (0 if unknown or past)."""
        clock = self.clock
        if not clock.ready:
            return 0.0
        due_s = clock.published_s(t_s) + phase * clock.tick_wall_s()
        return max(0.0, due_s - self._wall())

    def _flush_late(self, t_s: float) -> None:
        """Take in the tick's peer traffic late in the tick, while the team is idle, rather than
        on the next observation, when every robot is busy and the world waits for them."""
        if self._flush_pending is not None:
            self._flush_pending.cancel()
            self._flush_pending = None
        delay_s = self._until_phase(t_s, FLUSH_PHASE)
        if self._loop is not None and delay_s > 0.0:
            self._flush_pending = self._loop.call_later(delay_s, self._flush_now)

    def _flush_now(self) -> None:
        self._flush_pending = None
        if not self._done.is_set():
            self.bus.flush()

    def _beat(self, obs: Observation) -> None:
        self._beat_pending = None
        if self._done.is_set():
            return
        # Awake mid-tick anyway: take in the peer traffic so far now, while the team is idle,
        # rather than on the next observation, when every robot is busy and the world waits.
        self.bus.flush()
        self._beats += 1
        beat = State(self.cfg.robot, self._beats, obs.t_s, self.engine.mode, 0, obs.pose, obs.vel)
        self.bus.publish(state_key(self.cfg.team, self.cfg.robot), self._stamped(beat))

    def _send(self, result: StepResult) -> None:
        team, me = self.cfg.team, self.cfg.robot
        for msg in result.outbox:
            if type(msg) is State:
                self.bus.publish(state_key(team, me), self._stamped(msg))
            else:
                self.bus.publish(event_key(team, me), msg)
        mirror = self.cfg.mirror
        if mirror:  # before the command: a world that has the command has this state too
            values = self.engine.vars
            state = (self.engine.mode, tuple(values[name] for name in mirror))
            if state != self._mirrored:
                self._mirrored = state
                now_s = result.command.t_s
                self.reporter.state(now_s, state[0], dict(zip(mirror, state[1], strict=True)))
        self.bus.publish(cmd_key(team, me), result.command)
        self._cmd_wall_s = self._wall()
        if result.transitions:
            self.reporter.transitions(result.transitions)
        for e in result.events:
            self.reporter.event(e)

    def _stamped(self, state: State) -> State:
        if not self.cfg.probe:
            return state
        return replace(state, data={**state.data, PROBE_KEY: self._wall()})

    def _apply(self, changes: list[Change]) -> None:
        for change in changes:
            if change.lost:
                self._lose(change)
            else:
                log.warning("robot %d: peer %d is back", self.cfg.robot, change.peer)
                self.engine.peer_back(change.peer)
                data = {"peer": change.peer, "wall_s": self._wall()}
                self.reporter.send(REPORT_PEER_BACK, change.t_s, data)

    def _lose(self, change: Change) -> None:
        me, peer = self.cfg.robot, change.peer
        log.warning("robot %d: peer %d lost (%s) at t=%.2f s", me, peer, change.reason, change.t_s)
        data: dict[str, Scalar] = {"peer": peer, "reason": change.reason}
        self.engine.inject(Event(peer, next(self._seq), change.t_s, me, PEER_LOST, data=data))
        self.engine.forget_peer(peer, dead=change.reason == "token")
        self.reporter.send(REPORT_PEER_LOST, change.t_s, {**data, "wall_s": self._wall()})

    # -- the end -----------------------------------------------------------------------------

    def _on_result(self, key: str, msg: Any) -> None:
        if not self.inbound.result(msg, time.monotonic()):
            return
        if msg.name == RESEND:
            if self._result is None:  # the world asks again only after its result
                self.inbound.drops.add(SPOOFED)
            elif msg.dest == self.cfg.robot:
                self.reporter.resend(msg)
            return
        first = self._result is None
        self._result = msg
        self._send_final(msg.t_s)
        if first and self._loop is not None:
            log.info("robot %d: run ended (%s)", self.cfg.robot, msg.data.get("end_reason"))
            self._linger = self._loop.call_later(self.cfg.linger_wall_s, self.stop)

    def _revoke_result(self) -> None:
        """A result that an observation followed was not the world's: the run goes on."""
        log.warning("robot %d: a result came before the end; ignored", self.cfg.robot)
        self.inbound.revoked += 1
        self._result = None
        if self._linger is not None:
            self._linger.cancel()
            self._linger = None

    def _send_final(self, t_s: float) -> None:
        engine = self.engine
        sent_by_name = dict(sorted(engine.sent_by_name.items())[:60])
        self.reporter.send(REPORT_SENT_BY_NAME, t_s, sent_by_name)
        if self.cfg.probe:
            self.reporter.send(REPORT_LATENCY, t_s, self.latency.to_data())
            for name, hist in self.phases.histograms().items():
                self.reporter.send(REPORT_PHASE + name, t_s, hist.to_data())
        self.reporter.send(REPORT_FINAL, t_s, self._final_counters())

    def _net_totals(self) -> tuple[LinkCounters, LinkCounters]:
        """(task traffic, the shell's own heartbeats) through the lossy layer."""
        task, beats = LinkCounters(), LinkCounters()
        for (_src, _dst, kind), counters in self.netem.counters().items():
            if self._own_heartbeat and kind == State.TYPE:
                beats = beats + counters
            else:
                task = task + counters
        return task, beats

    def _final_counters(self) -> dict[str, Scalar]:
        engine = self.engine
        net, beats = self._net_totals()
        return {
            **self.counters,
            "sent": engine.counters["sent"],
            "unhandled": engine.counters["unhandled"],
            "self_transitions": engine.counters["self_transitions"],
            "retransmissions": engine.reliable.counters.retransmissions,
            "net_sent": net.sent,
            "net_delivered": net.delivered,
            "net_dropped": net.dropped,
            "net_duplicated": net.duplicated,
            "beats_sent": beats.sent,
            "beats_dropped": beats.dropped,
            "lost_peers": len(self.liveness.lost),
            **usage(self._cpu0_s, self._wall0_s),
            "step_ms_max": round(self.step_s_max * 1e3, 3),
            "step_ms_mean": round(self.step_s_total * 1e3 / max(1, self.counters["steps"]), 3),
            "mode": engine.mode,
            **self.inbound.counters(),
            **({"out_of_range": self.reach.dropped} if self.cfg.comm_range_m else {}),
            "decode_errors": _bus_stat(self.bus, "decode_errors"),
            "acl_denied": _bus_stat(self.bus, "acl_denied"),
            # peer messages the bus decoded in front of an observation (its step waited)
            "peer_ahead_of_obs": _bus_stat(self.bus, "ahead_of_wake"),
            "n_reports": self.reporter.sent + 1,  # this final report included
        }


def _bus_stat(bus: TeamBus, name: str) -> int:
    """One of the bus's counters (``wire.zenoh_bus.BusStats``; 0 for a bus without them)."""
    stats = getattr(bus, "stats", None)
    return int(getattr(stats, name, 0))


async def run_robot(
    settings: ZenohSettings,
    cfg: RobotConfig,
    engine: RoleEngine,
    netem: Netem,
    *,
    open_timeout_s: float = 15.0,
    on_step: StepHook | None = None,
) -> int:
    """Open the bus, run the robot until the run ends or a signal stops it; the exit code."""
    # A robot has no use for its own messages (``_on_peer`` drops them): Zenoh keeps them.
    async with process_bus(settings, open_timeout_s, loopback=False) as (bus, stop_on):
        robot = RobotProcess(cfg, engine, bus, netem, on_step=on_step)
        stop_on(robot.stop)
        return await robot.run()
