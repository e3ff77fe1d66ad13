"""A robot's engine as plain data: what it takes to build its RoleEngine without the scenario.

A task binding resolves the scenario into one ``EngineSpec`` per robot (the module that
builds the task's automaton, the robot's team, its task parameters, initial mode and
variables, seed).
``build()`` turns a spec into the engine. Automata hold closures and cannot be pickled, but a
spec can: a robot process receives its spec and never imports the scenario loader, the world
or the command line (``agent.main``).
"""

from __future__ import annotations

import importlib
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from agent.automaton.model import Automaton, Value
from agent.engine import RoleEngine


@dataclass(frozen=True)
class EngineSpec:
    """One robot's engine, unbuilt."""

    task: str  # the task's module, e.g. "agent.tasks.manipulation": its build() is the automaton
    robot: int
    team: tuple[int, ...]
    params: Mapping[str, Any]
    initial: str
    initial_vars: Mapping[str, Value] = field(default_factory=dict)
    seed: int = 0
    state_period_s: float | None = 0.1

    def build(self) -> RoleEngine:
        """The engine this spec describes."""
        return RoleEngine(
            automaton_of(self.task),
            self.robot,
            self.team,
            self.params,
            initial=self.initial,
            initial_vars=self.initial_vars,
            seed=self.seed,
            state_period_s=self.state_period_s,
        )


def automaton_of(module: str) -> Automaton:
    """The automaton a task module builds (ImportError if there is no such module)."""
    built = importlib.import_module(module).build()
    if not isinstance(built, Automaton):
        raise TypeError(f"{module}.build() returned {type(built).__name__}, not an Automaton")
    return built


def build_all(specs: Mapping[int, EngineSpec]) -> dict[int, RoleEngine]:
    """Every spec's engine, by robot."""
    return {r: spec.build() for r, spec in specs.items()}
