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
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

from agent.automaton.model import EdgeKind
from agent.engine import RoleEngine, StepResult
from netem.faults import LinkFaults, NetemConfig
from netem.net import Netem
from rolecast.seeds import child_seed
from rolecast.sim.lockstep import Bench
from rolecast.sim.trace import exclusive_overlaps
from rolecast.tasks.base import Binding, RunOptions
from rolecast.tasks.registry import binding_for
from scenarios.load import load_scenario
from scenarios.schema import Scenario
from wire.body import EVENT_GRASP_BROKEN, NO_OBJECT, Command, Observation, forward_speed
from wire.messages import Event, Scalar
from world.sim import WorldSim
from world.snapshot import Snapshot

__all__ = ["RunOptions", "TickRecorder", "WorldRun", "run", "run_file"]

Velocities = dict[int, list[tuple[float, float, str]]]
PEER_LOST = "peer_lost"  # the event team mode's failure detector injects (agent.process)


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
) -> WorldRun:
    """Run a scenario in bench mode until its task ends or time runs out (recorder: per tick;
    kill: robot -> sim time at which it dies, see the module docstring)."""
    world = WorldSim(scenario, child_seed(opts.seed, "world"))
    sc = world.scenario
    binding = binding_for(sc)
    engines = binding.engines(sc, opts)
    binding.attach(world, engines)
    netem = Netem(NetemConfig(LinkFaults(loss_p=opts.loss_p)), child_seed(opts.seed, "net"))
    bench = Bench(sc.team, engines, netem, sc.dt_s * sc.sense_every_steps)
    limit_s = opts.duration_s_max or sc.duration_s_max
    obs = world.observe()
    drops = 0
    velocities: Velocities = {r: [] for r in engines}
    kills = _Kills(kill, binding.engines(sc, opts), engines) if kill else None
    hooked: Mapping[int, RoleEngine] = engines if kills is None else kills.hooked
    while not world.done and world.t_s < limit_s:
        last: dict[int, Command] = {} if kills is None else kills.due(world, bench)
        results = bench.step(obs, now_s=world.t_s)
        if record_velocity:
            _record_velocity(velocities, obs, bench)
        if recorder is not None:
            recorder.on_tick(world.snapshot(), results, bench, obs)
        drops += _drops(obs)
        binding.on_tick(world, hooked, obs)
        commands = {r.command.sender: r.command for r in results}
        obs = world.step_to_sense({**commands, **last} if last else commands)
    drops += _drops(obs)
    if kills is None:
        return WorldRun(bench, world, summarize(bench, world, binding, opts, drops), velocities)
    survivors = bench.engines  # the binding's figures: the dead hold nothing
    bench.engines = dict(sorted(kills.hooked.items()))
    summary = summarize(bench, world, binding, opts, drops)
    bench.engines = dict(sorted({**survivors, **kills.dead}.items()))
    summary.update(bench.counters())  # with what the dead sent before dying
    summary["killed"] = [[r, round(t_s, 6)] for r, t_s in sorted(kills.when.items())]
    return WorldRun(bench, world, summary, velocities)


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
        "leader_changes": max(0, sum(1 for c in changes if c[3] == "Lead") - 1),
        "reallocations": sum(1 for t in trace.transitions if t.kind is EdgeKind.REALLOCATION),
        "two_leaders": len(overlaps),
        "dropped": drops,
        "role_changes": changes,
        **bench.counters(),
        **binding.summary(world, bench.engines),
        "trace_hash": trace.digest(),
    }
