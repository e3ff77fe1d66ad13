"""Static checks run once when an automaton is declared; each error names the mode or edge."""

from __future__ import annotations

from typing import TYPE_CHECKING

from agent.automaton.kinds import AutomatonError, EdgeKind

if TYPE_CHECKING:
    from agent.automaton.model import Automaton


def validate(a: Automaton) -> None:
    """Raise AutomatonError on the first inconsistency found."""
    _check_hierarchy(a)
    _check_edges(a)
    _check_priorities(a)
    _check_variables(a)
    _check_reachable(a)
    _check_exits(a)


def _check_hierarchy(a: Automaton) -> None:
    if a.initial not in a.modes:
        raise AutomatonError(f"automaton {a.name!r}: initial mode {a.initial!r} is not declared")
    for mode in a.modes.values():
        if mode.parent is not None and mode.parent not in a.modes:
            raise AutomatonError(f"mode {mode.name!r}: unknown parent mode {mode.parent!r}")
        _check_no_cycle(a, mode.name)
        kids = a.children.get(mode.name, ())
        if kids and mode.initial not in kids:
            raise AutomatonError(
                f"mode {mode.name!r}: composite mode needs an initial sub-mode among {list(kids)}"
            )
        if not kids and mode.initial is not None:
            raise AutomatonError(f"mode {mode.name!r}: has an initial sub-mode but no sub-modes")
        if mode.terminal and kids:
            raise AutomatonError(f"mode {mode.name!r}: a composite mode cannot be terminal")


def _check_no_cycle(a: Automaton, name: str) -> None:
    seen = {name}
    parent = a.modes[name].parent
    while parent is not None and parent in a.modes:
        if parent in seen:
            raise AutomatonError(f"mode {name!r}: its parents form a cycle")
        seen.add(parent)
        parent = a.modes[parent].parent


def _check_edges(a: Automaton) -> None:
    for edge in a.edges:
        for end in (edge.source, edge.target):
            if end not in a.modes:
                raise AutomatonError(f"edge {edge.label!r}: unknown mode {end!r}")
        if edge.kind is EdgeKind.SELF and edge.source != edge.target:
            raise AutomatonError(f"edge {edge.label!r}: a self-transition must keep its mode")
        if edge.kind is not EdgeKind.SELF and edge.source == edge.target:
            raise AutomatonError(
                f"edge {edge.label!r}: source equals target; declare it kind=EdgeKind.SELF"
            )
        if edge.send is not None and not edge.emits:
            raise AutomatonError(f"edge {edge.label!r}: sends messages but declares no emits")


def _check_priorities(a: Automaton) -> None:
    seen: dict[tuple[str, int], str] = {}
    for edge in a.edges:
        key = (edge.source, edge.priority)
        if key in seen:
            raise AutomatonError(
                f"edge {edge.label!r}: priority {edge.priority} duplicates edge {seen[key]!r} "
                f"out of mode {edge.source!r}"
            )
        seen[key] = edge.label


def _check_variables(a: Automaton) -> None:
    for mode in a.modes.values():
        for var in mode.rates:
            if var not in a.variables:
                raise AutomatonError(f"mode {mode.name!r}: rate for unknown variable {var!r}")


def _check_reachable(a: Automaton) -> None:
    reached: set[str] = set()
    todo = [a.leaf_of(a.initial)]
    while todo:
        leaf = todo.pop()
        if leaf in reached:
            continue
        reached.add(leaf)
        for name in a.chain(leaf):
            todo.extend(a.leaf_of(e.target) for e in a.edges if e.source == name)
    active = {name for leaf in reached for name in a.chain(leaf)}
    for name in a.modes:
        if name not in active:
            raise AutomatonError(f"mode {name!r}: unreachable from initial mode {a.initial!r}")


def _check_exits(a: Automaton) -> None:
    for name, mode in a.modes.items():
        if not a.is_leaf(name) or mode.terminal:
            continue
        leaves = any(e.kind is not EdgeKind.SELF and e.source in a.chain(name) for e in a.edges)
        if not leaves:
            raise AutomatonError(
                f"mode {name!r}: not terminal and has no edge out; mark it terminal=True"
            )
