"""Manipulation's reaction to a lost teammate: a new leader when the leader is gone.

Theory of operation
-------------------
Team mode's failure detector (``agent.process``) injects a ``peer_lost`` event whose sender is
the lost robot, and forgets that robot's state estimate. This module adds the edges that react
to it, and nothing else changes in the task:

* The lead is *gone* when no surviving peer's latest broadcast says ``Lead`` or ``Wait`` (a
  robot in Wait may still confirm its offer, so it still holds the lead). A follower (or a
  robot in Accept) that learns of a loss while the lead is gone takes Lead if it is the
  heir the lost robot named as it gave the lead away (its last State, kept in ``view.gone``),
  or, with no such heir surviving, if it has the lowest id among the survivors it knows
  (itself and the peers whose state it still holds), with a term above every term it has
  seen; the others keep (or go back to) Follow. While a
  surviving peer is still Docked (a first leader may yet come of it, `lead_pending`), a loss
  elects nobody at once; the election is then due (``elect_due``) and takes place as soon as
  nobody is pending and still nobody holds the lead (``leader_lost_later``; a leader heard
  meanwhile voids it, ``election_settled``), as it does when the lease barred it on arrival.
* A leader in Wait counts a loss as a pass: with nobody left to answer it returns to Lead.
  It confirmed nobody (a confirm is sent only when leaving Wait for Follow), so it is still
  the only holder, and any accept that arrives later is declined as before. With implicit
  communication nobody answers: only the loss of the named heir brings it back.
* Robots whose views of the survivors differ may both take Lead. A leader that sees another
  robot lead a higher term, or the same term with a lower id, steps down to Follow, so the
  overlap ends within one state broadcast.
* Losses that leave a leader in place are consumed without a transition; a loss while
  docking is noted (``lost``), so the team does not wait for that robot to dock, nor elect
  it first leader.
* Lead is held on a lease (`agent.engine`): a leader whose lease lapses — paused, cut off, or
  no longer hearing most of the team — returns to Follow at once (``lease_lapsed``), names no
  heir, and keeps its term. It takes the lead back (``lease_back``) once its lease runs again
  if no peer leads or waits, and none has a higher term; a higher term seen meanwhile, or
  another robot heard leading, ends that claim (``lapse_superseded``). Entering Lead by any
  edge needs a running lease, so a robot that was declared lost leads again only after every
  robot it hears has heard it back.
"""

from __future__ import annotations

from collections.abc import Mapping

from agent.automaton.model import Edge, EdgeKind, Value, View, lease_lapsed
from agent.tasks.manipulation.flows import ACCEPT, DOCK, DOCKED, FOLLOW, LEAD, WAIT, passing
from wire.messages import State

PEER_LOST = "peer_lost"
HOLDS_LEAD = (LEAD, WAIT)
R, S = EdgeKind.REALLOCATION, EdgeKind.SELF


def _lost(view: View) -> int:
    assert view.msg is not None
    return view.msg.sender


def holds_lead(state: State) -> bool:
    """The peer holds the lead: it leads, waits with an offer outstanding, or its lease on
    Lead lapsed and it has not given up its claim (it takes the lead back when it can)."""
    return state.role in HOLDS_LEAD or state.data.get("lapsed") is True


def lead_gone(view: View) -> bool:
    """No surviving peer holds the lead. The lost robot's state was forgotten with its loss; if
    it is heard again before the loss is handled (an entry into Lead waits while the loss is
    disputed, `agent.engine`), it counts again: a loss it came back from elects nobody beside
    it (team-mode chaos `--replay 7:74`: a cut healed while the successor waited, and the old
    leader's lease came back as the successor took the lead)."""
    return not any(holds_lead(s) for s in view.peers.values())


def docked_distances(view: View) -> dict[int, float]:
    """Each robot known to have docked, with its distance to the goal (``docked_d``: robot,
    distance, robot, distance, ...)."""
    flat = view.tuple_var("docked_d")
    return {int(flat[i]): float(flat[i + 1]) for i in range(0, len(flat), 2)}


