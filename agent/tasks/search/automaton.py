"""Cooperative search and transportation (paper §6): Explore, AttachLead, Attach, Approach,
Transport, with the allocations and reallocations of the paper's Figure 12.

Theory of operation
-------------------
All roles are sub-modes of ``Search``, whose self-transitions handle the messages every role
must answer (an offer is heard in any role; every robot arbitrates claims). A role's own
handlers and its mode-changing edges take the rest; each ``stale_*`` handler's guard is the
exact complement of the role-specific handlers of that message, so it never swallows a message
a mode-changing edge needs (phase 3 of a step runs receive-self-transitions before phase 4),
and no message lingers in a mailbox.

*Claims.* A robot that finds an object it does not ignore asks the object's arbiter (the team
member ``team[id % n]``; itself, when it is the arbiter) for it, reliably, and waits in
``Claim`` closing in on it. ``granted`` makes it the object's AttachLead; ``taken`` names the
leader, to whom it volunteers at once (finding an object is an allocation: no threshold). So an
object has at most one leader at a time, whatever the losses. A leader that leaves its object
releases the claim (``unclaim``, with the claim's term, so a late release cannot undo a newer
claim), remembers the object and returns to it once back in Explore.

*Recruiting and bidding.* An AttachLead broadcasts an ``offer`` (object, position, k, v, open
slots m) every ``offer_period_s`` while it has open slots, and one last offer with m = 0 once
it fills them. A robot hearing it volunteers (``volunteer``, with its bid μ_new) when μ_new −
μ_cur > τ, with at most one volunteer outstanding. ``bid_window_s`` after the first bid the
leader recruits the highest bids (``recruit``, reliable) for its open slots and declines the
rest. A robot that still stands by that volunteer and may leave its role takes the recruit;
any other answers ``resign``, and the leader frees the slot. The leader counts a slot from the
moment it recruits, which is what keeps an object from being committed beyond its need.

*Commitments.* Approach and Attach (the composite ``Committed``) are commitments to the
leader. A committed robot that reallocates (to another object's Approach, or to lead an object
it found) sends ``resign`` (reliable). A robot in Attach waits at a free place on the rim and
reports ``attached``; with k − 1 reports and its own place, the leader sends ``go`` (reliable,
with a term) and all switch to Transport, latch their arms and pull. A resignation that crosses
a ``go`` makes the leader call ``hold`` (the next term): the others go back to Attach.

Two additions to the paper's mechanism: a role once taken is kept for ``settle_s`` before new
roles are weighed (at τ = 0 two robots each one short of a team would otherwise swap teams for
ever); and a robot that finds no place on the rim it can reach, or cannot latch its arm,
within ``place_timeout_s`` resigns and leaves that object be for ``ignore_s``.

*Delivery.* Once the object's centre is in the goal the world retires it (the binding does),
the grasps are released, the object vanishes from sight and the carriers go back to Explore.

*Lost peers* (team mode, and bench runs that kill robots, ``rolecast.sim.world_run``; a plain
bench run never loses one, and none of what follows changes it). Team mode's failure detector
(`agent.process`) tells a robot that a peer died or hung with an injected ``peer_lost`` event
whose sender is that peer; every survivor is told within a bounded time. A lost peer stays
lost for the run (crash-stop: a process that comes back is not readmitted) and is never
recruited or counted again: everything it sent that is still unread is dropped unread (the
``from_lost`` self-transitions, tried before any other), and ``note_lost`` takes it out of
the books every role keeps (its bids; its claims in this robot's arbiter table, which frees
its objects for new claims at once; its deferred claims). Then the roles react:

* a robot committed (Approach, Attach) to a lost leader, or carrying with one, is released
  to Explore (``leader_lost``, ``leader_lost_carry``; its arm lets go) remembering the object,
  so it goes back to it and claims it afresh. The object's arbiter has dropped the dead
  leader's claim, so the first claim to reach it takes the lead (most often one of the robots
  that were on the object, being there) and the others join it: the lead passes through the
  arbiter, never by a side agreement, so there is still one leader per object, and the new
  leader offers the object as any leader does. A robot in Claim that was joining the lost
  leader claims the object instead;
* a leader that counts a lost robot frees its slot and offers it again at once
  (``member_lost``); a carrying leader that loses a carrier goes back to AttachLead with the
  next go/hold term and tells the others ``hold`` (``carrier_lost``: the object cannot move
  with fewer than k pullers), so they wait in Attach until the leader has recruited again;
* *arbiter failover*: the arbiter of object j is the first of ``team[j % n]``,
  ``team[j % n + 1]``, … (cyclically, in team order) that the robot does not know lost, so
  the survivors agree on it as soon as each has been told of the same losses, and objects
  whose arbiter lives keep it. The lost arbiter's table is gone with it, so the new one
  rebuilds it: every leader whose object's arbiter was the lost peer re-registers its claim
  with the new arbiter (``reclaim``, reliable, with its lead term so that its later
  ``unclaim`` matches; a leader that is the new arbiter records itself), and a pending claim
  the lost arbiter was to answer is sent again to the new one. For ``handover_s`` after
  learning of the loss, the new arbiter records re-registrations but grants no new claim on
  an object it took over: it defers the claim (``defer_claim``) and answers the deferred
  claims, first come first served against its rebuilt table, once the grace is over
  (``answer_deferred``). A claim from a robot that knows of a loss this arbiter has not yet
  heard of is deferred the same way (this robot is not yet the arbiter, in its own view), and
  a ``taken`` naming a lost leader (an arbiter that has not yet heard of the loss) is
  answered by claiming again. So two leaders are never granted one object as long as
  ``handover_s`` outlasts the spread of the survivors' detection times (about the heartbeat
  deadline) plus a few retransmissions; a claim a robot would have to send itself waits in
  Claim until the grace is over (``lead_here``, ``join_here``).

Reallocations (dashed in the paper's Fig. 12): Explore→Approach, Attach→Approach,
AttachLead→Approach (only with nobody committed; it remembers its object), Approach→AttachLead,
and Approach(j1)→Approach(j2): ``approach_other``, an edge from Approach to its parent
``Committed``, which re-enters Approach with the new object. Utility, f(d) and α:
`agent.tasks.search.flows`. Guards and actions: `agent.tasks.search.claims` (claims, discovery,
offers) and `agent.tasks.search.team` (leading, commitments, carrying).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

from agent.automaton.model import Automaton, Edge, EdgeKind, Effect, Mode, Value, Variable, View
from agent.tasks.search import claims as c
from agent.tasks.search import flows as f
from agent.tasks.search import team as t
from agent.tasks.search.flows import APPROACH, ATTACH, CLAIM, EXPLORE, LEAD, TRANSPORT
from wire.body import NO_OBJECT

NAME = "search"
SEARCH = "Search"
COMMITTED = "Committed"
A, R, S = EdgeKind.ALLOCATION, EdgeKind.REALLOCATION, EdgeKind.SELF


def _not(pred: Callable[[View], bool]) -> Callable[[View], bool]:
    def guard(view: View) -> bool:
        return not pred(view)

    return guard


def _enter(name: str) -> Callable[[View], Effect]:
    def action(view: View) -> Effect:
        return Effect({"role": name, "role_t": view.now_s})

    return action


def build() -> Automaton:
    """The search-and-transport automaton: paper Figure 12, with Claim for arbitration."""
    modes = [
        Mode(SEARCH, initial=EXPLORE, doc="every role; hears offers, arbitrates claims"),
        Mode(EXPLORE, f.explore_flow, parent=SEARCH, on_entry=_enter(EXPLORE), doc="wander"),
        Mode(CLAIM, f.claim_flow, parent=SEARCH, on_entry=_enter(CLAIM), doc="found one"),
        Mode(LEAD, f.attach_flow, parent=SEARCH, on_entry=_enter(LEAD), doc="recruit"),
        Mode(COMMITTED, parent=SEARCH, initial=APPROACH, doc="committed to a leader"),
        Mode(APPROACH, f.approach_flow, parent=COMMITTED, on_entry=_enter(APPROACH), doc="go"),
        Mode(ATTACH, f.attach_flow, parent=COMMITTED, on_entry=_enter(ATTACH), doc="wait"),
        Mode(TRANSPORT, f.transport_flow, parent=SEARCH, on_entry=t.start_carry, doc="carry"),
    ]
    edges = [*_every_role(), *_explore_claim(), *_lead(), *_committed(), *_transport()]
    return Automaton(NAME, modes, edges, _variables(), SEARCH, __doc__ or "")


def _every_role() -> list[Edge]:
    s = SEARCH
    return [
        Edge(s, s, S, priority=20, guard=None, receive="offer", reset=c.hear_offer, send=c.send_volunteer, emits=("volunteer",), name="hear_offer"),
        Edge(s, s, S, priority=21, guard=c.may_arbitrate, receive="claim", reset=c.arbitrate, send=c.answer_claim, emits=("granted", "taken"), name="arbitrate"),
        Edge(s, s, S, priority=22, guard=None, receive="unclaim", reset=c.release, name="release_claim"),
        Edge(s, s, S, priority=23, guard=None, receive="taken", reset=c.taken, send=c.send_taken, emits=("volunteer", "claim"), name="claim_taken"),
        Edge(s, s, S, priority=24, guard=_not(t.volunteer_ok), receive="volunteer", send=c.decline, emits=("decline",), name="stale_volunteer"),
        Edge(s, s, S, priority=25, guard=_not(t.recruit_ok), receive="recruit", send=c.resign_stale, emits=("resign",), name="stale_recruit"),
        Edge(s, s, S, priority=26, guard=_not(c.granted_ok), receive="granted", send=c.unclaim_stale, emits=("unclaim",), name="stale_granted"),
        Edge(s, s, S, priority=27, guard=_not(c.decline_ok), receive="decline", reset=c.clear_vol, name="stale_decline"),
        Edge(s, s, S, priority=28, guard=_not(t.resign_ok), receive="resign", name="stale_resign"),
        Edge(s, s, S, priority=29, guard=_not(t.attached_ok), receive="attached", name="stale_attached"),
        Edge(s, s, S, priority=30, guard=_not(t.go_ok), receive="go", name="stale_go"),
        Edge(s, s, S, priority=31, guard=_not(t.hold_ok), receive="hold", name="stale_hold"),
        *_lost_peers(),
    ]  # fmt: skip


# Every message the task receives: one from a lost peer is dropped unread.
MESSAGES = ("offer", "claim", "unclaim", "taken", "volunteer", "recruit", "granted", "decline",
            "resign", "attached", "go", "hold", "reclaim")  # fmt: skip


def _lost_peers() -> list[Edge]:
    """Every role: forget a lost peer, drop its messages, arbitrate for it (see above)."""
    s = SEARCH
    return [
        Edge(s, s, S, priority=32, guard=_not(c.may_arbitrate), receive="claim", reset=c.defer_claim, name="defer_claim"),
        Edge(s, s, S, priority=33, guard=None, receive="reclaim", reset=c.register, name="register"),
        Edge(s, s, S, priority=34, guard=c.deferred_due, reset=c.answer_deferred, send=c.send_deferred, emits=("granted", "taken"), name="answer_deferred"),
        Edge(s, s, S, priority=35, guard=None, receive=c.PEER_LOST, reset=c.note_lost, send=c.send_lost, emits=("reclaim", "claim"), name="peer_lost"),
        *(Edge(s, s, S, priority=40 + i, guard=c.from_lost, receive=m, name=f"from_lost_{m}")
          for i, m in enumerate(MESSAGES)),
    ]  # fmt: skip


def _explore_claim() -> list[Edge]:
    return [
        Edge(EXPLORE, APPROACH, R, priority=5, guard=t.recruit_ok, receive="recruit", reset=t.take_recruit, name="recruited"),
        Edge(EXPLORE, LEAD, A, priority=4, guard=c.found_free, reset=t.lead_local, name="found_free"),
        Edge(EXPLORE, CLAIM, A, priority=3, guard=c.found_other, reset=c.start_claim, send=c.send_claim, emits=("claim", "volunteer"), name="found"),
        Edge(EXPLORE, EXPLORE, S, priority=2, guard=c.forget_due, reset=c.forget, name="forget"),
        Edge(EXPLORE, EXPLORE, S, priority=1, guard=c.turn_due, reset=c.turn, name="turn"),
        Edge(CLAIM, LEAD, A, priority=7, guard=t.claim_here_free, reset=t.lead_here, name="lead_here"),
        Edge(CLAIM, CLAIM, S, priority=6, guard=t.claim_here_taken, reset=t.join_here, send=c.send_join, emits=("volunteer",), name="join_here"),
        Edge(CLAIM, LEAD, A, priority=5, guard=c.granted_ok, receive="granted", reset=t.lead_granted, name="granted"),
        Edge(CLAIM, APPROACH, A, priority=4, guard=t.recruit_ok, receive="recruit", reset=t.take_recruit, name="joined"),
        Edge(CLAIM, EXPLORE, A, priority=3, guard=c.decline_ok, receive="decline", reset=c.give_up, name="refused"),
        Edge(CLAIM, EXPLORE, A, priority=2, guard=c.claim_over, reset=c.give_up, name="gave_up"),
    ]  # fmt: skip


def _lead() -> list[Edge]:
    return [
        Edge(LEAD, LEAD, S, priority=7, guard=t.member_lost, reset=t.drop_lost, name="member_lost"),
        Edge(LEAD, TRANSPORT, A, priority=6, guard=t.team_ready, reset=t.start_transport, send=t.send_team("go"), emits=("go",), name="carry"),
        Edge(LEAD, APPROACH, R, priority=5, guard=t.recruit_ok, receive="recruit", reset=t.leave_lead, send=t.send_unclaim, emits=("unclaim",), name="lead_recruited"),
        Edge(LEAD, LEAD, S, priority=4, guard=t.hire_due, reset=t.hire, send=t.send_hire, emits=("recruit", "decline", "offer"), name="hire"),
        Edge(LEAD, LEAD, S, priority=3, guard=t.offer_due, reset=t.offered, send=t.offer, emits=("offer",), name="offer"),
        Edge(LEAD, LEAD, S, priority=10, guard=t.volunteer_ok, receive="volunteer", reset=t.bid, send=t.bid_refused, emits=("decline",), name="bid"),
        Edge(LEAD, LEAD, S, priority=11, guard=t.resign_ok, receive="resign", reset=t.drop, name="resigned"),
        Edge(LEAD, LEAD, S, priority=12, guard=t.attached_ok, receive="attached", reset=t.count_attached, name="attached"),
    ]  # fmt: skip


def _committed() -> list[Edge]:
    resign = ("resign",)
    return [
        Edge(COMMITTED, EXPLORE, A, priority=1, guard=t.leader_lost, reset=t.release_lost, name="leader_lost"),
        Edge(APPROACH, COMMITTED, R, priority=10, guard=t.recruit_ok, receive="recruit", reset=t.take_recruit, send=t.resign_prev, emits=resign, name="approach_other"),
        Edge(APPROACH, LEAD, R, priority=6, guard=c.granted_ok, receive="granted", reset=t.lead_granted, send=t.resign_prev, emits=resign, name="lead_found"),
        Edge(APPROACH, LEAD, R, priority=5, guard=t.better_free, reset=t.lead_local, send=t.resign_prev, emits=resign, name="lead_found_free"),
        Edge(APPROACH, ATTACH, A, priority=4, guard=t.target_sensed, name="sensed"),
        Edge(APPROACH, APPROACH, S, priority=2, guard=t.better_remote, reset=t.claim_better, send=c.send_claim_msg, emits=("claim",), name="try_lead"),
        Edge(ATTACH, TRANSPORT, A, priority=6, guard=t.go_ok, receive="go", reset=t.go, name="go"),
        Edge(ATTACH, APPROACH, R, priority=5, guard=t.recruit_ok, receive="recruit", reset=t.take_recruit, send=t.resign_prev, emits=resign, name="attach_recruited"),
        Edge(ATTACH, ATTACH, S, priority=3, guard=t.report_due, reset=t.reported, send=t.report, emits=("attached",), name="report"),
        Edge(ATTACH, EXPLORE, A, priority=2, guard=t.no_room, reset=t.quit_object, send=t.resign_prev, emits=resign, name="no_room"),
    ]  # fmt: skip


def _transport() -> list[Edge]:
    return [
        Edge(TRANSPORT, EXPLORE, A, priority=6, guard=t.delivered, reset=t.free, name="delivered"),
        Edge(TRANSPORT, LEAD, A, priority=5, guard=t.resign_ok, receive="resign", reset=t.abort, send=t.send_team("hold"), emits=("hold",), name="abort"),
        Edge(TRANSPORT, ATTACH, A, priority=4, guard=t.hold_ok, receive="hold", reset=t.held, name="hold"),
        Edge(TRANSPORT, TRANSPORT, S, priority=3, guard=t.watch_due, reset=t.watch, name="watch"),
        Edge(TRANSPORT, EXPLORE, A, priority=2, guard=t.cannot_latch, reset=t.quit_object, send=t.resign_prev, emits=("resign",), name="cannot_latch"),
        Edge(TRANSPORT, LEAD, A, priority=1, guard=t.carrier_lost, reset=t.halt, send=t.send_team("hold"), emits=("hold",), name="carrier_lost"),
        Edge(TRANSPORT, EXPLORE, A, priority=0, guard=t.leader_lost, reset=t.release_lost, name="leader_lost_carry"),
    ]  # fmt: skip


def _variables() -> list[Variable]:
    """The variables; their types are fixed here (the accessors of search_flows rely on it)."""
    ids = ["obj", "leader", "vol_obj", "vol_leader", "claim_obj", "mem_obj", "prev_obj"]
    floats = ["ox", "oy", "ov", "claim_x", "claim_y", "claim_v", "mem_x", "mem_y", "vol_mu"]
    floats += ["heading", "turn_t", "carry_x", "carry_y", "carry_t", "detour_until", "role_t"]
    floats += ["pause_until"]
    counts = ["ok", "missing", "claim_k", "claim_term", "lead_term", "prev_term", "go_term"]
    counts += ["detour", "detours", "pauses"]
    tables = ["committed", "attached", "bids", "hired", "rejected", "claims", "ignore"]
    tables += ["lost", "deferred", "answers"]
    times = ["offer_t", "bid_due", "vol_t", "claim_t", "grace_until"]
    return [
        Variable("role", EXPLORE),
        Variable("reported", False),
        Variable("prev_leader", NO_OBJECT),
        *(Variable(n, NO_OBJECT) for n in ids),
        *(Variable(n, 0.0) for n in floats),
        *(Variable(n, 0) for n in counts),
        *(Variable(n, ()) for n in tables),
        *(Variable(n, c.NONE) for n in times),
    ]


def initial_mode(
    robot: int, team: Sequence[int], params: Mapping[str, Any]
) -> tuple[str, Mapping[str, Value]]:
    """Every robot starts exploring, each on its own heading (golden-angle spread by id)."""
    return EXPLORE, {"heading": (robot * 2.399963) % (2 * math.pi)}
