"""The world process: WorldSim paced at rtf × wall clock, talking to the robots over a bus.

Theory of operation
-------------------
*Start.* The world subscribes to commands and reports, declares its token
(``rc/<team>/alive/world``) and waits until every expected robot has declared its ready token,
beside its alive token (bounded by ``start_timeout_wall_s``). Sim time starts then, so no
robot misses tick 0.

*Receive checks* (``world.inbound``): commands and reports only from their robot's key, never
stamped after the world's sim time; report numbers and a final's claim bounded; each drop
counted by kind (``WorldOutcome.receive_drops``).

*Ticks.* As in bench mode (``rolecast.sim.world_run``): the observations of sensing tick k are
published, the ``on_tick`` hook runs (the task's bookkeeping and, if asked, a recording's
frame: the composition root supplies it), and the commands the robots send in answer act
from the next physics step. Physics steps are paced on absolute deadlines (``world.pacing``):
late steps are caught up back to back, never dropped, and counted. The first step after a
sensing tick also waits, at most ``window_wall_s`` past its deadline (or past the tick's
publication, when the world is catching up), for every robot that is up to answer that tick:
robots that keep up then see exactly bench mode's timing (the same trace, for the same seed),
while a slow or hung robot delays the world by at most the window per tick (and is counted)
until it is declared silent. A command that arrives later is applied at the next physics step
(latest per robot wins; the world holds it until replaced).

*Robots that fail.* A robot whose token goes away, or that has not answered for ``silence_s``
of sim time, is logged and its body stopped (zero velocity, grasp unchanged), as a real robot's
motor controller would on losing its computer; it stops being waited for. A silent robot that
answers again is logged and waited for again. A robot whose token went away (its process is
gone) also leaves the collisions (``WorldSim.retire_robot``: it lets go and blocks nothing).

*End.* When a monitor ends the run (the task's end conditions, the world's time limit), the
limit ``limit_s`` passes, every robot's token has gone, or ``stop()`` is called, the world
publishes a ``result`` event and re-sends it until every robot still up has sent its final
report, asking each robot again for any report that did not arrive, until nothing is missing
or ``result_timeout_wall_s`` passes. The observations of the tick that ended the run
are not published, as bench mode does not step on them. The caller builds the summary from the
reports (``on_report``), robots whose process has gone (``on_gone``) and the returned
``WorldOutcome``.

*Scene.* Every ``scene_period_s`` of sim time the world publishes what an overhead camera sees
on ``rc/<team>/world/scene``: an ``Observation`` for robot 0 listing every robot and every
object still in play (``delivered`` means in the goal), with the body events since the last
scene as ``"<robot>:<event>:<object>"``.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import logging
import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol

from wire.body import (
    EVENT_GRASP_BROKEN,
    NO_OBJECT,
    SEEN_MAX,
    Command,
    ObjectSeen,
    Observation,
    RobotSeen,
)
from wire.bus import Handler, Subscription, alive_key, cmd_key, obs_key, scene_key
from wire.latency import Histogram
from wire.messages import Event
from wire.team import (
    REPORT_FINAL,
    RESEND,
    RESULT,
    WORLD,
    WORLD_ID,
    ready_key,
    result_key,
    router_key,
    trace_key,
    usage,
)
from wire.zenoh_bus import ZenohSettings, process_bus
from world.inbound import WorldInbound
from world.pacing import Pacer, PaceStats
from world.sim import WorldSim

log = logging.getLogger(__name__)

TickHook = Callable[[WorldSim, Mapping[int, Observation]], None]
ReportHook = Callable[[str, Event], None]
GoneHook = Callable[[int], None]  # a robot whose process has gone
AliveHandler = Callable[[str, bool], None]
STOPPED = "stopped"
ALL_LOST = "all robots lost"
TIME_LIMIT = "time limit"
# A robot process the OS holds off the CPU for tens of milliseconds (a busy machine does) must
# not look silent: the world waits at least this long for a tick's commands.
WINDOW_MIN_WALL_S = 0.2
# The end waits result_timeout_wall_s for the finals and the missing reports, and a second more
# each time fewer are missing, up to this (a large team's resends take more than 3 s).
RESULT_WAIT_MAX_WALL_S = 30.0
RESEND_MAX = 60  # report numbers per resend request (an event carries at most 64 items)


class TeamBus(Protocol):
    """What the world needs of a bus (``wire.zenoh_bus.ZenohBus`` has it all)."""

    def publish(self, key: str, msg: Any) -> None: ...

    def subscribe(self, key_expr: str, handler: Handler, *, wake: bool = True) -> Subscription: ...

    def declare_alive(self, key: str) -> Subscription: ...

    def watch_alive(self, key_expr: str, on_change: AliveHandler) -> Subscription: ...


@dataclass(frozen=True, slots=True)
class WorldConfig:
    """The world process's settings; times in sim seconds unless they say wall."""

    team: str
    robots: tuple[int, ...]  # the robots that must be ready before sim time starts
    rtf: float = 1.0
    limit_s: float = float("inf")
    window_wall_s: float | None = None  # default: half a tick of wall time, >= 200 ms
    silence_s: float = 1.0
    scene_period_s: float = 1.0
    start_timeout_wall_s: float = 60.0
    result_timeout_wall_s: float = 3.0
    progress_wall_s: float = 5.0