def named_heir(view: View) -> int | None:
    """The heir a robot named as it gave the lead away, if the lead was passing to it.

    The latest State of a robot, lost (``view.gone``) or heard, is in Wait or Follow and
    names an heir; no robot this one knows of has a higher term (a later holder's naming, or
    the heir's own lead, would carry one); and the heir survives. The heir may already lead
    unheard: it takes the lead by the arm, and its States may be lost (`--replay 15:852`: a
    resigner killed just after giving the lead; a follower that had heard the naming but
    not the heir's lead elected itself, the lowest survivor, beside the heir). The one that
    named it need not be the robot lost (`--replay 21:8100`: a follower paused past the
    deadline as an implicit hand-over was under way; the lowest survivor, hearing the lead
    gone, elected itself in the tick the heir took the lead). Nor need it be another robot:
    the robot that named the heir counts its own naming, as its peers do from its State (it
    is called here in Follow or Accept, never in Lead). A leader that had confirmed its
    requester, which still waited for the confirm, elected itself on another robot's loss as
    the lowest survivor, while the requester took the lead as the heir named (`25:1320`).
    """
    known = (*view.gone.values(), *view.peers.values())
    named = [
        (s.term, s.role == WAIT, int(s.data.get("heir", -1)))
        for s in known
        if s.role != LEAD and int(s.data.get("heir", -1)) >= 0
    ]
    if view.int_var("heir") >= 0:  # its own naming, as its peers read it in its State
        named.append((view.int_var("term"), False, view.int_var("heir")))
    if not named:
        return None
    last_term, _, heir = max(named, key=lambda n: (n[0], n[1]))
    terms = [view.int_var("term"), *(s.term for s in known)]
    if last_term < max(terms) or (heir != view.robot and heir not in view.peers):
        return None
    return heir


def successor(view: View) -> bool:
    """This robot is the one to take the lead that is gone: the heir the lost robot named
    (`named_heir`), else the lowest id among the survivors it knows of (a rule that needs no
    more knowledge than who survives: robots that missed a teammate's docked report, say
    while it was cut off, would disagree on who is best placed)."""
    heir = named_heir(view)
    if heir is not None:
        return heir == view.robot
    return view.robot <= min(view.peers, default=view.robot)  # the lost one: see `lead_gone`


def _handing_over(view: View) -> bool:
    """This robot gave the lead to a named heir that is not the lost robot (outside a loss:
    that is still heard) and has not yet been heard to lead: the heir is taking over
    (implicitly, by the arm), not the lead gone."""
    heir = view.int_var("heir")
    resigned, seen = bool(view.vars["resigned"]), bool(view.vars["saw_lead"])
    if not resigned or seen or heir < 0 or heir == view.robot:
        return False
    return heir != _lost(view) if view.msg is not None else heir in view.peers


def lead_pending(view: View) -> bool:
    """A surviving peer is still Docked: it may yet take the lead as first leader (it has not
    counted every teammate docked). A loss then elects nobody until it has decided: the
    followers of a first leader still Docked saw the lead gone, and the lowest of them led
    beside it (`--replay 6:1200`)."""
    return any(s.role == DOCKED for s in view.peers.values())


def _elect_me(view: View) -> bool:
    return (
        lead_gone(view) and successor(view) and not _handing_over(view) and not lead_pending(view)
    )


def _elect_other(view: View) -> bool:
    return lead_gone(view) and not successor(view)


def _note_due(view: View) -> Mapping[str, Value]:
    """A loss this robot does not act on now: with the lead gone, the election is due (it
    takes place once nobody is pending, see `_elect_due`)."""
    return {"elect_due": lead_gone(view)}


def _elect_due(view: View) -> bool:
    """A loss found the lead gone and elected nobody (a first leader was pending, or the
    lease barred the entry); still nobody holds the lead, and this robot is the one to take it.
    A loss is one event: acted on only when it arrives, the team stayed leaderless for good
    once the pending first leader became a follower."""
    return bool(view.vars["elect_due"]) and _elect_me(view)


def _due_settled(view: View) -> bool:
    """Someone holds the lead again: an election still due is void."""
    return bool(view.vars["elect_due"]) and not lead_gone(view)


def _settle(view: View) -> Mapping[str, Value]:
    return {"elect_due": False}


def _lead_in_place(view: View) -> bool:
    return not lead_gone(view)


def _not_elect_me(view: View) -> bool:
    return not _elect_me(view)


def _new_term(view: View) -> Mapping[str, Value]:
    seen = max((s.term for s in view.peers.values()), default=0)
    term = max(view.int_var("term"), view.int_var("offered"), seen) + 1
    return {"term": term, "reason": "goal", "prev": -1, "resigned": False, "lapsed": False,
            "elect_due": False}  # fmt: skip


def _outranked(view: View) -> bool:
    """Another robot leads a higher term, or the same term with a lower id."""
    mine = (view.int_var("term"), -view.robot)
    return any(s.role == LEAD and (s.term, -s.sender) > mine for s in view.peers.values())


def _outranking_term(view: View) -> Mapping[str, Value]:
    return {"term": max(s.term for s in view.peers.values() if s.role == LEAD)}


def _taker_lost(view: View) -> bool:
    """Nobody is left to take the lead this robot gives away: with explicit communication the
    loss was the last answer awaited; with implicit, none is awaited and only the named heir
    takes over by the arm, so only the heir's loss ends the wait (any other, counted as a
    pass, would bring this robot back to Lead beside the heir taking over)."""
    if view.params.get("comm") == "implicit" or passing(view):
        return _lost(view) == view.int_var("heir")
    return view.int_var("n_pass") + 1 >= view.int_var("n_offer")


