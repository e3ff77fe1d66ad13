"""RoleEngine: one robot's role automaton, stepped on sim time, with no I/O.

Theory of operation
-------------------
``step(now_s, observation, inbox)`` is the whole interface. Each step, in this order:

1. *time*: continuous variables evolve by their rates (the innermost active mode's rate wins,
   then the variable's default) over dt = now_s − the previous step's time;
2. *receive*: peers' ``State`` broadcasts refresh the estimates ẑ (``view.peers``); ``Ack``s
   go to the reliable layer; ``Event``s pass the reliable layer (acks are sent back, duplicates
   dropped) into the mailbox. Events no edge consumes within ``mailbox_ttl_s`` are dropped and
   reported as ``unhandled`` events, so a message that arrives a little before the mode that
   wants it is not lost (one that an edge barred by the lease receives waits for the bar to
   lift instead);
3. *self-transitions that receive*: each mailbox event is offered to the self-transitions of
   the active modes that receive its name (outer modes first, then by priority) — unless the
   robot holds an exclusive mode whose lease has lapsed (see below): then the mail waits for
   the mode the lapse leads to;
4. *one discrete transition*: the enabled edge of highest priority, outer modes before inner;
   exit actions run inner to outer, then the reset and the edge's sends, then entry actions
   outer to inner;
5. *invariants*: an active mode whose invariant is false while no edge was enabled is reported
   as an ``invariant_violated`` event, never ignored;
6. *flow*: the innermost active mode with a flow gives the command;
7. *broadcast*: a ``State`` every ``state_period_s`` of sim time.

Retransmissions of reliable events come out of the same step. Nothing here reads a clock or
draws from a global generator, so the same inputs give the same outputs.

*Leases on exclusive modes* (``lease_s``; off when None). Team mode's failure detector declares
a peer lost once no ``State`` of it was sent within the heartbeat deadline; a task may then
give a lost robot's exclusive role to another. A robot that was only paused, or is cut off,
would still be in that role. So a robot holds an exclusive mode only on a lease: every
``State`` says, per peer, when the latest ``State`` heard from it was sent (``heard``); the
lease runs until ``lease_s`` after the oldest such confirmation among the peers this robot
still hears, and only while it hears a strict majority of the team that is not known dead.
``lease_s`` is set shorter than the heartbeat deadline, so the lease has ended before any peer
can declare this robot lost: no peer takes over a role whose lease still runs. While the lease
has lapsed, ``view.lease_valid`` is False, no edge enters an exclusive mode, and an edge that
leaves one (the task's own lapse edge) is stamped at the moment the lease ended — or at the
robot's previous step if that was later —, because the robot did nothing in between (it was
not stepped). Peers forgotten with ``forget_peer(dead=True)`` (their process is gone) count
for neither the confirmations nor the majority. Nor does an edge enter an exclusive mode while
a peer this robot hears says (in its ``heard``) that it still heard, within a heartbeat
deadline, a robot this robot has lost (`_disputed`): the lease counts only the peers a robot
hears, so after a cut between two robots that both still hear a third, each would otherwise
hold one (the old holder and its successor).
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from random import Random  # seeded instances only; never the module-level generator
from types import MappingProxyType
from typing import Any

from agent.automaton.model import (
    STOP,
    Actuation,
    Automaton,
    AutomatonError,
    Edge,
    EdgeKind,
    Effect,
    Outgoing,
    Value,
    VarKind,
    View,
)
from agent.reliable import ReliableChannel
from wire.body import Command, Observation
from wire.messages import BROADCAST, HEARD_MAX, ID_MAX, SEQ_MAX, Ack, Event, PeerMessage, State


@dataclass(frozen=True, slots=True)
class Transition:
    """One discrete transition taken by one robot."""

    t_s: float
    robot: int
    source: str
    target: str
    kind: EdgeKind
    reason: str


@dataclass(frozen=True, slots=True)
class EngineEvent:
    """Something the engine reports that is not a transition (a violated invariant, a drop)."""

    t_s: float
    robot: int
    kind: str
    detail: str


@dataclass(frozen=True, slots=True)
class StepResult:
    """What one step produced: the command, the messages to send and what happened."""

    command: Command
    outbox: tuple[PeerMessage, ...]
    transitions: tuple[Transition, ...] = ()
    events: tuple[EngineEvent, ...] = ()


HELD_MAX = 64  # events held past their time to live while the lease bars their edge


@dataclass(slots=True)
class _Mail:
    event: Event
    arrived_s: float


class _Step:
    """Scratch state of one step."""

    __slots__ = ("events", "outbox", "transitions")

    def __init__(self) -> None:
        self.outbox: list[PeerMessage] = []
        self.transitions: list[Transition] = []
        self.events: list[EngineEvent] = []


@dataclass(frozen=True, slots=True)
class _Leaf:
    """What a step needs of one active leaf, worked out once from the automaton.

    `edges` are the edges of the active modes in the order phase 4 tries them (outer modes
    first, then by priority); `idle_edges` the ones among them that receive nothing (all that
    can fire while the mailbox is empty); `self_receive` the self-transitions that receive,
    by message name, in the order phase 3 tries them.
    """

    edges: tuple[Edge, ...]
    idle_edges: tuple[Edge, ...]
    self_receive: Mapping[str, tuple[Edge, ...]]
    invariants: tuple[tuple[str, Callable[[View], bool]], ...]
    flow: Callable[[View], Actuation] | None


def _leaf_plan(a: Automaton, chain: tuple[str, ...]) -> _Leaf:
    edges = tuple(e for name in chain for e in a.out_edges[name])
    by_name: dict[str, list[Edge]] = {}
    for e in edges:
        if e.receive is not None and e.kind is EdgeKind.SELF:
            by_name.setdefault(e.receive, []).append(e)
    invariants = tuple(
        (name, inv) for name in chain if (inv := a.modes[name].invariant) is not None
    )
    flow = next((f for name in reversed(chain) if (f := a.modes[name].flow) is not None), None)
    return _Leaf(
        edges,
        tuple(e for e in edges if e.receive is None),
        {k: tuple(v) for k, v in by_name.items()},
        invariants,
        flow,
    )


_TRANSITION_SETTERS = tuple(
    getattr(Transition, f.name).__set__ for f in dataclasses.fields(Transition)
)


def _transition(t_s: float, robot: int, source: str, target: str, edge: Edge) -> Transition:
    """The record of taking `edge`, built without the frozen dataclass's per-field setattr
    (a large team records thousands a tick); its fields are the engine's own, plainly valid."""
    record: Transition = object.__new__(Transition)
    s_t, s_robot, s_source, s_target, s_kind, s_reason = _TRANSITION_SETTERS
    s_t(record, t_s)
    s_robot(record, robot)
    s_source(record, source)
    s_target(record, target)
    s_kind(record, edge.kind)
    s_reason(record, edge.label)
    return record


