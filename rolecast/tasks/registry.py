"""The registered tasks, one line each: a module of `rolecast.tasks` whose ``BINDING`` is the
task's `Binding`. A scenario's ``task.kind`` names one of them."""

from __future__ import annotations

import importlib
from types import ModuleType

from agent.tasks import relay
from rolecast.tasks.base import Binding
from scenarios.schema import Scenario

MODULES = (
    "rolecast.tasks.manipulation",
    "rolecast.tasks.search",
    "rolecast.tasks.patrol",
)
EXAMPLES: tuple[ModuleType, ...] = (relay,)  # automata without a world (`rolecast run relay`)


def _load(modules: tuple[str, ...]) -> dict[str, Binding]:
    found: dict[str, Binding] = {}
    for name in modules:
        binding = importlib.import_module(name).BINDING
        if not isinstance(binding, Binding):
            raise TypeError(f"{name}.BINDING is a {type(binding).__name__}, not a Binding")
        found[binding.name] = binding
    return found


TASKS: dict[str, Binding] = _load(MODULES)


def binding_for(sc: Scenario) -> Binding:
    """The binding of the scenario's task kind; ValueError naming the known ones."""
    kind = sc.task.kind if sc.task is not None else ""
    if kind not in TASKS:
        known = ", ".join(sorted(TASKS))
        raise ValueError(f"task.kind: unknown task {kind!r}; known: {known}")
    return TASKS[kind]


def automata() -> dict[str, ModuleType]:
    """Every registered automaton's module by name: the tasks' and the examples'."""
    found = {b.name: b.automaton for b in TASKS.values()}
    found.update({m.NAME: m for m in EXAMPLES})
    return dict(sorted(found.items()))
