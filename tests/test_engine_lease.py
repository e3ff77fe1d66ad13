"""Leases on exclusive modes (`agent.engine`): who still hears the holder decides how long it
may hold the mode, a lapse is stamped when the lease ended, and no edge enters an exclusive
mode while the lease has lapsed."""

from __future__ import annotations

import pytest

from agent.automaton import Automaton, Edge, EdgeKind, Mode, View
from agent.automaton.model import lease_lapsed
from agent.engine import RoleEngine
from wire.codec import DecodeError, decode, encode
from wire.messages import Event, MessageError, State

R = EdgeKind.REALLOCATION
LEASE_S = 0.5


def _always(view: View) -> bool:
    return True


def automaton(*, retake: bool = True) -> Automaton:
    """Lead (exclusive) lapses to Follow; Follow takes Lead whenever it may."""
    edges = [Edge("Lead", "Follow", R, priority=9, guard=lease_lapsed, name="lapsed")]
    if retake:
        edges.append(Edge("Follow", "Lead", R, priority=1, guard=_always, name="retake"))
    modes = [Mode("Lead", exclusive=True), Mode("Follow", terminal=not retake)]
    return Automaton("lease", modes, edges)


def leader(team: tuple[int, ...] = (1, 2), **kw: object) -> RoleEngine:
    a = automaton(**kw)  # type: ignore[arg-type]
    return RoleEngine(a, 1, team, initial="Lead", lease_s=LEASE_S)


def confirm(sender: int, seq: int, t_s: float, heard_s: float) -> State:
    """A peer's State saying it heard robot 1's State sent at heard_s."""
    return State(sender, seq, t_s, "Follow", heard=((1, heard_s),))


def test_the_lease_runs_from_the_oldest_confirmation_and_a_lapse_is_stamped_when_it_ended() -> None:
    e = leader()
    e.step(0.0, None, [confirm(2, 1, 0.0, 0.0)])
    e.step(0.1, None, [confirm(2, 2, 0.1, 0.1)])  # lease until 0.6
    for now in (0.2, 0.3, 0.4, 0.5, 0.6):
        assert e.step(now, None, []).transitions == (), now  # still held (no confirmations)
    out = e.step(0.7, None, [])
    assert e.mode == "Follow"
    assert [(t.t_s, t.reason) for t in out.transitions] == [(0.6, "lapsed")]


def test_a_paused_holder_gave_the_mode_up_when_its_lease_ended_not_when_it_woke() -> None:
    e = leader(retake=False)
    e.step(0.0, None, [confirm(2, 1, 0.0, 0.0)])
    e.step(1.0, None, [confirm(2, 2, 1.0, 0.9)])  # lease until 1.4
    out = e.step(6.0, None, [])  # stopped for 5 s
    assert [(t.t_s, t.source, t.target) for t in out.transitions] == [(1.4, "Lead", "Follow")]


def test_no_edge_enters_an_exclusive_mode_until_the_peers_confirm_again() -> None:
    e = leader()
    e.step(0.0, None, [confirm(2, 1, 0.0, 0.0)])
    e.step(1.0, None, [])  # lapsed at 0.5
    assert e.mode == "Follow"
    for now in (1.1, 1.2):
        e.step(now, None, [confirm(2, int(now * 10), now, 0.3)])  # stale: heard me at 0.3
        assert e.mode == "Follow", now
    out = e.step(1.3, None, [confirm(2, 13, 1.3, 1.2)])
    assert e.mode == "Lead" and [t.reason for t in out.transitions] == ["retake"]


@pytest.mark.parametrize(
    ("dead", "holds"),
    [((), False), ((3,), False), ((2, 3), True)],
    ids=["two-unheard-of-three", "one-dead-one-unheard", "both-dead"],
)
def test_a_holder_must_hear_a_strict_majority_of_the_team_not_known_dead(
    dead: tuple[int, ...], holds: bool
) -> None:
    e = leader(team=(1, 2, 3), retake=False)
    e.step(0.0, None, [confirm(2, 1, 0.0, 0.0), confirm(3, 1, 0.0, 0.0)])
    for peer in (2, 3):
        e.forget_peer(peer, dead=peer in dead)  # the others only went silent
    e.step(0.1, None, [])
    assert (e.mode == "Lead") is holds
    assert (e.lease_until() == float("-inf")) is not holds


def test_states_say_whom_their_sender_hears_and_bad_pairs_are_refused() -> None:
    e = leader()
    out = e.step(0.0, None, [State(2, 1, 0.0, "Follow")])
    (state,) = [m for m in out.outbox if type(m) is State]
    assert state.heard == ((2, 0.0),)
    assert decode(encode(state)) == state
    with pytest.raises(MessageError):
        State(1, 1, 0.0, "Lead", heard=((70_000, 0.0),))
    with pytest.raises(MessageError):
        State(1, 1, 0.0, "Lead", heard=((2, float("nan")),))
    bad = encode(State(1, 1, 0.0, "Lead")).replace(b"\x90", b"\x91\x92\x02\xc0", 1)
    with pytest.raises(DecodeError):
        decode(bad)