_SET_SENDER, _SET_SEQ, _SET_T, _SET_U, _SET_GRASP = (
    getattr(Command, f.name).__set__ for f in dataclasses.fields(Command)
)
_NUMBER = (float, int)


def _command(robot: int, seq: int, t_s: float, u: Any, grasp: Any) -> Command:
    """A Command, built without re-running its validation when the fields are plainly valid.

    Anything else goes through the validating constructor, which raises as it always did.
    """
    if (
        type(u) is tuple
        and len(u) == 3
        and type(u[0]) in _NUMBER
        and type(u[1]) in _NUMBER
        and type(u[2]) in _NUMBER
        and type(t_s) in _NUMBER
        and type(grasp) is int
        and math.isfinite(u[0] + u[1] + u[2] + t_s)
        and -1 <= grasp <= ID_MAX
        and seq <= SEQ_MAX
    ):
        cmd: Command = object.__new__(Command)
        _SET_SENDER(cmd, robot)
        _SET_SEQ(cmd, seq)
        _SET_T(cmd, t_s)
        _SET_U(cmd, u)
        _SET_GRASP(cmd, grasp)
        return cmd
    return Command(robot, seq, t_s, u, grasp)


class RoleEngine:
    """Steps one robot's automaton; see the module docstring for the order of a step."""

    def __init__(
        self,
        automaton: Automaton,
        robot: int,
        peers: Sequence[int],
        params: Mapping[str, Any] | None = None,
        *,
        initial: str | None = None,
        initial_vars: Mapping[str, Value] | None = None,
        seed: int = 0,
        incarnation: int = 0,
        state_period_s: float | None = 0.1,
        mailbox_ttl_s: float = 1.0,
        rto_s: float = 0.3,
        lease_s: float | None = None,
    ) -> None:
        self.automaton = automaton
        self.lease_s = lease_s
        self.robot = robot
        self.peers = tuple(p for p in peers if p != robot)
        self.state_period_s = state_period_s
        self.mailbox_ttl_s = mailbox_ttl_s
        self._seq = itertools.count(1)
        self.reliable = ReliableChannel(robot, incarnation, self._next_seq, rto_s=rto_s)
        self._vars: dict[str, Value] = {n: v.initial for n, v in automaton.variables.items()}
        self._peers: dict[int, State] = {}
        self._view = View(robot, params or {}, Random(seed))
        self._view.vars = MappingProxyType(self._vars)
        self._view.peers = MappingProxyType(self._peers)
        self._gone: dict[int, State] = {}  # a forgotten peer's last State, till heard again
        self._view.gone = MappingProxyType(self._gone)
        self._assign(initial_vars or {}, f"robot {robot} initial_vars")
        self._continuous = tuple(
            v for v in automaton.variables.values() if v.kind is VarKind.CONTINUOUS
        )
        self._mailbox: list[_Mail] = []
        start = initial or automaton.initial
        if start not in automaton.modes:
            raise AutomatonError(f"robot {robot}: unknown initial mode {start!r}")
        self._leaf = automaton.leaf_of(start)
        self._chain = automaton.chain(self._leaf)
        self._plans: dict[str, _Leaf] = {}
        self._plan = self._plan_of(self._leaf)
        # A valid id lets commands skip re-validation; any other goes the validating way.
        self._fast_commands = type(robot) is int and 0 <= robot <= ID_MAX
        self._last_s: float | None = None
        self._start_s: float | None = None
        exclusive = frozenset(automaton.exclusive_modes())
        self._exclusive = exclusive
        self._enters_exclusive = frozenset(
            id(e) for e in automaton.edges if _enters(automaton, e, exclusive)
        )
        self._barred: frozenset[int] = frozenset()  # edges that may not fire this step
        self._heard_s: dict[int, float] = {}  # peer -> send time of its latest State heard
        self._confirmed_s: dict[int, float] = {}  # peer -> when it last heard this robot
        self._unheard: set[int] = set()  # forgotten peers (lost, maybe only paused or cut off)
        self._dead: set[int] = set()  # forgotten peers whose process is gone
        self._lapsed_s = math.inf  # when the current lease lapse began (inf: lease valid)
        self._next_state_s = 0.0
        self._entered = False
        self._injected: list[Event] = []  # injected since the last step
        self._last_self: Transition | None = None  # the latest self-transition recorded
        self._last_self_edge: Edge | None = None  # and its edge
        self.counters: dict[str, int] = {"sent": 0, "unhandled": 0, "self_transitions": 0}
        self.sent_by_name: dict[str, int] = {}

    @property
    def mode(self) -> str:
        """The active leaf mode (the robot's current role)."""
        return self._leaf

    @property
    def chain(self) -> tuple[str, ...]:
        """The active modes, outermost first."""
        return self._chain

    @property
    def params(self) -> Mapping[str, Any]:
        """The task parameters this engine was built with."""
        return self._view.params

    @property
    def vars(self) -> Mapping[str, Value]:
        """A read-only view of the variables."""
        return self._view.vars

    @property
    def peer_states(self) -> Mapping[int, State]:
        """A read-only view of the latest State broadcast heard from each peer."""
        return self._view.peers

    def inject(self, event: Event) -> None:
        """Put a locally generated event (e.g. ``peer_lost`` from failure detection) in the
        mailbox, as if it had been received; it is handled on the next step, and its time to
        live runs from then: a robot that was stopped (SIGSTOP) and learns of a loss as it
        wakes must not find the loss expired by its own clock's jump (team-mode chaos
        ``--replay 7:44``: the lone survivor never took the lead)."""
        self._injected.append(event)

    def forget_peer(self, robot: int, *, dead: bool = True) -> None:
        """Drop a peer's estimate: it died (its States still in flight are ignored until
        ``peer_back``), or with dead=False it is no longer heard (a later State of it is
        taken afresh, and it counts for the lease again). Its last State stays in
        ``view.gone`` until it is heard again: what it last said (an heir it named, say)
        still counts when the team reacts to its loss."""
        state = self._peers.pop(robot, None)
        if state is not None:
            self._gone[robot] = state
        self._view.stamp += 1
        if robot in self.peers:
            (self._dead if dead else self._unheard).add(robot)

    def peer_back(self, robot: int) -> None:
        """A forgotten peer is heard from again (its process came back): take its broadcasts."""
        self._dead.discard(robot)
        self._unheard.discard(robot)

    def mirror(self, mode: str, values: Mapping[str, Value]) -> None:
        """Take on a mode and variable values from outside, running no action and no edge.

        For a replica that mirrors an engine stepped elsewhere (team mode's world follows
        each robot's reported task state with it); a stepped engine has no use for it.
        AutomatonError, and nothing changed, if the mode or a variable is unknown.
        """
        if mode not in self.automaton.modes:
            raise AutomatonError(f"robot {self.robot}: mirror: unknown mode {mode!r}")
        unknown = sorted(set(values) - set(self._vars))
        if unknown:
            raise AutomatonError(f"robot {self.robot}: mirror: unknown variable {unknown[0]!r}")
        self._vars.update(values)
        self._view.stamp += 1
        self._leaf = self.automaton.leaf_of(mode)
        self._chain = self.automaton.chain(self._leaf)
        self._plan = self._plan_of(self._leaf)

    def next_deadline(self) -> float | None:
        """The earliest sim time at which the engine has timed work (retransmission)."""
        return self.reliable.next_deadline()

    def step(
        self, now_s: float, observation: Observation | None, inbox: Sequence[PeerMessage]
    ) -> StepResult:
        """Advance to now_s with this observation and these received messages."""
        step = _Step()
        view = self._view
        view.dt_s = 0.0 if self._last_s is None else max(0.0, now_s - self._last_s)
        view.now_s, view.obs, view.msg = now_s, observation, None
        view.stamp += 1
        previous_s = now_s if self._last_s is None else self._last_s
        self._last_s = now_s
        if self._start_s is None:
            self._start_s = now_s
        if not self._entered:
            self._entered = True
            for name in self._chain:
                self._run_action(self.automaton.modes[name].on_entry, step)
        self._evolve(view.dt_s)
        view.stamp += 1
        if self._injected:
            self._mailbox.extend(_Mail(event, now_s) for event in self._injected)
            self._injected.clear()
        # With nothing received, nothing pending and nothing in the mailbox, phases 2 and 3
        # have nothing to do: skipping them changes no output.
        fresh: list[Event] = []  # events received this step, in order, after the mailbox's
        if inbox or self._mailbox or self.reliable.pending_count():
            self._receive(now_s, inbox, step, fresh)
        if self.lease_s is not None and self._exclusive:  # nothing to hold without them
            self._check_lease(now_s, previous_s)
        if self._mailbox or fresh:
            if self._holds_lapsed():  # it steps down before it acts: the mail waits
                self._mailbox.extend(_Mail(event, now_s) for event in fresh)
            else:
                self._receive_self(now_s, fresh, step)
        pending = self.reliable.pending_count()
        if pending or view.awaiting:
            view.awaiting = self.reliable.pending_names() if pending else frozenset()
            view.stamp += 1
        taken = self._discrete(step)
        if self._plan.invariants:
            self._check_invariants(taken, step)
        command = self._flow(now_s, observation)
        if self.state_period_s is not None:
            self._broadcast(now_s, observation, step)
        return StepResult(command, tuple(step.outbox), tuple(step.transitions), tuple(step.events))

    # -- time and receive ------------------------------------------------------------------

    def _plan_of(self, leaf: str) -> _Leaf:
        plan = self._plans.get(leaf)
        if plan is None:
            plan = self._plans[leaf] = _leaf_plan(self.automaton, self.automaton.chain(leaf))
        return plan

    def _next_seq(self) -> int:
        return next(self._seq)

    def _evolve(self, dt_s: float) -> None:
        if dt_s == 0.0 or not self._continuous:
            return
        modes = self.automaton.modes
        for var in self._continuous:
            rate: Any = var.rate
            for name in reversed(self._chain):
                if var.name in modes[name].rates:
                    rate = modes[name].rates[var.name]
                    break
            if callable(rate):
                rate = rate(self._view)
            if rate:
                value = self._vars[var.name]
                assert isinstance(value, int | float)
                self._vars[var.name] = value + rate * dt_s

    def _receive(
        self, now_s: float, inbox: Sequence[PeerMessage], step: _Step, fresh: list[Event]
    ) -> None:
        robot = self.robot
        for msg in inbox:
            if msg.sender == robot:
                continue
            if type(msg) is Event:
                # An unreliable event to this robot goes to the mailbox as it is: what the
                # reliable layer does with it, without the call (a large team hears many).
                if msg.rseq == 0 and (msg.dest == robot or msg.dest == BROADCAST):
                    fresh.append(msg)
                else:
                    self._receive_event(now_s, msg, step, fresh)
            elif type(msg) is State:
                if msg.sender in self._dead:  # sent before it died: its estimate is gone
                    continue
                known = self._peers.get(msg.sender)
                if known is None or msg.seq > known.seq:  # reordered broadcasts are stale
                    self._peers[msg.sender] = msg
                    if self._gone:
                        self._gone.pop(msg.sender, None)
                    if self.lease_s is not None and self._exclusive:
                        self._heard_from(msg)
            elif type(msg) is Ack and msg.dest == robot:
                self.reliable.on_ack(now_s, msg)
        self._view.stamp += 1  # peers' states heard
        step.outbox.extend(self.reliable.poll(now_s))
        for lost in self.reliable.take_expired():
            step.events.append(EngineEvent(now_s, self.robot, "expired", lost.name))
        if self.mailbox_ttl_s < 0:  # what arrives now is past its time to live already
            self._mailbox.extend(_Mail(event, now_s) for event in fresh)
            fresh.clear()
        self._expire_mail(now_s, step)  # what arrived now is within its time to live

    def _receive_event(self, now_s: float, msg: Event, step: _Step, fresh: list[Event]) -> None:
        if msg.dest not in (self.robot, BROADCAST):
            return
        event, ack = self.reliable.on_event(now_s, msg)
        if ack is not None:
            step.outbox.append(ack)
        if event is not None:
            fresh.append(event)

    def _expire_mail(self, now_s: float, step: _Step) -> None:
        horizon = now_s - self.mailbox_ttl_s
        if not self._mailbox or self._mailbox[0].arrived_s >= horizon:
            return
        held = self._held_names()
        kept: list[_Mail] = []
        for mail in self._mailbox:
            if mail.arrived_s >= horizon or (mail.event.name in held and len(kept) < HELD_MAX):
                kept.append(mail)
                continue
            self.counters["unhandled"] += 1
            detail = f"{mail.event.name} from {mail.event.sender} in {self._leaf}"
            step.events.append(EngineEvent(now_s, self.robot, "unhandled", detail))
        self._mailbox = kept

    def _held_names(self) -> frozenset[str]:
        """The events an edge of this mode receives that the lease bars: they wait for the bar
        to lift rather than expire (a confirm that arrives while a loss is disputed is still
        the answer once it is settled; dropped, the robot waited in Accept for good: team
        chaos ``--replay 7:27``). The task's own guards judge it when it is taken."""
        barred = self._barred
        if not barred:
            return frozenset()
        return frozenset(e.receive for e in self._plan.edges if e.receive and id(e) in barred)

    # -- leases ----------------------------------------------------------------------------

    def _heard_from(self, msg: State) -> None:
        peer = msg.sender
        self._heard_s[peer] = max(self._heard_s.get(peer, msg.t_s), msg.t_s)
        self._unheard.discard(peer)
        for robot, t_s in msg.heard:
            if robot == self.robot:
                self._confirmed_s[peer] = max(self._confirmed_s.get(peer, t_s), t_s)

    def lease_until(self) -> float:
        """When the lease ends (-inf without a majority heard; inf without leases)."""
        if self.lease_s is None:
            return math.inf
        live = [p for p in self.peers if p not in self._dead]
        heard = [p for p in live if p not in self._unheard]
        if 2 * (len(heard) + 1) <= len(live) + 1:
            return -math.inf
        start_s = self._start_s if self._start_s is not None else 0.0
        return min((self._confirmed_s.get(p, start_s) for p in heard), default=math.inf) + (
            self.lease_s
        )

    def held_until(self) -> float:
        """When this robot's exclusive mode ends if it is never stepped again: its lease's end,
        not before its latest step, as its next step would stamp the lapse (inf if it holds no
        exclusive mode, or holds it without a lease)."""
        if self.lease_s is None or not self._in_exclusive():
            return math.inf
        latest_s = self._last_s if self._last_s is not None else 0.0
        return max(latest_s, self.lease_until())

    def _check_lease(self, now_s: float, previous_s: float) -> None:
        until_s = self.lease_until()
        valid = now_s <= until_s
        self._view.lease_valid = valid
        self._view.stamp += 1
        if valid:
            self._lapsed_s = math.inf
            self._barred = self._enters_exclusive if self._disputed() else frozenset()
        else:
            if self._lapsed_s == math.inf:  # it lapsed since the last step
                self._lapsed_s = min(now_s, max(previous_s, until_s))
            self._barred = self._enters_exclusive
        self._view.lapsed_s = self._lapsed_s

    def _holds_lapsed(self) -> bool:
        """This robot is in an exclusive mode whose lease has lapsed: its next edge leaves it.

        No self-transition of that mode takes what it received meanwhile; the mail waits for
        the mode the lapse leads to. Taken in the mode it no longer holds, a teammate's loss
        was spent there (team chaos ``--replay 13:92``: a leader paused past its lease woke to
        the news that the next leader had died; Lead took the loss, the lapse then left it
        Follow with no election due, and nobody led again)."""
        return self.lease_s is not None and not self._view.lease_valid and self._in_exclusive()

    def _in_exclusive(self) -> bool:
        return any(m in self._exclusive for m in self._chain)

    def _disputed(self) -> bool:
        """A peer this robot hears still heard, within a heartbeat deadline of its latest
        state, a robot this robot no longer hears (a loss not every peer agrees on).

        A cut between two robots that both still hear a third is such a case: each loses the
        other, each keeps a majority, and the lease alone would let each hold an exclusive
        role (the old holder, no longer asked to be confirmed by the robot it lost, and its
        successor). Neither enters one until the third stops hearing the lost robot too, or
        the cut heals. The peer's word holds until a newer state of it says otherwise.
        """
        if not self._unheard:
            return False
        assert self.lease_s is not None
        period_s = self.state_period_s or self.lease_s
        deadline_s = self.lease_s + 2.0 * period_s  # `agent.liveness.lease_s` inverted
        for peer, state in self._peers.items():
            if peer in self._unheard or peer in self._dead:
                continue
            for robot, t_s in state.heard:
                if robot in self._unheard and state.t_s - t_s < deadline_s:
                    return True
        return False

    # -- transitions -----------------------------------------------------------------------

    def _receive_self(self, now_s: float, fresh: list[Event], step: _Step) -> None:
        """Offer the mailbox, then what arrived this step, to the self-transitions; what none
        takes waits in the mailbox (one pass: a large team's mailbox holds many mails, and
        every robot of a large team hears every leader's offer)."""
        kept = [mail for mail in self._mailbox if not self._take_self(mail.event, step)]
        self_receive, view, fire = self._plan.self_receive, self._view, self._fire_self
        for event in fresh:  # what `_take_self` does, without a call per event
            edges = self_receive.get(event.name)
            if edges is not None:
                view.msg = event
                for edge in edges:
                    guard = edge.guard
                    if guard is None or guard(view):
                        fire(edge, step)  # it touches no mailbox and changes no mode
                        break
                else:
                    kept.append(_Mail(event, now_s))
            else:
                kept.append(_Mail(event, now_s))
        self._mailbox = kept
        self._view.msg = None

    def _take_self(self, event: Event, step: _Step) -> bool:
        """Fire the first enabled self-transition that receives event, if any (none changes
        the mode, so the plan holds for the whole pass)."""
        edges = self._plan.self_receive.get(event.name)
        if edges is None:
            return False
        view = self._view
        view.msg = event
        for edge in edges:
            guard = edge.guard
            if guard is None or guard(view):
                self._fire_self(edge, step)  # it touches no mailbox
                return True
        return False

    def _discrete(self, step: _Step) -> bool:
        view = self._view
        view.msg = None
        barred = self._barred
        if not self._mailbox:  # receive edges cannot fire: try the others, in the same order
            for edge in self._plan.idle_edges:
                if barred and id(edge) in barred:
                    continue
                if edge.guard is None or edge.guard(view):
                    self._fire(edge, step)
                    return True
            return False
        for edge in self._plan.edges:
            if barred and id(edge) in barred:
                continue
            if edge.receive is None:
                view.msg = None
                if edge.guard is None or edge.guard(view):
                    self._fire(edge, step)
                    return True
                continue
            for mail in self._mailbox:
                view.msg = mail.event
                if mail.event.name == edge.receive and (edge.guard is None or edge.guard(view)):
                    self._mailbox.remove(mail)
                    self._fire(edge, step)
                    return True
        view.msg = None
        return False

    def _fire_self(self, edge: Edge, step: _Step) -> None:
        """Take a self-transition: its reset and sends, and the record of it."""
        self.counters["self_transitions"] += 1
        view = self._view
        reset = edge.reset
        if reset is not None:
            assign = reset(view)
            if assign:
                self._assign(assign, edge.label)
        send = edge.send
        if send is not None:
            out = send(view)
            if out:
                self._send_all(edge, out, step)
        # Records are frozen: one taken again in the same step, in the same mode, is shared
        # (a leader's offer fires the same self-transition in every robot that hears it).
        last = self._last_self
        if (
            last is None
            or edge is not self._last_self_edge
            or last.t_s != view.now_s
            or last.source != self._leaf
        ):
            last = self._last_self = _transition(
                view.now_s, self.robot, self._leaf, self._leaf, edge
            )
            self._last_self_edge = edge
        step.transitions.append(last)

    def _fire(self, edge: Edge, step: _Step) -> None:
        a = self.automaton
        if edge.kind is EdgeKind.SELF:
            self._fire_self(edge, step)
            return
        target_leaf = a.leaf_of(edge.target)
        target_chain = a.chain(target_leaf)
        keep = _common_prefix(self._chain, target_chain)
        if edge.target in self._chain:  # re-entering an ancestor restarts it
            keep = min(keep, self._chain.index(edge.target))
        left = self._chain[keep:]
        for name in reversed(left):
            self._run_action(a.modes[name].on_exit, step)
        self._apply_edge(edge, step)
        source = self._leaf
        self._leaf, self._chain = target_leaf, target_chain
        self._plan = self._plan_of(target_leaf)
        self._view.msg = None
        self._view.stamp += 1
        for name in target_chain[keep:]:
            self._run_action(a.modes[name].on_entry, step)
        reason = edge.label
        t_s = self._view.now_s
        if self._lapsed_s < t_s and any(m in self._exclusive for m in left):
            t_s = self._lapsed_s  # leaving an exclusive mode whose lease ended back then
        step.transitions.append(Transition(t_s, self.robot, source, target_leaf, edge.kind, reason))

    def _apply_edge(self, edge: Edge, step: _Step) -> None:
        if edge.reset is not None:
            self._assign(edge.reset(self._view), edge.label)
        if edge.send is not None:
            self._send_all(edge, edge.send(self._view), step)

    def _send_all(self, edge: Edge, outs: Sequence[Outgoing], step: _Step) -> None:
        for out in outs:
            if out.name not in edge.emits:
                raise AutomatonError(
                    f"edge {edge.label!r}: sent {out.name!r}, not among emits {edge.emits}"
                )
            self._send(out, step)

    def _run_action(self, action: Any, step: _Step) -> None:
        if action is None:
            return
        effect: Effect = action(self._view)
        self._assign(effect.assign, "action")
        for out in effect.send:
            self._send(out, step)

    def _assign(self, assign: Mapping[str, Value], where: str) -> None:
        if assign:
            self._view.stamp += 1
        for name, value in assign.items():
            if name not in self._vars:
                raise AutomatonError(f"{where}: assigns unknown variable {name!r}")
            self._vars[name] = value

    def _send(self, out: Outgoing, step: _Step) -> None:
        now_s = self._view.now_s
        dests = self.peers if out.reliable and out.dest == BROADCAST else (out.dest,)
        for dest in dests:
            event = Event(self.robot, self._next_seq(), now_s, dest, out.name, out.term, out.data)
            if out.reliable:
                event = self.reliable.send(now_s, event)
            self.counters["sent"] += 1
            self.sent_by_name[out.name] = self.sent_by_name.get(out.name, 0) + 1
            step.outbox.append(event)

    # -- invariants, flow and broadcast ------------------------------------------------------

    def _check_invariants(self, taken: bool, step: _Step) -> None:
        if taken:
            return
        for name, invariant in self._plan.invariants:
            if not invariant(self._view):
                step.events.append(
                    EngineEvent(self._view.now_s, self.robot, "invariant_violated", name)
                )

    def _flow(self, now_s: float, observation: Observation | None) -> Command:
        flow = self._plan.flow
        act: Actuation = STOP if flow is None else flow(self._view)
        self._view.cmd = act.u
        self._view.stamp += 1
        if self._fast_commands:
            return _command(self.robot, self._next_seq(), now_s, act.u, act.grasp)
        return Command(self.robot, self._next_seq(), now_s, act.u, act.grasp)

    def _broadcast(self, now_s: float, obs: Observation | None, step: _Step) -> None:
        if self.state_period_s is None or now_s < self._next_state_s:
            return
        self._next_state_s = now_s + self.state_period_s
        term = self._vars.get("term", 0)
        pose = obs.pose if obs is not None else (0.0, 0.0, 0.0)
        vel = obs.vel if obs is not None else (0.0, 0.0, 0.0)
        data = self.automaton.state_data(self._view) if self.automaton.state_data else {}
        state = State(
            self.robot,
            self._next_seq(),
            now_s,
            self._leaf,
            term if isinstance(term, int) else 0,
            pose,
            vel,
            data,
            self._heard_pairs(),
        )
        step.outbox.append(state)

    def _heard_pairs(self) -> tuple[tuple[int, float], ...]:
        if self.lease_s is None or not self._exclusive:
            return ()
        return tuple(sorted(self._heard_s.items()))[:HEARD_MAX]


def _enters(a: Automaton, edge: Edge, exclusive: frozenset[str]) -> bool:
    """True if taking edge enters an exclusive mode that was not active before."""
    if edge.kind is EdgeKind.SELF or not exclusive:
        return False
    before = set(a.chain(edge.source))
    return any(m in exclusive and m not in before for m in a.chain(a.leaf_of(edge.target)))


def _common_prefix(a: tuple[str, ...], b: tuple[str, ...]) -> int:
    n = 0
    for x, y in zip(a, b, strict=False):
        if x != y:
            break
        n += 1
    return n
