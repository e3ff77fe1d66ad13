"""Bench mode with a world: WorldSim and every engine in lockstep, on the world's sim time.

Order of a tick (ARGoS's: clock, act, physics, sense, control): the engines step on the
observations stamped t; their commands act from the world's next step; the world steps to its
next sensing tick and senses. A robot's command at tick t therefore acts on step t+1.

*Killing robots* (``kill={robot: t_s}``, for tests of the tasks' failure handling): at the
first tick at or after ``t_s`` the robot dies. Its engine is no longer stepped, so it sends
nothing more (what it sent before dying may still be in flight, as on a real network), and
its body gets one last command, stop and let go of what it holds, and leaves the collisions
(``WorldSim.retire_robot``): it stays where it stopped, still on the others' sensors, but
blocks nothing, as a delivered object does (a corpse in front of an object would otherwise
pin it). Every
survivor learns of it at once, as team mode's failure detector tells it: ``peer_lost`` is
injected into its engine and the peer's estimate forgotten. The binding's hooks see a fresh
engine in the dead robot's place (it holds nothing, so the task's trace shows its
commitments released when it died), and so do the task's figures in the summary; its message
counters include what the dead sent, ``killed`` lists the deaths, and the returned bench holds
the dead robots' engines as they died. Without ``kill`` a run is exactly as before.

*Pausing robots* (``pause={robot: (start_s, end_s)}``, SIGSTOP then SIGCONT): from the first
tick at or after ``start_s`` the robot's engine is not stepped, so it sends nothing (not even
retransmissions) and its state stands still; its body gets one command, stop and keep holding
what it holds, as team mode's world does for a robot that has gone silent. What its peers send
it waits in its receiver and reaches its engine, all at once, on the first tick at or after
``end_s``, when it resumes with its old state. Its peers notice as team mode's failure
detector would: once it has been paused for the heartbeat deadline that team mode gives the
run (`agent.liveness.heartbeat_deadline_s` of its state period, or the robot shell's heartbeat
period for a task that broadcasts no states, at the run's ``state_loss_p``), every running robot
gets ``peer_lost`` and forgets it; when it resumes they hear it again and take its broadcasts
afresh, as team mode's detector takes it back. A robot that resumes learns of the robots
lost meanwhile (killed, or paused past the deadline and not yet back) in the step it resumes
with, as team mode's detector tells a woken robot before its first step. The
binding's hooks see a paused robot's engine as it stands; ``paused`` in the summary lists
``[robot, start_s, end_s, detected]``. A robot may not be both killed and paused.

*The network* is ``opts.netem()`` (independent loss ``opts.loss_p`` on the message kinds in
``opts.loss_kinds``; by default the events and acks, not the state broadcasts) unless
``netem`` gives a whole `NetemConfig` (loss per message kind, bursts, delay, partitions, ...).
Without ``pause`` and ``netem`` a run is exactly as before.
"""

from __future__ import annotations

import gc
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

from agent.automaton.model import EdgeKind
from agent.engine import RoleEngine, StepResult, Transition
from agent.liveness import heartbeat_deadline_s, lease_s
from netem.faults import NetemConfig, loss_kinds_text
from netem.net import Netem
from netem.reach import UNLIMITED, Reach
from rolecast.seeds import child_seed
from rolecast.sim.lockstep import Bench
from rolecast.sim.trace import Overlap, exclusive_overlaps, fall_silent
from rolecast.tasks.base import Binding, RunOptions
from rolecast.tasks.registry import binding_for
from scenarios.load import load_scenario
from scenarios.schema import Scenario
from wire.body import EVENT_GRASP_BROKEN, NO_OBJECT, Command, Observation, forward_speed
from wire.messages import Event, Scalar
from world.sim import WorldSim
from world.snapshot import Snapshot

__all__ = ["RunOptions", "TickRecorder", "WorldRun", "run", "run_file", "setup"]

Velocities = dict[int, list[tuple[float, float, str]]]
PEER_LOST = "peer_lost"  # the event team mode's failure detector injects (agent.process)
SHELL_HEARTBEAT_PERIOD_S = 0.25  # agent.process.HEARTBEAT_PERIOD_S (not imported: the shell)


class TickRecorder(Protocol):
    """Fed once per tick with the world at the tick's time and what every engine did."""

    def on_tick(
        self,
        snapshot: Snapshot,
        results: Sequence[StepResult],
        bench: Bench,
        obs: Mapping[int, Observation],
    ) -> None: ...


@dataclass
class WorldRun:
    """A finished run: the bench (engines, trace), the world and the summary."""

    bench: Bench
    world: WorldSim
    summary: dict[str, Any]
    velocities: Velocities = field(default_factory=dict)


