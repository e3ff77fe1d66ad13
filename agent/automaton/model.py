"""The hybrid-automaton model of a role: H = {Q, V, E, f, Inv, G, Init, R} (paper §3.2).

Theory of operation
-------------------
An automaton is plain data, declared once and validated at construction:

* ``Mode`` — a control mode, i.e. a role (Q). It carries a flow (the controller that gives the
  command, f), an invariant (Inv), entry and exit actions, and the rates of its continuous
  variables. A mode with a ``parent`` is a sub-mode: the parent is a sequential composition of
  its children (Transport = Lead | Follow), entered through its ``initial`` child.
* ``Variable`` — discrete or continuous (V). Continuous variables evolve by their rate over dt:
  timers (rate 1), estimates (rate given by a function of the view).
* ``Edge`` — a control switch (E) with a guard (G), a reset (R: assignments to variables), the
  messages it sends, a priority and a kind: allocation, reallocation, exchange, or a
  self-transition (receive and send without changing mode). An edge with ``receive`` consumes
  one received event of that name; its guard sees the event as ``view.msg``.

Guards, flows and actions are Python callables referenced directly (never by name). They get a
read-only ``View`` of the robot: sim time, observation, variables, the received event, peers'
latest state broadcasts (the estimates ẑ), task parameters and a seeded generator. Actions and
resets return assignments and ``Outgoing`` messages; the engine applies them, so the model
itself holds no state and can be drawn, composed and analysed without running anything.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import KW_ONLY, dataclass, field
from random import Random  # seeded instances only; never the module-level generator
from types import MappingProxyType
from typing import Any, TypeVar

from agent.automaton.kinds import AutomatonError as AutomatonError
from agent.automaton.kinds import EdgeKind as EdgeKind
from agent.automaton.kinds import VarKind as VarKind
from agent.automaton.validate import validate
from wire.body import NO_OBJECT
from wire.messages import BROADCAST, Event, Scalar, State

Value = bool | int | float | str | tuple[float, ...] | None
T = TypeVar("T")


@dataclass(frozen=True, slots=True)
class Outgoing:
    """A message an action asks the engine to send; dest BROADCAST means every peer."""

    name: str
    dest: int = BROADCAST
    term: int = 0
    data: Mapping[str, Scalar] = field(default_factory=dict)
    reliable: bool = False


@dataclass(frozen=True, slots=True)
class Effect:
    """What an entry or exit action does: assignments and messages."""

    assign: Mapping[str, Value] = field(default_factory=dict)
    send: tuple[Outgoing, ...] = ()


@dataclass(frozen=True, slots=True)
class Actuation:
    """What a flow asks of the robot's body: a velocity command and what to hold."""

    u: tuple[float, float, float] = (0.0, 0.0, 0.0)
    grasp: int = NO_OBJECT


STOP = Actuation()


class View:
    """The read-only picture of one robot that guards, flows and actions see.

    The engine owns one view per robot and refreshes it every step; callbacks must not keep it.
    """

    __slots__ = (
        "awaiting",
        "cmd",
        "dt_s",
        "gone",
        "lapsed_s",
        "lease_valid",
        "memo",
        "msg",
        "now_s",
        "obs",
        "params",
        "peers",
        "rng",
        "robot",
        "stamp",
        "vars",
    )

    def __init__(self, robot: int, params: Mapping[str, Any], rng: Random) -> None:
        self.robot = robot
        self.params: Mapping[str, Any] = MappingProxyType(dict(params))
        self.rng = rng
        self.now_s = 0.0
        self.dt_s = 0.0
        self.obs: Any = None
        self.vars: Mapping[str, Value] = MappingProxyType({})
        self.msg: Event | None = None
        self.peers: Mapping[int, State] = MappingProxyType({})
        self.gone: Mapping[int, State] = MappingProxyType({})  # a lost peer's last State
        # (name, dest) of each reliable message this robot sent that awaits its ack
        self.awaiting: frozenset[tuple[str, int]] = frozenset()
        self.cmd: tuple[float, float, float] = (0.0, 0.0, 0.0)  # the flow's latest command
        self.lease_valid = True  # this robot's lease on exclusive modes runs (agent.engine)
        self.lapsed_s = math.inf  # when the lease ended, while it has lapsed (else inf)
        # The engine moves `stamp` on whenever anything but `msg` may have changed (a step
        # begins, a variable is assigned, a peer's state heard, ...): `per_state` keys on it.
        self.stamp = 0
        self.memo: dict[Callable[[View], Any], tuple[int, Any]] = {}

    # Typed reads of the automaton's variables. A variable keeps the type of its declared
    # initial value (resets assign values of that type), so these only tell the type checker
    # (no typing.cast: guards read variables millions of times in a large team's run).

    def int_var(self, name: str) -> int:
        """An int variable's value."""
        return self.vars[name]  # type: ignore[return-value]

    def float_var(self, name: str) -> float:
        """A float variable's value (timers included)."""
        return self.vars[name]  # type: ignore[return-value]

    def tuple_var(self, name: str) -> tuple[Any, ...]:
        """A tuple variable's value."""
        return self.vars[name]  # type: ignore[return-value]


def per_state(fn: Callable[[View], T]) -> Callable[[View], T]:
    """`fn`, computed once per state of the view (its ``stamp``) and then reused.

    For a function of the view that reads neither ``view.msg`` nor ``view.rng``: a guard or
    reset that every received message calls, where the robot's own part of the answer stays
    the same from one message to the next.
    """

    def cached(view: View) -> T:
        hit = view.memo.get(fn)
        if hit is not None and hit[0] == view.stamp:
            return hit[1]  # type: ignore[no-any-return]
        value = fn(view)
        view.memo[fn] = (view.stamp, value)
        return value

    cached.__doc__, cached.__name__ = fn.__doc__, getattr(fn, "__name__", "per_state")
    return cached