@dataclass
class WorldOutcome:
    """How the run went, from the world's side."""

    end_reason: str = ""
    t_s: float = 0.0
    ticks: int = 0
    late_ticks: int = 0
    drops: int = 0
    pace: PaceStats = field(default_factory=PaceStats)
    wall_s: float = 0.0
    robots_lost: dict[int, str] = field(default_factory=dict)
    gone_at_s: dict[int, float] = field(default_factory=dict)  # sim time each token went
    answered_at_s: dict[int, float] = field(default_factory=dict)  # each robot's latest step
    commands_late: dict[int, int] = field(default_factory=dict)
    finals: set[int] = field(default_factory=set)
    bus: dict[str, int] = field(default_factory=dict)  # the world's ZenohBus counters
    usage: dict[str, Any] = field(default_factory=dict)  # the world's CPU and memory
    receive_drops: dict[str, int] = field(default_factory=dict)  # frames its checks dropped
    router_acl_denied: int | None = None  # a secured team's router's count, as it last said
    # Wall time from a tick's publication to each robot's command for it, and to the last one.
    tick_to_cmd: Histogram = field(default_factory=Histogram)
    tick_to_all: Histogram = field(default_factory=Histogram)


@dataclass
class _Body:
    """The world's view of one robot's computer."""

    answered_s: float = -1.0  # sim time of the tick its latest command answered
    up: bool = False  # token present
    gone: bool = False  # token seen, then gone
    silent: bool = False
    late: int = 0

    @property
    def waited_for(self) -> bool:
        return self.up and not self.gone and not self.silent