def run_file(path: Path, opts: RunOptions) -> WorldRun:
    """Load a scenario file and run it (ScenarioError on a bad file)."""
    return run(load_scenario(path), opts)


def run(
    scenario: Scenario,
    opts: RunOptions,
    *,
    record_velocity: bool = True,
    recorder: TickRecorder | None = None,
    kill: Mapping[int, float] | None = None,
    pause: Mapping[int, tuple[float, float]] | None = None,
    netem: NetemConfig | None = None,
) -> WorldRun:
    """Run a scenario in bench mode until its task ends or time runs out (recorder: per tick;
    kill: robot -> sim time at which it dies; pause: robot -> (start_s, end_s) it is stopped
    for; netem: the network's faults instead of opts.loss_p's; see the module docstring)."""
    world, binding, engines, bench = setup(scenario, opts, netem)
    sc = world.scenario
    limit_s = opts.duration_s_max or sc.duration_s_max
    obs = world.observe()
    drops = 0
    velocities: Velocities = {r: [] for r in engines}
    kills = _Kills(kill, binding.engines(sc, opts), engines) if kill else None
    deadline_s = _deadline_s(engines, opts)
    if kill or pause:  # a failure detector is at work: exclusive roles are held on leases
        period_s = next(iter(engines.values())).state_period_s or SHELL_HEARTBEAT_PERIOD_S
        for engine in engines.values():
            engine.lease_s = lease_s(deadline_s, period_s)
    pauses = _Pauses(pause, engines, kills, deadline_s) if pause else None
    hooked: Mapping[int, RoleEngine] = engines if kills is None else kills.hooked
    with setup_frozen():  # the setup's objects are not walked by the collector
        while not world.done and world.t_s < limit_s:
            last: dict[int, Command] = {} if kills is None else kills.due(world, bench)
            if pauses is not None:
                last.update(pauses.due(world.t_s, bench))
            results = bench.step(obs, now_s=world.t_s)
            if record_velocity:
                _record_velocity(velocities, obs, bench)
            if recorder is not None:
                recorder.on_tick(world.snapshot(), results, bench, obs)
            drops += _drops(obs)
            binding.on_tick(world, hooked, obs)
            commands = {r.command.sender: r.command for r in results}
            if pauses is not None:
                pauses.commanded(commands)
            obs = world.step_to_sense({**commands, **last} if last else commands)
            bench.reach.place(world.robot_ids, world.robot_xy())
    drops += _drops(obs)
    if pauses is not None:
        pauses.resume_all(bench, world.t_s)
    summary = _summary(bench, world, binding, opts, drops, kills)
    if pauses is not None:
        summary["paused"] = pauses.report()
    return WorldRun(bench, world, summary, velocities)


GC_YOUNG_THRESHOLD = 20_000  # new objects between the collector's young passes during a run


@contextmanager
def setup_frozen() -> Iterator[None]:
    """Within: the objects made so far (the world, the engines, the scenario) are left out of the
    garbage collector's full passes, which would otherwise walk them again and again while a
    run makes its trace (``gc.freeze``), and its young passes come every 20,000 new objects
    rather than every 700 (a large team's run makes few that live; at 200 robots the passes
    took about 0.1 s of a 3 s loop, then 0.01 s). On leaving, the objects go back to the
    collector and its thresholds are as they were."""
    thresholds = gc.get_threshold()
    gc.freeze()
    gc.set_threshold(GC_YOUNG_THRESHOLD, *thresholds[1:])
    try:
        yield
    finally:
        gc.set_threshold(*thresholds)
        gc.unfreeze()


def setup(
    scenario: Scenario, opts: RunOptions, netem: NetemConfig | None = None
) -> tuple[WorldSim, Binding, dict[int, RoleEngine], Bench]:
    """The world, the task's binding, the engines and the bench of a run, before its first
    tick (the robots' positions placed on the bench's radio reach)."""
    world = WorldSim(scenario, child_seed(opts.seed, "world"))
    sc = world.scenario
    binding = binding_for(sc)
    engines = binding.engines(sc, opts)
    binding.attach(world, engines)
    config = netem if netem is not None else opts.netem()
    bench = Bench(
        sc.team,
        engines,
        Netem(config, child_seed(opts.seed, "net")),
        sc.dt_s * sc.sense_every_steps,
        reach_of(sc),
    )
    bench.reach.place(world.robot_ids, world.robot_xy())
    return world, binding, engines, bench


def reach_of(sc: Scenario) -> Reach:
    """Each robot's radio range, from its type (``comm_range_m``; unset: unlimited)."""
    ranges = {r.id: sc.robot_type(r).comm_range_m for r in sc.robots}
    return Reach({r: UNLIMITED if v is None else v for r, v in ranges.items()})


