"""Task bindings: what the composition root needs to run a task kind on a scenario.

A binding builds every robot's engine from the (resolved) scenario, adds the task's end
conditions to the world (ARGoS "loop functions"), reacts to each tick if it must (e.g. retire
delivered objects), and adds its own figures to the run's summary. Bench mode and team mode
use the same bindings, so a task is written once.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol

from agent.automaton.model import Value
from agent.engine import RoleEngine
from agent.spec import EngineSpec, build_all
from rolecast.seeds import child_seed
from scenarios.schema import Scenario
from wire.body import Observation
from world.sim import WorldSim


@dataclass(frozen=True)
class RunOptions:
    """What a command line may change about a run."""

    seed: int = 1
    loss_p: float = 0.0
    comm: str | None = None
    tau: float | None = None
    duration_s_max: float | None = None
    params: dict[str, Any] = field(default_factory=dict)


class Binding(Protocol):
    """One task kind's composition.

    ``mirrored`` names the engine variables the binding's hooks read (``on_tick``,
    ``summary``) besides the mode. In team mode the world's engines are replicas that never
    step: each robot reports its mode and these variables whenever they change, and the world
    sets them on its replica (``wire.team.REPORT_STATE``, ``RoleEngine.mirror``). Name only
    discrete variables: a continuous one would be reported after every step.
    """

    name: str
    exclusive: tuple[str, ...]
    mirrored: tuple[str, ...]

    def specs(self, sc: Scenario, opts: RunOptions) -> dict[int, EngineSpec]: ...

    def engines(self, sc: Scenario, opts: RunOptions) -> dict[int, RoleEngine]: ...

    def attach(self, world: WorldSim, engines: Mapping[int, RoleEngine]) -> None: ...

    def on_tick(
        self, world: WorldSim, engines: Mapping[int, RoleEngine], obs: Mapping[int, Observation]
    ) -> None: ...

    def summary(self, world: WorldSim, engines: Mapping[int, RoleEngine]) -> dict[str, Any]: ...


def make_spec(
    task: str,
    robot: int,
    team: list[int],
    params: dict[str, Any],
    seed: int,
    initial: Callable[..., tuple[str, Mapping[str, Value]]],
    state_period_s: float | None = 0.1,
) -> EngineSpec:
    """One robot's engine spec, seeded from the run's root seed."""
    mode, init_vars = initial(robot, team, params)
    return EngineSpec(
        task,
        robot,
        tuple(team),
        params,
        mode,
        init_vars,
        child_seed(seed, "robot", robot),
        state_period_s,
    )


class ManipulationBinding:
    """Paper §5: a team carries one box to the goal."""

    name = "manipulation"
    exclusive: tuple[str, ...] = ("Lead",)
    mirrored: tuple[str, ...] = ()  # its hooks read params and counters only

    def specs(self, sc: Scenario, opts: RunOptions) -> dict[int, EngineSpec]:
        """Every robot's manipulation engine, as data."""
        from agent.tasks import manipulation
        from rolecast import manip_setup

        params = manip_setup.engine_params(sc, {"comm": opts.comm, **opts.params})
        team = params["team"]
        initial = manipulation.initial_mode
        return {r: make_spec(manipulation.NAME, r, team, params, opts.seed, initial) for r in team}

    def engines(self, sc: Scenario, opts: RunOptions) -> dict[int, RoleEngine]:
        """Every robot's manipulation engine."""
        return build_all(self.specs(sc, opts))

    def attach(self, world: WorldSim, engines: Mapping[int, RoleEngine]) -> None:
        """End the run once the box's centre is in the goal."""
        box = int(next(iter(engines.values())).params["box"])
        world.add_monitor(lambda view: "completed" if box in view.objects_in_goal() else None)

    def on_tick(
        self, world: WorldSim, engines: Mapping[int, RoleEngine], obs: Mapping[int, Observation]
    ) -> None:
        """Nothing to do between ticks."""

    def summary(self, world: WorldSim, engines: Mapping[int, RoleEngine]) -> dict[str, Any]:
        """Which communication mode ran, and how many role-exchange messages it sent."""
        from agent.tasks import manipulation

        sent: dict[str, int] = {}
        for engine in engines.values():
            for name, count in engine.sent_by_name.items():
                sent[name] = sent.get(name, 0) + count
        return {
            "comm": next(iter(engines.values())).params.get("comm"),
            "exchange_messages": sum(sent.get(n, 0) for n in manipulation.EXCHANGE_MESSAGES),
            "messages_by_name": dict(sorted(sent.items())),
        }


def _bindings() -> dict[str, Binding]:
    from rolecast.search_binding import SearchBinding

    return {"manipulation": ManipulationBinding(), "search": SearchBinding()}


BINDINGS: dict[str, Binding] = _bindings()


def binding_for(sc: Scenario) -> Binding:
    """The binding of the scenario's task kind; ValueError naming the known ones."""
    kind = sc.task.kind if sc.task is not None else ""
    if kind not in BINDINGS:
        known = ", ".join(sorted(BINDINGS))
        raise ValueError(f"task.kind: unknown task {kind!r}; known: {known}")
    return BINDINGS[kind]


def forward_speed(o: Observation) -> float:
    """A robot's velocity along its heading (the paper's linear velocity)."""
    return o.vel[0] * math.cos(o.pose[2]) + o.vel[1] * math.sin(o.pose[2])