def _lead_again(view: View) -> Mapping[str, Value]:
    """Back in Lead after the taker's loss: passing the lead (``handover = "pass"``), with the
    term it granted, so that the grant, if it still arrives, is stale (`automaton._granted`);
    otherwise with the term it had (it confirmed nobody)."""
    if passing(view):
        return {"term": view.int_var("offered")}
    return {}


def _not_taker_lost(view: View) -> bool:
    return not _taker_lost(view)


def _count_as_pass(view: View) -> Mapping[str, Value]:
    return {"n_pass": view.int_var("n_pass") + 1}


def _lapsed(view: View) -> Mapping[str, Value]:
    return {"lapsed": True, "heir": -1, "lapsed_at_s": min(view.now_s, view.lapsed_s)}


def _lease_back(view: View) -> bool:
    """This robot's lease lapsed while it led; nobody has led since, nor taken a higher term."""
    if not view.vars["lapsed"] or not view.lease_valid:
        return False
    term = view.int_var("term")
    return not any(holds_lead(s) or s.term > term for s in view.peers.values())


def _superseded(view: View) -> bool:
    """A lapsed claim ends once a higher term is seen, or another robot is heard to lead (or
    wait, which only a leader enters) in a state sent since the lapse: the team replaced this
    robot while it was not heard, maybe with a lower term (it elected among those it still
    heard), and when that leader hands the lead on, the old claim must not come back beside
    its heir. A state sent before the lapse tells of no replacement: the lead as it stood then,
    maybe its own predecessor's, lost broadcasts since (chaos ``--replay 27:1308``: a robot
    whose lease lapsed as it took the lead dropped its claim on its predecessor's Lead of a
    lower term, sent before the hand-over, and nobody led again). `_lease_back` still waits
    while any state, however old, says a peer holds the lead."""
    term, since = view.int_var("term"), view.float_var("lapsed_at_s")
    return bool(view.vars["lapsed"]) and any(
        s.term > term or (s.role in HOLDS_LEAD and s.t_s >= since) for s in view.peers.values()
    )


def _claim_dropped(view: View) -> Mapping[str, Value]:
    return {"lapsed": False}


def _note_lost(view: View) -> Mapping[str, Value]:
    return {"lost": (*view.tuple_var("lost"), float(_lost(view)))}


def edges() -> list[Edge]:
    """The failover edges, with priorities that do not clash with the task's own."""
    lost = PEER_LOST
    return [
        Edge(DOCK, DOCK, S, priority=11, receive=lost, reset=_note_lost, name="lost_docking"),
        Edge(DOCKED, DOCKED, S, priority=11, receive=lost, reset=_note_lost,
             name="lost_while_docked"),
        Edge(FOLLOW, LEAD, R, priority=4, guard=_elect_me, receive=lost, reset=_new_term,
             name="leader_lost"),
        Edge(FOLLOW, FOLLOW, S, priority=15, guard=_not_elect_me, receive=lost, reset=_note_due,
             name="peer_lost_follow"),
        Edge(FOLLOW, LEAD, R, priority=-1, guard=_elect_due, reset=_new_term,
             name="leader_lost_later"),
        Edge(FOLLOW, FOLLOW, S, priority=-2, guard=_due_settled, reset=_settle,
             name="election_settled"),
        Edge(ACCEPT, LEAD, R, priority=5, guard=_elect_me, receive=lost, reset=_new_term,
             name="leader_lost_accept"),
        Edge(ACCEPT, FOLLOW, R, priority=4, guard=_elect_other, receive=lost, name="offer_lost"),
        Edge(ACCEPT, ACCEPT, S, priority=11, guard=_lead_in_place, receive=lost,
             name="peer_lost_accept"),
        Edge(LEAD, FOLLOW, R, priority=4, guard=_outranked, reset=_outranking_term,
             name="step_down"),
        Edge(LEAD, LEAD, S, priority=14, receive=lost, name="peer_lost_lead"),
        Edge(WAIT, LEAD, R, priority=4, guard=_taker_lost, receive=lost, reset=_lead_again,
             name="taker_lost"),
        Edge(LEAD, FOLLOW, R, priority=20, guard=lease_lapsed, reset=_lapsed,
             name="lease_lapsed"),
        Edge(FOLLOW, LEAD, R, priority=5, guard=_lease_back, reset=_claim_dropped,
             name="lease_back"),
        Edge(FOLLOW, FOLLOW, S, priority=16, guard=_superseded, reset=_claim_dropped,
             name="lapse_superseded"),
        Edge(WAIT, WAIT, S, priority=13, guard=_not_taker_lost, receive=lost, reset=_count_as_pass,
             name="lost_pass"),
    ]  # fmt: skip
