"""RoleEngine step semantics, with explicit now_s."""

from __future__ import annotations

import pytest

from agent.automaton import (
    Actuation,
    Automaton,
    AutomatonError,
    Edge,
    EdgeKind,
    Effect,
    Mode,
    Outgoing,
    Variable,
    View,
    timer,
)
from agent.engine import RoleEngine
from wire.messages import BROADCAST, Event, State

A, X, S = EdgeKind.ALLOCATION, EdgeKind.EXCHANGE, EdgeKind.SELF


def after(seconds: float):  # type: ignore[no-untyped-def]
    def guard(v: View) -> bool:
        t = v.vars["t"]
        assert isinstance(t, float)
        return t >= seconds - 1e-9

    return guard


def always(v: View) -> bool:
    return True


def go(vx: float):  # type: ignore[no-untyped-def]
    return lambda v: Actuation((vx, 0.0, 0.0))


def event(sender: int, name: str, dest: int = 1, term: int = 0, t_s: float = 0.0) -> Event:
    return Event(sender, 1, t_s, dest, name, term)


def engine(a: Automaton, **kw: object) -> RoleEngine:
    return RoleEngine(a, 1, [1, 2, 3], state_period_s=None, **kw)  # type: ignore[arg-type]


def test_timer_guard_fires_on_the_step_its_rate_reaches_the_threshold() -> None:
    a = Automaton(
        "timer",
        [Mode("A", flow=go(1.0)), Mode("B", terminal=True, flow=go(2.0))],
        [Edge("A", "B", A, guard=after(0.5), name="half")],
        [timer("t")],
    )
    e = engine(a)
    times = [round(0.1 * k, 10) for k in range(8)]
    modes = []
    for now in times:
        result = e.step(now, None, ())
        modes.append(e.mode)
        if result.transitions:
            assert result.transitions[0].t_s == now and result.transitions[0].reason == "half"
            assert result.command.u == (2.0, 0.0, 0.0)  # the new mode's flow acts at once
    assert modes.index("B") == 5


def test_one_discrete_transition_per_step_highest_priority_first() -> None:
    a = Automaton(
        "chain",
        [Mode("A"), Mode("B"), Mode("C", terminal=True), Mode("D", terminal=True)],
        [
            Edge("A", "D", A, priority=1, guard=always, name="low"),
            Edge("A", "B", A, priority=5, guard=always, name="high"),
            Edge("B", "C", A, priority=0, guard=always),
        ],
    )
    e = engine(a)
    e.step(0.0, None, ())
    assert e.mode == "B"
    e.step(0.1, None, ())
    assert e.mode == "C"


def test_outer_mode_edges_win_over_inner_ones() -> None:
    a = Automaton(
        "outer",
        [
            Mode("T", initial="L"),
            Mode("L", parent="T", flow=go(1.0)),
            Mode("F", parent="T"),
            Mode("Done", terminal=True),
        ],
        [
            Edge("L", "F", X, priority=99, guard=always),
            Edge("F", "L", X, priority=0, guard=always),
            Edge("T", "Done", A, priority=0, guard=always),
        ],
    )
    e = engine(a)
    result = e.step(0.0, None, ())
    assert e.mode == "Done"
    assert [(t.source, t.target) for t in result.transitions] == [("L", "Done")]


def test_entry_exit_actions_run_in_order_and_resets_assign() -> None:
    log: list[str] = []

    def mark(what: str):  # type: ignore[no-untyped-def]
        def act(v: View) -> Effect:
            log.append(what)
            return Effect({"n": len(log)})

        return act

    a = Automaton(
        "actions",
        [
            Mode("T", initial="L", on_entry=mark("enter T"), on_exit=mark("exit T")),
            Mode("L", parent="T", on_entry=mark("enter L"), on_exit=mark("exit L")),
            Mode("F", parent="T", on_entry=mark("enter F"), on_exit=mark("exit F")),
            Mode("Done", terminal=True, on_entry=mark("enter Done")),
        ],
        [
            Edge("L", "F", X, priority=1, guard=always, reset=lambda v: {"m": 7}),
            Edge("F", "Done", A, priority=0, guard=always),
        ],
        [Variable("n", 0), Variable("m", 0)],
    )
    e = engine(a)
    e.step(0.0, None, ())
    assert log == ["enter T", "enter L", "exit L", "enter F"]
    assert e.vars["m"] == 7 and e.vars["n"] == 4
    e.step(0.1, None, ())
    assert log[4:] == ["exit F", "exit T", "enter Done"]


