"""What every task binding is: the composition root's side of a task.

A task is two things: an agent-side package (``agent.tasks.<name>``: the role automaton, its
flows and guards, nothing of the world) and a *binding* here, a subclass of `Binding`, which
turns a resolved scenario into every robot's engine (as `EngineSpec` data, so a robot process
can build its own), adds the task's end conditions to the world (ARGoS "loop functions"),
reacts to each tick if it must (e.g. retire delivered objects), adds its own figures to the
run's summary and tells a recording what to draw beyond the roles (a leader's plan, a robot's
utility). Bench mode and team mode use the same bindings, so a task is written once. A task is
registered once, in `rolecast.tasks.registry`.
"""

from __future__ import annotations

import random
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from types import ModuleType
from typing import Any

from agent.automaton.model import Value, View
from agent.engine import RoleEngine
from agent.spec import EngineSpec, build_all
from netem.faults import DEFAULT_LOSS_KINDS, NetemConfig
from rolecast.seeds import child_seed
from scenarios.schema import Scenario
from wire.body import Observation
from wire.messages import State
from world.sim import WorldSim

Point = tuple[float, float]
Initial = Callable[..., tuple[str, Mapping[str, Value]]]


@dataclass(frozen=True)
class RunOptions:
    """What a command line may change about a run.

    ``loss_p`` applies to the message kinds in ``loss_kinds`` (``wire.messages`` TYPEs); by
    default the paper's: the exchange events and their acks, not the state broadcasts.
    """

    seed: int = 1
    loss_p: float = 0.0
    comm: str | None = None
    tau: float | None = None
    duration_s_max: float | None = None
    params: dict[str, Any] = field(default_factory=dict)
    loss_kinds: tuple[str, ...] = DEFAULT_LOSS_KINDS

    @property
    def state_loss_p(self) -> float:
        """The state broadcasts' loss: heartbeat deadlines and leases are sized by it."""
        return self.loss_p if State.TYPE in self.loss_kinds else 0.0

    def netem(self) -> NetemConfig:
        """The network of a run with these options: loss_p on the kinds in loss_kinds."""
        return NetemConfig.lossy_kinds(self.loss_p, self.loss_kinds)


class Binding:
    """One task kind's composition; subclasses set ``automaton`` and override what they need.

    ``automaton`` is the task's agent-side module: it has ``NAME`` (the scenario's
    ``task.kind``) and ``build()`` (the automaton). ``exclusive`` names the modes at most one
    robot may hold at a time (checked on every run's trace). ``mirrored`` names the engine
    variables the binding's hooks read (``on_tick``, ``summary``) besides the mode. In team
    mode the world's engines are replicas that never step: each robot reports its mode and
    these variables whenever they change, and the world sets them on its replica
    (``wire.team.REPORT_STATE``, ``RoleEngine.mirror``). Name only discrete variables: a
    continuous one would be reported after every step.
    """

    automaton: ModuleType
    exclusive: tuple[str, ...] = ()
    mirrored: tuple[str, ...] = ()

    @property
    def name(self) -> str:
        """The task's name: the scenario's ``task.kind``."""
        return str(self.automaton.NAME)

    def specs(self, sc: Scenario, opts: RunOptions) -> dict[int, EngineSpec]:
        """Every robot's engine, as data."""
        raise NotImplementedError

    def engines(self, sc: Scenario, opts: RunOptions) -> dict[int, RoleEngine]:
        """Every robot's engine."""
        return build_all(self.specs(sc, opts))

    def attach(self, world: WorldSim, engines: Mapping[int, RoleEngine]) -> None:
        """Add the task's end conditions to the world (``world.add_monitor``)."""

    def on_tick(
        self, world: WorldSim, engines: Mapping[int, RoleEngine], obs: Mapping[int, Observation]
    ) -> None:
        """React to a sensing tick (after the engines stepped); nothing by default."""

    def summary(self, world: WorldSim, engines: Mapping[int, RoleEngine]) -> dict[str, Any]:
        """The task's own figures for the run's summary; none by default."""
        return {}

    def utility(self, engine: RoleEngine, obs: Observation | None) -> float | None:
        """The robot's utility μ for recordings, if the task has one."""
        return None

    def planned_path(self, engine: RoleEngine, obs: Observation | None) -> list[Point] | None:
        """A path to draw for the robot in recordings (e.g. a leader's plan), if any."""
        return None

    @staticmethod
    def messages_sent(engines: Mapping[int, RoleEngine]) -> dict[str, int]:
        """How many events of each name the team sent, sorted by name."""
        sent: dict[str, int] = {}
        for engine in engines.values():
            for name, count in engine.sent_by_name.items():
                sent[name] = sent.get(name, 0) + count
        return dict(sorted(sent.items()))

    @staticmethod
    def view_of(engine: RoleEngine, obs: Observation) -> View:
        """A throwaway view of the engine's inputs, for the task's own read-only functions."""
        view = View(engine.robot, engine.params, random.Random(0))
        view.obs, view.vars = obs, engine.vars
        return view

    def spec(
        self,
        robot: int,
        team: list[int],
        params: dict[str, Any],
        seed: int,
        initial: Initial,
        state_period_s: float | None = 0.1,
    ) -> EngineSpec:
        """One robot's engine spec, seeded from the run's root seed."""
        mode, init_vars = initial(robot, team, params)
        return EngineSpec(
            self.automaton.__name__,
            robot,
            tuple(team),
            params,
            mode,
            init_vars,
            child_seed(seed, "robot", robot),
            state_period_s,
        )
