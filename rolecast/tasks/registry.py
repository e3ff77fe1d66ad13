"""The registered tasks: one line each. A scenario's ``task.kind`` names one of them."""

from __future__ import annotations

from types import ModuleType

from agent.tasks import relay
from rolecast.tasks.base import Binding
from rolecast.tasks.manipulation import ManipulationBinding
from rolecast.tasks.search import SearchBinding
from scenarios.schema import Scenario

TASKS: dict[str, Binding] = {
    b.name: b
    for b in (
        ManipulationBinding(),
        SearchBinding(),
    )
}
EXAMPLES: tuple[ModuleType, ...] = (relay,)  # automata without a world (`rolecast run relay`)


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