def test_violated_invariant_without_an_enabled_edge_is_reported() -> None:
    def below_one(v: View) -> bool:
        t = v.vars["t"]
        assert isinstance(t, float)
        return t < 1.0

    a = Automaton(
        "inv",
        [Mode("A", invariant=below_one), Mode("B", terminal=True)],
        [Edge("A", "B", A, guard=after(1.5))],
        [timer("t")],
    )
    e = engine(a)
    kinds = []
    for k in range(20):
        kinds.append([ev.kind for ev in e.step(0.1 * k, None, ()).events])
    violated = [k for k, ks in enumerate(kinds) if "invariant_violated" in ks]
    assert violated == [10, 11, 12, 13, 14]  # t in [1.0, 1.5): violated and no edge enabled
    assert e.mode == "B"


def test_receive_edge_consumes_its_message_and_sees_it() -> None:
    seen: list[int] = []

    def from_two(v: View) -> bool:
        assert v.msg is not None
        seen.append(v.msg.sender)
        return v.msg.sender == 2

    a = Automaton(
        "recv",
        [Mode("Follow"), Mode("Lead", terminal=True)],
        [Edge("Follow", "Lead", X, priority=0, guard=from_two, receive="handover")],
    )
    e = engine(a)
    e.step(0.0, None, [event(3, "handover")])
    assert e.mode == "Follow"
    e.step(0.1, None, [event(2, "handover")])
    assert e.mode == "Lead"
    assert seen == [3, 3, 2]  # the message from 3 stays in the mailbox until it expires


def test_unconsumed_messages_expire_as_unhandled_events() -> None:
    a = Automaton("ttl", [Mode("A"), Mode("B", terminal=True)], [Edge("A", "B", A, receive="go")])
    e = engine(a, mailbox_ttl_s=0.25)
    e.step(0.0, None, [event(2, "other")])
    kinds = [[ev.kind for ev in e.step(0.1 * k, None, ()).events] for k in range(1, 5)]
    assert kinds == [[], [], ["unhandled"], []]
    assert e.counters["unhandled"] == 1


def test_an_injected_event_lives_from_the_step_that_first_sees_it() -> None:
    """A robot stopped for a while (SIGSTOP) learns of a lost peer as it wakes, before its
    first step: its clock then jumps past the event's time to live. Stamped with the last step,
    the loss expired unseen and the lone survivor never took the lead (team chaos 7:44)."""
    a = Automaton("wake", [Mode("A"), Mode("B", terminal=True)], [Edge("A", "B", A, receive="go")])
    e = engine(a, mailbox_ttl_s=0.25)
    e.step(0.0, None, ())
    e.inject(event(2, "go"))
    result = e.step(30.0, None, ())  # woke 30 s later
    assert e.mode == "B" and [ev.kind for ev in result.events] == []
    b = engine(a, mailbox_ttl_s=0.25)
    b.step(0.0, None, ())
    b.inject(event(2, "other"))
    kinds = [[ev.kind for ev in b.step(30.0 + 0.1 * k, None, ()).events] for k in range(4)]
    assert kinds == [[], [], [], ["unhandled"]]  # one not taken still expires, from then


def test_self_transition_receives_and_sends_without_changing_mode() -> None:
    def echo(v: View) -> list[Outgoing]:
        assert v.msg is not None
        return [Outgoing("pong", v.msg.sender, term=v.msg.term)]

    a = Automaton(
        "self",
        [Mode("A"), Mode("B", terminal=True)],
        [
            Edge("A", "A", S, priority=1, receive="ping", send=echo, emits=("pong",)),
            Edge("A", "B", A, priority=0, receive="stop"),
        ],
    )
    e = engine(a)
    result = e.step(0.0, None, [event(2, "ping", term=4), event(3, "ping", term=5)])
    assert e.mode == "A"
    pongs = [(m.dest, m.term) for m in result.outbox if isinstance(m, Event)]
    assert pongs == [(2, 4), (3, 5)]
    assert [t.kind for t in result.transitions] == [S, S]
    assert e.counters["self_transitions"] == 2