def _summary(
    bench: Bench,
    world: WorldSim,
    binding: Binding,
    opts: RunOptions,
    drops: int,
    kills: _Kills | None,
) -> dict[str, Any]:
    """The run's summary; with kills, the binding's figures without the dead (see above)."""
    if kills is None:
        return summarize(bench, world, binding, opts, drops)
    survivors = bench.engines  # the binding's figures: the dead hold nothing
    bench.engines = dict(sorted(kills.hooked.items()))
    summary = summarize(bench, world, binding, opts, drops)
    bench.engines = dict(sorted({**survivors, **kills.dead}.items()))
    summary.update(bench.counters())  # with what the dead sent before dying
    summary["killed"] = [[r, round(t_s, 6)] for r, t_s in sorted(kills.when.items())]
    summary["two_leaders"] = len(_overlaps_of_the_living(bench, world, binding, kills))
    return summary


def _overlaps_of_the_living(
    bench: Bench, world: WorldSim, binding: Binding, kills: _Kills
) -> list[Overlap]:
    """Exclusive-role overlaps with each dead robot's last role ended when it died: a corpse
    holds nothing (its engine stopped in whatever mode it was)."""
    trace = bench.trace
    deaths = [
        Transition(t_s, r, kills.dead[r].mode, "Dead", EdgeKind.ALLOCATION, "killed")
        for r, t_s in sorted(kills.when.items())
    ]
    end_s = world.t_s
    return exclusive_overlaps(
        trace.initial, [*trace.transitions, *deaths], binding.exclusive, end_s
    )


def _deadline_s(engines: Mapping[int, RoleEngine], opts: RunOptions) -> float:
    """The heartbeat deadline team mode would give this run (rolecast.team.compose.robot)."""
    period_s = next(iter(engines.values())).state_period_s or SHELL_HEARTBEAT_PERIOD_S
    return heartbeat_deadline_s(period_s, opts.state_loss_p)


class _Kills:
    """The robots to kill and the dead (see the module docstring)."""

    def __init__(
        self,
        kill: Mapping[int, float],
        fresh: Mapping[int, RoleEngine],
        engines: Mapping[int, RoleEngine],
    ) -> None:
        unknown = sorted(set(kill) - set(engines))
        if unknown:
            raise ValueError(f"kill: robot {unknown[0]} is not in the team")
        self.pending = dict(sorted(kill.items(), key=lambda kv: (kv[1], kv[0])))
        self.fresh = fresh
        self.hooked: dict[int, RoleEngine] = dict(engines)  # what the binding's hooks see
        self.dead: dict[int, RoleEngine] = {}
        self.when: dict[int, float] = {}

    def due(self, world: WorldSim, bench: Bench) -> dict[int, Command]:
        """Kill the robots due by now; their bodies' last commands (stop, let go)."""
        now_s = world.t_s
        last: dict[int, Command] = {}
        for robot, t_s in list(self.pending.items()):
            if t_s > now_s:
                continue
            del self.pending[robot]
            self.dead[robot] = bench.engines.pop(robot)
            self.hooked[robot] = self.fresh[robot]
            self.when[robot] = now_s
            for survivor in bench.engines.values():
                data: dict[str, Scalar] = {"peer": robot, "reason": "killed"}
                survivor.inject(Event(robot, 1, now_s, survivor.robot, PEER_LOST, data=data))
                survivor.forget_peer(robot)
            last[robot] = Command(robot, 1, now_s, (0.0, 0.0, 0.0), NO_OBJECT)
            world.retire_robot(robot)
        return last