def test_without_a_lease_nothing_changes() -> None:
    e = RoleEngine(automaton(), 1, (1, 2), initial="Lead")
    out = e.step(0.0, None, [State(2, 1, 0.0, "Follow")])
    assert e.step(9.0, None, []).transitions == () and e.mode == "Lead"
    assert all(m.heard == () for m in out.outbox if type(m) is State)


def test_no_edge_enters_an_exclusive_mode_while_a_peer_still_hears_a_robot_it_lost() -> None:
    """A cut between robots 1 and 2 of three, both still heard by robot 3 (team-mode chaos
    `--replay 7:22`): robot 1 lost robot 2, so its lease no longer needs robot 2's word, and
    robot 2 would take over robot 1's role. Neither enters an exclusive mode while robot 3's
    latest state says it heard the other within a heartbeat deadline; then it may."""
    deadline_s = LEASE_S + 2 * 0.1  # the engine's lease inverted (state period 0.1 s)

    def third(seq: int, t_s: float, heard_2_s: float) -> State:
        return State(3, seq, t_s, "Follow", heard=((1, t_s), (2, heard_2_s)))

    e = RoleEngine(automaton(), 1, (1, 2, 3), initial="Follow", lease_s=LEASE_S)
    e.forget_peer(2, dead=False)  # robot 1's detector lost robot 2 (the cut)
    e.step(0.0, None, [third(1, 0.0, 0.0)])
    assert e.mode == "Follow" and e.lease_until() > 0.0  # the lease alone would allow it
    e.step(0.1, None, [third(2, 0.1, 0.1)])
    assert e.mode == "Follow", "robot 3 heard robot 2 just now: robot 1 may not take the lead"
    e.step(0.2, None, [third(3, 0.2, 0.1)])
    assert e.mode == "Follow"
    out = e.step(0.9, None, [third(9, 0.9, 0.1)])  # robot 3 has not heard robot 2 since 0.1
    assert deadline_s <= 0.9 - 0.1 and e.mode == "Lead", out.transitions


def test_an_event_whose_edge_the_lease_bars_waits_for_the_bar_to_lift() -> None:
    """Patrol's Accept takes Scout on the confirm; a confirm that arrived while a loss was
    disputed expired in the mailbox and the robot waited in Accept for good (team-mode chaos
    `--replay 7:27`). Held while its edge is barred, it is taken once the bar lifts; an event
    no barred edge wants still expires."""
    modes = [Mode("Accept"), Mode("Scout", exclusive=True, terminal=True)]
    edges = [Edge("Accept", "Scout", R, priority=1, receive="confirm", name="confirmed")]
    a = Automaton("held", modes, edges)

    def third(seq: int, t_s: float, heard_2_s: float) -> State:
        return State(3, seq, t_s, "Escort", heard=((1, t_s), (2, heard_2_s)))

    e = RoleEngine(a, 1, (1, 2, 3), initial="Accept", lease_s=LEASE_S, mailbox_ttl_s=0.25)
    e.forget_peer(2, dead=False)  # robot 1 lost robot 2; robot 3 still hears it
    e.step(0.0, None, [third(1, 0.0, 0.0)])
    confirm_ = Event(3, 1, 0.1, 1, "confirm")
    other = Event(3, 2, 0.1, 1, "other")
    kinds: list[str] = []
    for k in range(1, 8):  # robot 3 goes on hearing robot 2: the loss stays disputed
        t_s = 0.1 * k
        inbox = [third(k + 1, t_s, t_s), *([confirm_, other] if k == 1 else [])]
        kinds += [ev.kind for ev in e.step(t_s, None, inbox).events]
        assert e.mode == "Accept", t_s
    assert kinds == ["unhandled"] and e.counters["unhandled"] == 1  # "other" only
    out = e.step(0.8, None, [State(2, 1, 0.8, "Follow", heard=((1, 0.7),))])  # the cut heals
    assert e.mode == "Scout" and [t.reason for t in out.transitions] == ["confirmed"]


def test_a_holder_whose_lease_lapsed_takes_no_mail_before_it_steps_down() -> None:
    """A leader paused past its lease woke to the news that the next leader had died (team
    chaos `--replay 13:92`): Lead's own edge took the loss, the lapse then left it in Follow
    with no election due, and nobody led again. The mail now waits for the mode the lapse
    leads to, and is taken there."""
    modes = [Mode("Lead", exclusive=True), Mode("Follow"), Mode("Elect", terminal=True)]
    edges = [
        Edge("Lead", "Follow", R, priority=9, guard=lease_lapsed, name="lapsed"),
        Edge("Lead", "Lead", EdgeKind.SELF, priority=1, receive="peer_lost", name="kept"),
        Edge("Follow", "Elect", R, priority=1, receive="peer_lost", name="elect"),
    ]
    e = RoleEngine(Automaton("woke", modes, edges), 1, (1, 2), initial="Lead", lease_s=LEASE_S)
    e.step(0.0, None, [confirm(2, 1, 0.0, 0.0)])
    e.inject(Event(2, 1, 0.0, 1, "peer_lost"))  # learnt on waking, before its first step
    out = e.step(30.0, None, [])
    assert [(t.t_s, t.reason) for t in out.transitions] == [(0.5, "lapsed")]
    out = e.step(30.1, None, [])
    assert e.mode == "Elect" and [t.reason for t in out.transitions] == ["elect"]