class WorldProcess:
    """The shell around one WorldSim; see the module docstring."""

    def __init__(
        self,
        cfg: WorldConfig,
        world: WorldSim,
        bus: TeamBus,
        *,
        on_tick: TickHook | None = None,
        on_report: ReportHook | None = None,
        on_gone: GoneHook | None = None,
        secured: bool = False,
    ) -> None:
        self.cfg, self.world, self.bus = cfg, world, bus
        self.secured = secured  # a secured team's: only its router may say what it dropped
        self._on_tick, self._on_report, self._on_gone = on_tick, on_report, on_gone
        self.outcome = WorldOutcome()
        self._bodies = {r: _Body() for r in cfg.robots}
        self.inbound = WorldInbound(cfg.robots)
        self.outcome.receive_drops = self.inbound.drops.counts
        self._ready: set[int] = set()
        self._pending: dict[int, Command] = {}
        self._tick_s = 0.0
        self._published_at = 0.0
        self._published_wall_s = 0.0  # the same, by the wall clock (robots stamp theirs so)
        self._answered = asyncio.Event()
        self._ready_event = asyncio.Event()
        self._stopping = False
        self._subs: list[Subscription] = []
        self._next_scene_s = 0.0
        self._events_seen = 0
        self._seq = 0
        self._reports: dict[int, set[int]] = {}  # report numbers seen, per robot
        self._n_reports: dict[int, int] = {}  # how many each robot sent (its final says)
        tick_wall_s = world.scenario.dt_s * world.sense_every_steps / cfg.rtf
        default_window_s = max(tick_wall_s / 2, WINDOW_MIN_WALL_S)
        self._window_s = cfg.window_wall_s if cfg.window_wall_s is not None else default_window_s

    def stop(self) -> None:
        """End the run at the next step (from a signal handler, say)."""
        self._stopping = True
        self._answered.set()
        self._ready_event.set()

    async def run(self) -> WorldOutcome:
        """Wait for the robots, run until the end, collect the final reports."""
        loop = asyncio.get_running_loop()
        self._subscribe()
        try:
            if not await self._wait_ready():
                return self.outcome
            start, cpu0_s, wall0_s = loop.time(), time.process_time(), time.monotonic()
            await self._ticks(Pacer(start, self.world.scenario.dt_s, self.cfg.rtf))
            self.outcome.usage = usage(cpu0_s, wall0_s)
            self.outcome.wall_s = loop.time() - start
            await self._finish()
        finally:
            for sub in reversed(self._subs):
                sub.close()
        return self.outcome

    # -- start -------------------------------------------------------------------------------

    def _subscribe(self) -> None:
        team = self.cfg.team
        self._subs += [
            self.bus.subscribe(cmd_key(team, "*"), self._on_cmd),
            self.bus.subscribe(trace_key(team, "*"), self._on_trace),
            self.bus.watch_alive(alive_key(team, "*"), self._on_alive),
            self.bus.watch_alive(ready_key(team, "*"), self._on_ready),
            self.bus.declare_alive(alive_key(team, WORLD)),
        ]
        if self.secured:
            self._subs.append(self.bus.subscribe(router_key(team), self._on_router))

    async def _wait_ready(self) -> bool:
        log.info("world: waiting for robots %s", list(self.cfg.robots))
        try:
            await asyncio.wait_for(self._ready_event.wait(), self.cfg.start_timeout_wall_s)
        except TimeoutError:
            missing = sorted(r for r, b in self._bodies.items() if not (b.up and r in self._ready))
            self.outcome.end_reason = f"robots {missing} never became ready"
            log.error(
                "world: robots %s were not ready within %.0f s (are they running, "
                "and do their --connect endpoints reach this world?)",
                missing,
                self.cfg.start_timeout_wall_s,
            )
            return False
        if self._stopping:
            self.outcome.end_reason = STOPPED
            return False
        log.info("world: all %d robots ready; sim time starts", len(self.cfg.robots))
        return True

    def _on_ready(self, key: str, alive: bool) -> None:
        robot = self.inbound.token(key)
        if robot is not None and alive:
            self._ready.add(robot)
            self._check_ready()

    def _check_ready(self) -> None:
        # A ready token counts only beside its robot's liveliness token: a robot declares
        # that first, so a ready token alone was not a robot's.
        ready = {r for r in self._ready if self._bodies[r].up}
        if ready >= set(self.cfg.robots):
            self._ready_event.set()

    # -- ticks -------------------------------------------------------------------------------

    async def _ticks(self, pacer: Pacer) -> None:
        world, out = self.world, self.outcome
        obs: Mapping[int, Observation] = world.observe()
        step = 0
        loop = asyncio.get_running_loop()
        next_progress = pacer.start_s + self.cfg.progress_wall_s
        while not self._over():
            self._publish_tick(obs, pacer, step)
            step, obs = await self._steps_to_sense(pacer, step)
            now = loop.time()
            if now >= next_progress:
                next_progress = now + self.cfg.progress_wall_s
                self._progress(pacer)
        out.drops += _drops(obs)
        out.t_s = world.t_s
        out.pace = pacer.stats
        out.end_reason = self._end_reason()

    def _over(self) -> bool:
        world = self.world
        if world.done or self._stopping or world.t_s >= self.cfg.limit_s - 1e-9:
            return True
        return all(b.gone for b in self._bodies.values())

    def _end_reason(self) -> str:
        if self.world.end_reason is not None:
            return self.world.end_reason
        if self._stopping:
            return STOPPED
        if self.world.t_s >= self.cfg.limit_s - 1e-9:
            return TIME_LIMIT
        return ALL_LOST

    def _publish_tick(self, obs: Mapping[int, Observation], pacer: Pacer, step: int) -> None:
        out, team = self.outcome, self.cfg.team
        self._tick_s = self.world.t_s
        self._answered.clear()
        for robot, o in obs.items():
            self.bus.publish(obs_key(team, robot), o)
        self._published_at = asyncio.get_running_loop().time()
        self._published_wall_s = time.time()
        if step and asyncio.get_running_loop().time() - pacer.deadline(step) > pacer.tolerance_s:
            out.late_ticks += 1
        out.ticks += 1
        out.drops += _drops(obs)
        if self._on_tick is not None:
            self._on_tick(self.world, obs)
        if self.world.t_s >= self._next_scene_s:
            self._next_scene_s = self.world.t_s + self.cfg.scene_period_s
            self._publish_scene()
        self._check_silence()

    async def _steps_to_sense(
        self, pacer: Pacer, step: int
    ) -> tuple[int, Mapping[int, Observation]]:
        first = True
        while not self._stopping:
            step += 1
            await self._pace(pacer, step, wait_for_commands=first)
            first = False
            commands, self._pending = self._pending, {}
            obs = self.world.step(commands)
            if obs:
                return step, obs
        return step, {}

    async def _pace(self, pacer: Pacer, step: int, *, wait_for_commands: bool) -> None:
        loop = asyncio.get_running_loop()
        wait_s = pacer.wait_s(step, loop.time())
        # Sleep even when overdue: catching up must still let the bus deliver.
        await asyncio.sleep(wait_s)
        if wait_for_commands and not self._all_answered():
            # From the later of the deadline and the publication: a world catching up must
            # not outrun robots that keep up, or they would look silent in sim time.
            since = max(pacer.deadline(step), self._published_at)
            timeout_s = since + self._window_s - loop.time()
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self._answered.wait(), max(0.0, timeout_s))
            self._count_late()
        pacer.started(step, loop.time())

    def _all_answered(self) -> bool:
        tick_s = self._tick_s
        return all(b.answered_s >= tick_s for b in self._bodies.values() if b.waited_for)

    def _count_late(self) -> None:
        for robot, body in self._bodies.items():
            if body.waited_for and body.answered_s < self._tick_s:
                body.late += 1
                self.outcome.commands_late[robot] = body.late
                if body.late in (1, 10, 100, 1000):
                    log.warning(
                        "world: robot %d missed the command window %d time(s)", robot, body.late
                    )

    def _progress(self, pacer: Pacer) -> None:
        up = sum(1 for b in self._bodies.values() if b.waited_for)
        log.info(
            "world: t=%.1f s, %d/%d robots answering, %d late steps of %d",
            self.world.t_s,
            up,
            len(self._bodies),
            pacer.stats.late,
            pacer.stats.steps,
        )

    # -- commands and robots -----------------------------------------------------------------

    def _on_cmd(self, key: str, msg: Any) -> None:
        body = self._bodies.get(getattr(msg, "sender", -1))
        latest_s = -1.0 if body is None else body.answered_s
        if not self.inbound.command(key, msg, self.world.t_s, latest_s) or body is None:
            return
        this_tick = msg.t_s == self._tick_s
        since_s = (getattr(self.bus, "arrival_wall_s", 0.0) or time.time()) - self._published_wall_s
        if this_tick:
            self.outcome.tick_to_cmd.add(since_s)
        body.answered_s = msg.t_s
        self.outcome.answered_at_s[msg.sender] = msg.t_s
        self._pending[msg.sender] = msg
        if body.silent:
            body.silent = False
            log.warning("world: robot %d answers again", msg.sender)
        if self._all_answered() and not self._answered.is_set():
            self._answered.set()
            if this_tick:
                self.outcome.tick_to_all.add(since_s)

    def _on_alive(self, key: str, alive: bool) -> None:
        robot = self.inbound.token(key)
        body = None if robot is None else self._bodies.get(robot)
        if robot is None or body is None:
            return
        if alive:
            body.up = True
            self._check_ready()
        elif body.up and not body.gone:
            body.gone = True
            self.outcome.robots_lost[robot] = "token"
            self.outcome.gone_at_s[robot] = self.world.t_s
            log.warning("world: robot %d has gone (its token went away)", robot)
            self._stop_body(robot)
            self.world.retire_robot(robot)  # a body left in front of an object would pin it
            if self._on_gone is not None:
                self._on_gone(robot)
            if self._all_answered():
                self._answered.set()

    def _check_silence(self) -> None:
        for robot, body in self._bodies.items():
            quiet_s = self._tick_s - max(body.answered_s, 0.0)
            if body.waited_for and quiet_s > self.cfg.silence_s:
                body.silent = True
                self.outcome.robots_lost.setdefault(robot, "silent")
                log.warning("world: robot %d silent for %.1f s; body stopped", robot, quiet_s)
                self._stop_body(robot)

    def _stop_body(self, robot: int) -> None:
        grasp = self.world.grasps().get(robot, NO_OBJECT)
        self._seq += 1
        self._pending[robot] = Command(robot, self._seq, self.world.t_s, (0.0, 0.0, 0.0), grasp)

    # -- reports and the end -----------------------------------------------------------------

    def _on_router(self, key: str, got: Any) -> None:
        n = self.inbound.router_drops(got)
        if n is not None:
            self.outcome.router_acl_denied = max(n, self.outcome.router_acl_denied or 0)

    def _on_trace(self, key: str, got: Any) -> None:
        msg = self.inbound.report(key, got, self.world.t_s)
        if msg is None:
            return
        robot = msg.sender
        self._reports.setdefault(robot, set()).add(msg.seq)
        if msg.name == REPORT_FINAL:
            self.outcome.finals.add(robot)
            n = msg.data.get("n_reports")
            self._n_reports[robot] = n if type(n) is int else msg.seq
        if self._on_report is not None:
            self._on_report(key, msg)

    def _gaps(self, robot: int) -> list[int]:
        seen = self._reports.get(robot, set())
        return [s for s in range(1, self._n_reports.get(robot, 0) + 1) if s not in seen]

    def _ask_for_gaps(self) -> bool:
        """Ask each robot for its reports that did not arrive; True if none are missing."""
        complete = True
        for robot in sorted(self.outcome.finals):
            gaps = self._gaps(robot)[:RESEND_MAX]
            if gaps:
                complete = False
                self._seq += 1
                data = {f"s{i}": seq for i, seq in enumerate(gaps)}
                ask = Event(WORLD_ID, self._seq, self.outcome.t_s, robot, RESEND, data=data)
                self.bus.publish(result_key(self.cfg.team), ask)
        return complete

    async def _finish(self) -> None:
        out = self.outcome
        # Only finals that answer this result count: one sent earlier answered a result that
        # was not the world's (robots take such a result back and send a final again).
        out.finals.clear()
        log.info("world: run ended (%s) at t=%.1f s", out.end_reason, out.t_s)
        result = Event(
            WORLD_ID, 1, out.t_s, -1, RESULT, data={"end_reason": out.end_reason, "t_s": out.t_s}
        )
        loop = asyncio.get_running_loop()
        until = loop.time() + self.cfg.result_timeout_wall_s
        cap = loop.time() + RESULT_WAIT_MAX_WALL_S
        left = math.inf
        while loop.time() < until:
            owing = {r for r, b in self._bodies.items() if b.waited_for} - out.finals
            if owing:
                self.bus.publish(result_key(self.cfg.team), result)
            if self._ask_for_gaps() and not owing:
                return
            still = sum(len(self._gaps(r)) for r in out.finals) + len(owing)
            if still < left:  # the resends are coming in: give them the time they need
                left, until = still, min(cap, max(until, loop.time() + 1.0))
            await asyncio.sleep(0.1)
        missing = sorted(set(self._bodies) - out.finals)
        gaps = {r: len(self._gaps(r)) for r in out.finals if self._gaps(r)}
        log.warning("world: no final report from robots %s; reports missing: %s", missing, gaps)

    def _publish_scene(self) -> None:
        snap = self.world.snapshot()
        robots = tuple(RobotSeen(r.id, r.pose) for r in snap.robots[:SEEN_MAX])
        objects = tuple(
            ObjectSeen(o.id, o.pose[0], o.pose[1], o.k, o.v, o.in_goal)
            for o in snap.objects[:SEEN_MAX]
            if not o.retired
        )
        log_ = self.world.event_log
        news = log_[self._events_seen :][-SEEN_MAX:]
        self._events_seen = len(log_)
        events = tuple(f"{e.robot}:{e.name}:{e.object}" for e in news)
        self._seq += 1
        still = (0.0, 0.0, 0.0)
        scene = Observation(
            WORLD_ID,
            self._seq,
            snap.t_s,
            0,
            still,
            still,
            objects=objects,
            robots=robots,
            goal=snap.goal,
            events=events,
        )
        self.bus.publish(scene_key(self.cfg.team), scene)


def _drops(obs: Mapping[int, Observation]) -> int:
    return sum(1 for o in obs.values() for e in o.events if e.startswith(EVENT_GRASP_BROKEN))


async def run_world(
    settings: ZenohSettings,
    cfg: WorldConfig,
    world: WorldSim,
    *,
    on_tick: TickHook | None = None,
    on_report: ReportHook | None = None,
    on_gone: GoneHook | None = None,
    open_timeout_s: float = 15.0,
) -> WorldOutcome:
    """Open the bus, run the world until the run ends or a signal stops it."""
    async with process_bus(settings, open_timeout_s) as (bus, stop_on):
        proc = WorldProcess(
            cfg,
            world,
            bus,
            on_tick=on_tick,
            on_report=on_report,
            on_gone=on_gone,
            secured=settings.credentials is not None,
        )
        stop_on(proc.stop)
        outcome = await proc.run()
        outcome.bus = dataclasses.asdict(bus.stats)
        return outcome