def test_sending_an_undeclared_message_is_an_error() -> None:
    a = Automaton(
        "undeclared",
        [Mode("A"), Mode("B", terminal=True)],
        [Edge("A", "B", A, send=lambda v: [Outgoing("surprise")], emits=("ok",))],
    )
    with pytest.raises(AutomatonError, match="sent 'surprise'"):
        engine(a).step(0.0, None, ())


def test_reliable_broadcast_goes_to_each_peer_and_is_retransmitted() -> None:
    a = Automaton(
        "rel",
        [Mode("A"), Mode("B", terminal=True)],
        [
            Edge(
                "A",
                "B",
                X,
                send=lambda v: [Outgoing("offer", BROADCAST, 1, reliable=True)],
                emits=("offer",),
            )
        ],
    )
    e = engine(a, rto_s=0.3)
    first = [m for m in e.step(0.0, None, ()).outbox if isinstance(m, Event)]
    assert sorted(m.dest for m in first) == [2, 3] and all(m.rseq == 1 for m in first)
    assert e.next_deadline() == pytest.approx(0.3)
    again = [m for m in e.step(0.3, None, ()).outbox if isinstance(m, Event)]
    assert sorted(m.dest for m in again) == [2, 3]


def test_incoming_reliable_event_is_acked_and_delivered_once() -> None:
    a = Automaton(
        "acks", [Mode("A"), Mode("B", terminal=True)], [Edge("A", "B", A, receive="never")]
    )
    e = engine(a)
    msg = Event(2, 9, 0.0, 1, "hello", rseq=1)
    out1 = e.step(0.0, None, [msg, msg]).outbox
    assert [type(m).__name__ for m in out1] == ["Ack", "Ack"]
    assert e.reliable.counters.duplicates_suppressed == 1


def test_peers_state_broadcasts_become_estimates_and_state_is_periodic() -> None:
    a = Automaton(
        "est", [Mode("A"), Mode("B", terminal=True)], [Edge("A", "B", A, receive="never")]
    )
    e = RoleEngine(a, 1, [1, 2], state_period_s=0.2)
    peer = State(2, 1, 0.0, "Lead", 3, (1.0, 2.0, 0.0), (0.5, 0.0, 0.0))
    states = []
    for k in range(6):
        out = e.step(0.1 * k, None, [peer] if k == 0 else ())
        states += [m.t_s for m in out.outbox if isinstance(m, State)]
    assert e._view.peers[2].pose == (1.0, 2.0, 0.0)
    assert states == pytest.approx([0.0, 0.2, 0.4])


def test_same_inputs_same_outputs() -> None:
    def wander(v: View) -> Actuation:
        return Actuation((v.rng.uniform(-1, 1), v.rng.uniform(-1, 1), 0.0))

    a = Automaton(
        "rng", [Mode("A", flow=wander), Mode("B", terminal=True)], [Edge("A", "B", A, receive="x")]
    )

    def run(seed: int) -> list[tuple[float, float, float]]:
        e = RoleEngine(a, 1, [1], seed=seed)
        return [e.step(0.1 * k, None, ()).command.u for k in range(20)]

    assert run(5) == run(5)
    assert run(5) != run(6)


def test_initial_vars_and_unknown_initial_mode() -> None:
    a = Automaton(
        "init",
        [Mode("A"), Mode("B", terminal=True)],
        [Edge("A", "B", A, receive="x")],
        [Variable("term", 0)],
    )
    e = RoleEngine(a, 1, [1], initial="B", initial_vars={"term": 3})
    assert e.mode == "B" and e.vars["term"] == 3
    with pytest.raises(AutomatonError, match="unknown initial mode 'Z'"):
        RoleEngine(a, 1, [1], initial="Z")
    with pytest.raises(AutomatonError, match="unknown variable 'q'"):
        RoleEngine(a, 1, [1], initial_vars={"q": 1})