def lease_lapsed(view: View) -> bool:
    """Guard of a task's lapse edge: this robot's lease on exclusive modes has lapsed."""
    return not view.lease_valid


Guard = Callable[[View], bool]
Flow = Callable[[View], Actuation]
Action = Callable[[View], Effect]
Reset = Callable[[View], Mapping[str, Value]]
Send = Callable[[View], Sequence[Outgoing]]
Rate = float | Callable[[View], float]


@dataclass(frozen=True, slots=True)
class Variable:
    """A variable of the automaton with its initial value (and default rate if continuous)."""

    name: str
    initial: Value = 0.0
    kind: VarKind = VarKind.DISCRETE
    rate: float = 0.0


def timer(name: str) -> Variable:
    """A continuous variable that counts sim seconds (rate 1)."""
    return Variable(name, 0.0, VarKind.CONTINUOUS, 1.0)


@dataclass(frozen=True, slots=True)
class Mode:
    """A control mode (role), possibly a sub-mode of `parent` or composed of sub-modes."""

    name: str
    flow: Flow | None = None
    invariant: Guard | None = None
    on_entry: Action | None = None
    on_exit: Action | None = None
    rates: Mapping[str, Rate] = field(default_factory=dict)
    parent: str | None = None
    initial: str | None = None
    terminal: bool = False
    exclusive: bool = False
    emits: tuple[str, ...] = ()
    doc: str = ""


@dataclass(frozen=True, slots=True)
class Edge:
    """A control switch from `source` to `target` (equal for a self-transition); everything
    after ``kind`` is by keyword, so a table of edges reads as one row per edge."""

    source: str
    target: str
    kind: EdgeKind
    _: KW_ONLY
    priority: int = 0
    guard: Guard | None = None
    receive: str | None = None
    reset: Reset | None = None
    send: Send | None = None
    emits: tuple[str, ...] = ()
    name: str = ""

    @property
    def label(self) -> str:
        """The edge's name, or source->target when unnamed."""
        return self.name or f"{self.source}->{self.target}"


class Automaton:
    """A validated hybrid automaton: modes, variables, edges and the initial mode."""

    def __init__(
        self,
        name: str,
        modes: Sequence[Mode],
        edges: Sequence[Edge],
        variables: Sequence[Variable] = (),
        initial: str = "",
        doc: str = "",
        state_data: Callable[[View], Mapping[str, Scalar]] | None = None,
    ) -> None:
        self.name = name
        self.doc = doc
        self.state_data = state_data
        self.modes: Mapping[str, Mode] = _index_modes(name, modes)
        self.variables: Mapping[str, Variable] = _index_variables(name, variables)
        self.edges: tuple[Edge, ...] = tuple(edges)
        self.initial = initial or modes[0].name
        self.children: Mapping[str, tuple[str, ...]] = _children(self.modes)
        self._validate()
        self.out_edges: Mapping[str, tuple[Edge, ...]] = _out_edges(self.modes, self.edges)

    def chain(self, leaf: str) -> tuple[str, ...]:
        """The active modes from the outermost to `leaf`."""
        names = [leaf]
        parent = self.modes[leaf].parent
        while parent is not None:
            names.append(parent)
            parent = self.modes[parent].parent
        return tuple(reversed(names))

    def leaf_of(self, name: str) -> str:
        """The leaf entered when entering mode `name` (following initial sub-modes)."""
        while self.children.get(name):
            initial = self.modes[name].initial
            assert initial is not None  # checked by validation
            name = initial
        return name

    def is_leaf(self, name: str) -> bool:
        """True if the mode has no sub-modes."""
        return not self.children.get(name)

    def exclusive_modes(self) -> tuple[str, ...]:
        """Names of the modes at most one robot may be in at a time."""
        return tuple(m.name for m in self.modes.values() if m.exclusive)

    def _validate(self) -> None:
        validate(self)


def _index_modes(automaton: str, modes: Sequence[Mode]) -> dict[str, Mode]:
    if not modes:
        raise AutomatonError(f"automaton {automaton!r}: has no modes")
    index: dict[str, Mode] = {}
    for mode in modes:
        if not mode.name.isidentifier():
            raise AutomatonError(f"mode {mode.name!r}: name must be an identifier")
        if mode.name in index:
            raise AutomatonError(f"mode {mode.name!r}: declared twice")
        index[mode.name] = mode
    return index


def _index_variables(automaton: str, variables: Sequence[Variable]) -> dict[str, Variable]:
    index: dict[str, Variable] = {}
    for var in variables:
        if var.name in index:
            raise AutomatonError(f"automaton {automaton!r}: variable {var.name!r} declared twice")
        index[var.name] = var
    return index


def _children(modes: Mapping[str, Mode]) -> dict[str, tuple[str, ...]]:
    children: dict[str, list[str]] = {}
    for mode in modes.values():
        if mode.parent is not None:
            children.setdefault(mode.parent, []).append(mode.name)
    return {name: tuple(kids) for name, kids in children.items()}


def _out_edges(modes: Mapping[str, Mode], edges: Sequence[Edge]) -> dict[str, tuple[Edge, ...]]:
    """Edges by source mode, highest priority first."""
    by_source: dict[str, list[Edge]] = {name: [] for name in modes}
    for edge in edges:
        by_source[edge.source].append(edge)
    return {name: tuple(sorted(out, key=lambda e: -e.priority)) for name, out in by_source.items()}