class _Pauses:
    """The robots to pause, the paused and what their peers know (see the module docstring)."""

    def __init__(
        self,
        pause: Mapping[int, tuple[float, float]],
        engines: Mapping[int, RoleEngine],
        kills: _Kills | None,
        deadline_s: float,
    ) -> None:
        for robot, (start_s, end_s) in sorted(pause.items()):
            if robot not in engines:
                raise ValueError(f"pause: robot {robot} is not in the team")
            if not 0.0 <= start_s < end_s:
                raise ValueError(f"pause: robot {robot}: need 0 <= start_s < end_s")
            if kills is not None and robot in kills.pending:
                raise ValueError(f"pause: robot {robot} is also killed")
        self.windows = dict(sorted(pause.items()))
        self.kills = kills
        self.deadline_s = deadline_s
        self.paused: dict[int, RoleEngine] = {}
        self.since: dict[int, float] = {}  # when each paused robot stopped
        self.detected: set[int] = set()  # paused past the deadline: lost to the team
        self.ever_detected: set[int] = set()
        self.known: dict[int, set[int]] = {}  # a paused robot: the losses it knew of
        self.grasp: dict[int, int] = {}  # each robot's latest grasp command

    def _dead(self) -> set[int]:
        return set(self.kills.dead) if self.kills is not None else set()

    def _lost_now(self) -> set[int]:
        return self._dead() | self.detected

    def due(self, now_s: float, bench: Bench) -> dict[int, Command]:
        """Pause, detect and resume what is due by now; the paused bodies' commands."""
        last: dict[int, Command] = {}
        for robot, (start_s, end_s) in self.windows.items():
            if robot in self.paused and now_s >= end_s:
                self._resume(robot, bench, now_s)
            elif robot in bench.engines and start_s <= now_s < end_s:
                self.paused[robot] = bench.engines.pop(robot)
                self.since[robot] = now_s
                self.known[robot] = self._lost_now()
                grasp = self.grasp.get(robot, NO_OBJECT)
                last[robot] = Command(robot, 1, now_s, (0.0, 0.0, 0.0), grasp)
            late = robot in self.paused and now_s - self.since[robot] >= self.deadline_s
            if late and robot not in self.detected:
                self.detected.add(robot)
                self.ever_detected.add(robot)
                for peer in bench.engines.values():
                    _lose(peer, [robot], now_s, "heartbeat", set())
        return last

    def _resume(self, robot: int, bench: Bench, now_s: float | None = None) -> None:
        engine = self.paused.pop(robot)
        bench.engines = dict(sorted({**bench.engines, robot: engine}.items()))
        self.detected.discard(robot)
        missed = sorted(self._lost_now() - self.known.pop(robot))
        if missed and now_s is not None:  # as team mode's detector tells it on waking
            _lose(engine, missed, now_s, "paused", self._dead())

    def commanded(self, commands: Mapping[int, Command]) -> None:
        """Note each robot's grasp, so that a paused body keeps holding what it held."""
        for robot, command in commands.items():
            self.grasp[robot] = command.grasp

    def resume_all(self, bench: Bench, end_s: float) -> None:
        """Put back the engines of robots still paused when the run ended (for the summary).

        One that holds an exclusive mode is recorded leaving it when its lease ended, as its
        next step would have stamped it: otherwise its last mode would last to the end of the
        trace, beside a successor the lease let in (`--replay 15:2820`: a leader paused to
        past the end)."""
        for robot, engine in list(self.paused.items()):
            until_s = engine.held_until()
            if until_s < end_s:
                fall_silent(bench.trace, robot, until_s)
            self._resume(robot, bench)

    def report(self) -> list[list[object]]:
        """[robot, start_s, end_s, detected] for each pause."""
        return [
            [r, round(a, 6), round(b, 6), r in self.ever_detected]
            for r, (a, b) in self.windows.items()
        ]


def _lose(
    engine: RoleEngine, lost: Sequence[int], now_s: float, reason: str, dead: set[int]
) -> None:
    """Tell an engine that peers are lost, as team mode's failure detector does (the dead
    ones' processes are gone; the others only went silent)."""
    for peer in lost:
        data: dict[str, Scalar] = {"peer": peer, "reason": reason}
        engine.inject(Event(peer, 1, now_s, engine.robot, PEER_LOST, data=data))
        engine.forget_peer(peer, dead=peer in dead)


def _record_velocity(out: Velocities, obs: dict[int, Observation], bench: Bench) -> None:
    engines = bench.engines
    for robot, o in obs.items():
        engine = engines.get(robot)
        if engine is not None:  # a killed robot's engine is no longer in the bench
            out[robot].append((o.t_s, forward_speed(o.pose, o.vel), engine.mode))


def _drops(obs: dict[int, Observation]) -> int:
    return sum(1 for o in obs.values() for e in o.events if e.startswith(EVENT_GRASP_BROKEN))


def summarize(
    bench: Bench, world: WorldSim, binding: Binding, opts: RunOptions, drops: int
) -> dict[str, Any]:
    """The JSON summary of a world run: the common figures, then the task's own."""
    trace = bench.trace
    end_s = world.t_s
    overlaps = exclusive_overlaps(trace.initial, trace.transitions, binding.exclusive, end_s)
    changes = trace.role_changes()
    return {
        "task": binding.name,
        "completed": world.end_reason == "completed",
        "end_reason": world.end_reason or "time limit",
        "sim_time_s": round(end_s, 6),
        "seed": opts.seed,
        "loss": opts.loss_p,
        "loss_kinds": loss_kinds_text(opts.loss_kinds),
        "leader_changes": max(0, sum(1 for c in changes if c[3] == "Lead") - 1),
        "reallocations": sum(1 for t in trace.transitions if t.kind is EdgeKind.REALLOCATION),
        "two_leaders": len(overlaps),
        "dropped": drops,
        "role_changes": changes,
        **bench.counters(),
        **binding.summary(world, bench.engines),
        "trace_hash": trace.digest(),
    }
