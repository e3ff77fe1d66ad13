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
a ``go`` makes the leader call ``hold`` (the next term): the others go back to Attach. The
newest term wins: a ``go`` or ``hold`` that overtook an older one makes that one stale.

Two additions to the paper's mechanism: a role once taken is kept for ``settle_s`` before new
roles are weighed (at τ = 0 two robots each one short of a team would otherwise swap teams for
ever); and a robot that finds no place on the rim it can reach, or cannot latch its arm,
within ``place_timeout_s`` resigns and leaves that object be for ``ignore_s``.

*Delivery.* Once the object's centre is in the goal the world retires it (the binding does),
the grasps are released, the object vanishes from sight and the carriers go back to Explore.

*Lost peers* (team mode, and bench runs that kill or pause robots, ``rolecast.sim.world_run``;
a plain bench run never loses one, and none of what follows changes it). Team mode's failure
detector (`agent.process`) tells a robot that a peer died or hung with an injected
``peer_lost`` event whose sender is that peer; every survivor is told within a bounded time.
A lost peer is never recruited or counted again unless it is taken back, and never
arbitrates again: everything it sent that is still unread is dropped unread (the
``from_lost`` self-transitions, tried before any other), and ``note_lost`` takes it out of the
books every role keeps (its bids; its claims in this robot's arbiter table, which frees its
objects for new claims at once; its deferred claims). A robot that was only stopped held its
claims on a lease that ended before its peers could lose it: when it runs again it gives up
all it held (``lapsed``, dated when its lease ended), tells its peers it is ``back``, and
takes part again only once each peer has lost it (if it had not already) and sent it a
``welcome`` (``hear_back``, ``take_back``, ``welcomed``; `agent.tasks.search.lease`). Then the
roles react:

* a robot committed (Approach, Attach) to a lost leader, or carrying with one, is released
  to Explore (``leader_lost``, ``leader_lost_carry``; its arm lets go) remembering the object,
  so it goes back to it and claims it afresh. The object's arbiter has dropped the dead
  leader's claim, so the first claim to reach it takes the lead (most often one of the robots
  that were on the object, being there) and the others join it: the lead passes through the
  arbiter, never by a side agreement, so there is still one leader per object, and the new
  leader offers the object as any leader does. A robot in Claim that was joining the lost
  leader claims the object instead. An arbiter that knows of a loss grants an object only to
  a claimer that sees it (``s`` in the grant): the lost leader may have delivered it just
  before, and its claim, the table's only record of that, is gone;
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
  Claim until the grace is over (``lead_here``, ``join_here``). The object of a lost leader
  is granted again only ``lease_s + handover_s`` after its arbiter learnt of the loss
  (`claims.quiet`): its members let go when they learn of it, a stopped one when its lease
  ends.

*A limited radio* (a robot type's ``comm_range_m``): a fixed arbiter may be out of reach, so
every robot is its own arbiter and a claim is a broadcast to the robots near the object: the
finder listens for ``claim_window_s``, the object's leader or an earlier claimer answers
``taken``, silence makes it the leader (`claims.local_free`); a robot volunteers only to
leaders its recruit can reach, an explorer walks towards a farther offer, and a leader nobody
joins within ``local.LONELY_S`` steps down (``lonely``; `agent.tasks.search.local`).

Reallocations (dashed in the paper's Fig. 12): Explore→Approach, Attach→Approach,
AttachLead→Approach (only with nobody committed; it remembers its object), Approach→AttachLead,
and Approach(j1)→Approach(j2): ``approach_other``, an edge from Approach to its parent
``Committed``, which re-enters Approach with the new object. Utility, f(d) and α:
`agent.tasks.search.flows`. Guards and actions: `agent.tasks.search.claims` (finding and
claiming objects, arbitration, what every role answers), `agent.tasks.search.teamwork`
(recruiting, commitments, carrying) and `agent.tasks.search.lease` (lapsed claims, rejoining).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

from agent.automaton.model import (
    Automaton,
    Edge,
    EdgeKind,
    Effect,
    Guard,
    Mode,
    Reset,
    Send,
    Value,
    Variable,
    View,
)
from agent.tasks.search.claims import (
    NONE,
    PEER_LOST,
    answer_claim,
    answer_deferred,
    arbitrate,
    claim_over,
    clear_vol,
    decline,
    decline_ok,
    defer_claim,
    deferred_due,
    drop_granted,
    forget,
    forget_due,
    found_free,
    found_other,
    from_lost,
    give_up,
    granted_ok,
    hear_offer,
    may_arbitrate,
    note_lost,
    register,
    release,
    resign_stale,
    resuming,
    send_claim,
    send_claim_msg,
    send_deferred,
    send_join,
    send_lost,
    send_taken,
    send_volunteer,
    start_claim,
    taken,
    turn,
    turn_due,
    unclaim_stale,
    unregistered,
)
from agent.tasks.search.flows import (
    APPROACH,
    ATTACH,
    CLAIM,
    EXPLORE,
    LEAD,
    TRANSPORT,
    approach_flow,
    attach_flow,
    claim_flow,
    explore_flow,
    transport_flow,
)
from agent.tasks.search.lease import (
    admit,
    admit_due,
    hear_back,
    lapse,
    send_back,
    send_welcome,
    welcomed,
)
from agent.tasks.search.local import lonely, step_down
from agent.tasks.search.teamwork import (
    abort,
    attached_ok,
    better_free,
    better_remote,
    bid,
    bid_refused,
    cannot_latch,
    carrier_lost,
    claim_better,
    claim_here_free,
    claim_here_taken,
    count_attached,
    delivered,
    drop,
    drop_lost,
    free,
    go,
    go_ok,
    halt,
    held,
    hire,
    hire_due,
    hold_ok,
    join_here,
    lead_delivered,
    lead_granted,
    lead_here,
    lead_local,
    leader_lost,
    leave_lead,
    member_lost,
    newer_term,
    no_room,
    offer,
    offer_due,
    offered,
    quit_object,
    recruit_ok,
    release_lost,
    report,
    report_due,
    reported,
    resign_ok,
    resign_prev,
    send_hire,
    send_team,
    send_unclaim,
    start_carry,
    start_transport,
    take_recruit,
    target_sensed,
    team_ready,
    volunteer_ok,
    watch,
    watch_due,
)
from wire.body import NO_OBJECT

NAME = "search"
SEARCH = "Search"
COMMITTED = "Committed"
A, R, S = EdgeKind.ALLOCATION, EdgeKind.REALLOCATION, EdgeKind.SELF


def _not(pred: Guard) -> Guard:
    """The guard that holds when `pred` does not (a stale handler's)."""

    def guard(view: View) -> bool:
        return not pred(view)

    return guard


def _enter(name: str) -> Callable[[View], Effect]:
    def action(view: View) -> Effect:
        return Effect({"role": name, "role_t": view.now_s})

    return action


# -- the edges -----------------------------------------------------------------------------------
# A table per source mode (Search's in two), one row per edge; build() lists them in this order,
# which is the automaton's edge list. A row holds Edge's fields after the source, in Edge's
# order: target, k (the kind: A allocation, R reallocation, S self-transition), priority (the
# edges out of a mode are tried highest first), guard, the message received, reset, send and
# name; its emits are those of its send (EMITS). Search's rows are its self-transitions (target
# Search, kind S), so they start at the priority.

Row = tuple[str, EdgeKind, int, Guard | None, str | None, Reset | None, Send | None, str]
Loop = tuple[int, Guard | None, str | None, Reset | None, Send | None, str]

SEND_GO, SEND_HOLD = send_team("go"), send_team("hold")

# What each send sends: the emits of every edge with that send.
EMITS: Mapping[Send, tuple[str, ...]] = {
    send_volunteer: ("volunteer",),
    answer_claim: ("granted", "taken"),
    send_taken: ("volunteer", "claim"),
    decline: ("decline",),
    resign_stale: ("resign",),
    unclaim_stale: ("unclaim",),
    send_deferred: ("granted", "taken"),
    send_lost: ("reclaim", "claim"),
    send_claim: ("claim", "volunteer"),
    send_join: ("volunteer",),
    SEND_GO: ("go",),
    send_unclaim: ("unclaim",),
    send_hire: ("recruit", "decline", "offer"),
    offer: ("offer",),
    bid_refused: ("decline",),
    resign_prev: ("resign",),
    send_claim_msg: ("claim",),
    report: ("attached",),
    SEND_HOLD: ("hold",),
    send_back: ("back",),
    send_welcome: ("welcome",),
}

# Every message the task receives: one from a lost peer is dropped unread.
MESSAGES = ("offer", "claim", "unclaim", "taken", "volunteer", "recruit", "granted", "decline",
            "resign", "attached", "go", "hold", "reclaim")  # fmt: skip

# Every role: the messages any role must answer, and the stale ones no role takes.
EVERY_ROLE: tuple[Loop, ...] = (
   # prio guard               receive      reset       send            name
    (20, None,               "offer",     hear_offer, send_volunteer, "hear_offer"),
    (21, may_arbitrate,      "claim",     arbitrate,  answer_claim,   "arbitrate"),
    (22, None,               "unclaim",   release,    None,           "release_claim"),
    (23, None,               "taken",     taken,      send_taken,     "claim_taken"),
    (24, _not(volunteer_ok), "volunteer", None,       decline,        "stale_volunteer"),
    (25, _not(recruit_ok),   "recruit",   None,       resign_stale,   "stale_recruit"),
    (26, _not(granted_ok),   "granted",   drop_granted, unclaim_stale, "stale_granted"),
    (27, _not(decline_ok),   "decline",   clear_vol,  None,           "stale_decline"),
    (28, _not(resign_ok),    "resign",    None,       None,           "stale_resign"),
    (29, _not(attached_ok),  "attached",  None,       None,           "stale_attached"),
    (30, _not(go_ok),        "go",        newer_term, None,           "stale_go"),
    (31, _not(hold_ok),      "hold",      newer_term, None,           "stale_hold"),
)  # fmt: skip

# Every role: forget a lost peer, drop its messages (one edge per message), arbitrate for it.
LOST_PEERS: tuple[Loop, ...] = (
   # prio guard                receive    reset            send           name
    (32, _not(may_arbitrate), "claim",   defer_claim,     None,          "defer_claim"),
    (33, None,                "reclaim", register,        None,          "register"),
    (34, deferred_due,        None,      answer_deferred, send_deferred, "answer_deferred"),
    (35, None,                PEER_LOST, note_lost,       send_lost,     "peer_lost"),
    (36, None,                "back",    hear_back,       send_lost,     "hear_back"),
    (37, admit_due,           None,      admit,           send_welcome,  "take_back"),
    (38, None,                "welcome", welcomed,        None,          "welcomed"),
    *((40 + i, from_lost, m, None, None, f"from_lost_{m}") for i, m in enumerate(MESSAGES)),
)  # fmt: skip

# Every role: a robot not stepped for longer than its lease gives up all it held (lease.py),
# and so does a leader its new arbiter has not heard from in time (`claims.unregistered`).
FROM_SEARCH: tuple[Row, ...] = (
   # target    k  prio guard         receive reset  send       name
    (EXPLORE,  A, 60,  resuming,     None,   lapse, send_back, "lapsed"),
    (EXPLORE,  A, 59,  unregistered, None,   lapse, send_back, "unregistered"),
)  # fmt: skip

FROM_EXPLORE: tuple[Row, ...] = (
   # target    k  prio guard        receive    reset         send        name
    (APPROACH, R, 5,   recruit_ok,  "recruit", take_recruit, None,       "recruited"),
    (LEAD,     A, 4,   found_free,  None,      lead_local,   None,       "found_free"),
    (CLAIM,    A, 3,   found_other, None,      start_claim,  send_claim, "found"),
    (EXPLORE,  S, 2,   forget_due,  None,      forget,       None,       "forget"),
    (EXPLORE,  S, 1,   turn_due,    None,      turn,         None,       "turn"),
)  # fmt: skip

FROM_CLAIM: tuple[Row, ...] = (
   # target    k  prio guard             receive    reset         send       name
    (LEAD,     A, 7,   claim_here_free,  None,      lead_here,    None,      "lead_here"),
    (CLAIM,    S, 6,   claim_here_taken, None,      join_here,    send_join, "join_here"),
    (LEAD,     A, 5,   granted_ok,       "granted", lead_granted, None,      "granted"),
    (APPROACH, A, 4,   recruit_ok,       "recruit", take_recruit, None,      "joined"),
    (EXPLORE,  A, 3,   decline_ok,       "decline", give_up,      None,      "refused"),
    (EXPLORE,  A, 2,   claim_over,       None,      give_up,      None,      "gave_up"),
)  # fmt: skip

FROM_LEAD: tuple[Row, ...] = (
   # target     k  prio guard         receive      reset            send          name
    (EXPLORE,   A, 13,  lead_delivered, None,      free,            None,         "lead_delivered"),
    (LEAD,      S, 7,   member_lost,  None,        drop_lost,       None,         "member_lost"),
    (TRANSPORT, A, 6,   team_ready,   None,        start_transport, SEND_GO,      "carry"),
    (APPROACH,  R, 5,   recruit_ok,   "recruit",   leave_lead,      send_unclaim, "lead_recruited"),
    (LEAD,      S, 4,   hire_due,     None,        hire,            send_hire,    "hire"),
    (LEAD,      S, 3,   offer_due,    None,        offered,         offer,        "offer"),
    (LEAD,      S, 10,  volunteer_ok, "volunteer", bid,             bid_refused,  "bid"),
    (LEAD,      S, 11,  resign_ok,    "resign",    drop,            None,         "resigned"),
    (LEAD,      S, 12,  attached_ok,  "attached",  count_attached,  None,         "attached"),
    (EXPLORE,   A, 2,   lonely,       None,        step_down,       None,         "lonely"),
)  # fmt: skip

FROM_COMMITTED: tuple[Row, ...] = (
   # target   k  prio guard        receive reset         send  name
    (EXPLORE, A, 1,   leader_lost, None,   release_lost, None, "leader_lost"),
)  # fmt: skip

FROM_APPROACH: tuple[Row, ...] = (
   # target     k  prio guard          receive    reset         send            name
    (COMMITTED, R, 10,  recruit_ok,    "recruit", take_recruit, resign_prev,    "approach_other"),
    (LEAD,      R, 6,   granted_ok,    "granted", lead_granted, resign_prev,    "lead_found"),
    (LEAD,      R, 5,   better_free,   None,      lead_local,   resign_prev,    "lead_found_free"),
    (ATTACH,    A, 4,   target_sensed, None,      None,         None,           "sensed"),
    (APPROACH,  S, 2,   better_remote, None,      claim_better, send_claim_msg, "try_lead"),
)  # fmt: skip

FROM_ATTACH: tuple[Row, ...] = (
   # target     k  prio guard       receive    reset         send         name
    (TRANSPORT, A, 6,   go_ok,      "go",      go,           None,        "go"),
    (APPROACH,  R, 5,   recruit_ok, "recruit", take_recruit, resign_prev, "attach_recruited"),
    (ATTACH,    S, 3,   report_due, None,      reported,     report,      "report"),
    (EXPLORE,   A, 2,   no_room,    None,      quit_object,  resign_prev, "no_room"),
)  # fmt: skip

FROM_TRANSPORT: tuple[Row, ...] = (
   # target     k  prio guard         receive   reset         send         name
    (EXPLORE,   A, 6,   delivered,    None,     free,         None,        "delivered"),
    (LEAD,      A, 5,   resign_ok,    "resign", abort,        SEND_HOLD,   "abort"),
    (ATTACH,    A, 4,   hold_ok,      "hold",   held,         None,        "hold"),
    (TRANSPORT, S, 3,   watch_due,    None,     watch,        None,        "watch"),
    (EXPLORE,   A, 2,   cannot_latch, None,     quit_object,  resign_prev, "cannot_latch"),
    (LEAD,      A, 1,   carrier_lost, None,     halt,         SEND_HOLD,   "carrier_lost"),
    (EXPLORE,   A, 0,   leader_lost,  None,     release_lost, None,        "leader_lost_carry"),
)  # fmt: skip


def build() -> Automaton:
    """The search-and-transport automaton: paper Figure 12, with Claim for arbitration."""
    modes = [
        Mode(SEARCH, initial=EXPLORE, doc="every role; hears offers, arbitrates claims"),
        Mode(EXPLORE, explore_flow, parent=SEARCH, on_entry=_enter(EXPLORE), doc="wander"),
        Mode(CLAIM, claim_flow, parent=SEARCH, on_entry=_enter(CLAIM), doc="found one"),
        Mode(LEAD, attach_flow, parent=SEARCH, on_entry=_enter(LEAD), doc="recruit"),
        Mode(COMMITTED, parent=SEARCH, initial=APPROACH, doc="committed to a leader"),
        Mode(APPROACH, approach_flow, parent=COMMITTED, on_entry=_enter(APPROACH), doc="go"),
        Mode(ATTACH, attach_flow, parent=COMMITTED, on_entry=_enter(ATTACH), doc="wait"),
        Mode(TRANSPORT, transport_flow, parent=SEARCH, on_entry=start_carry, doc="carry"),
    ]
    edges = [
        *_loops(SEARCH, EVERY_ROLE),
        *_loops(SEARCH, LOST_PEERS),
        *_edges(SEARCH, FROM_SEARCH),
        *_edges(EXPLORE, FROM_EXPLORE),
        *_edges(CLAIM, FROM_CLAIM),
        *_edges(LEAD, FROM_LEAD),
        *_edges(COMMITTED, FROM_COMMITTED),
        *_edges(APPROACH, FROM_APPROACH),
        *_edges(ATTACH, FROM_ATTACH),
        *_edges(TRANSPORT, FROM_TRANSPORT),
    ]
    return Automaton(NAME, modes, edges, _variables(), SEARCH, __doc__ or "")


def _loops(mode: str, rows: Sequence[Loop]) -> list[Edge]:
    """The self-transitions of `mode`, one per row."""
    return [_edge(mode, mode, S, *row) for row in rows]


def _edges(source: str, rows: Sequence[Row]) -> list[Edge]:
    """The edges out of `source`, one per row."""
    return [_edge(source, *row) for row in rows]


def _edge(
    source: str,
    target: str,
    kind: EdgeKind,
    priority: int,
    guard: Guard | None,
    receive: str | None,
    reset: Reset | None,
    send: Send | None,
    name: str,
) -> Edge:
    """One edge of a table: Edge's fields in order, its emits those of its send."""
    emits = EMITS[send] if send is not None else ()
    return Edge(
        source,
        target,
        kind,
        priority=priority,
        guard=guard,
        receive=receive,
        reset=reset,
        send=send,
        emits=emits,
        name=name,
    )


def _variables() -> list[Variable]:
    """The variables. Each keeps the type of its initial value: the guards and flows read them
    with View.int_var, float_var and tuple_var, which cast and never check."""
    ids = ["obj", "leader", "vol_obj", "vol_leader", "claim_obj", "mem_obj", "prev_obj"]
    floats = ["ox", "oy", "ov", "claim_x", "claim_y", "claim_v", "mem_x", "mem_y", "vol_mu"]
    floats += ["heading", "turn_t", "carry_x", "carry_y", "carry_t", "detour_until", "role_t"]
    floats += ["pause_until"]
    counts = ["ok", "missing", "claim_k", "claim_term", "lead_term", "prev_term", "go_term"]
    counts += ["detour", "detours", "pauses"]
    tables = ["committed", "attached", "bids", "hired", "rejected", "claims", "ignore"]
    tables += ["lost", "deferred", "answers", "epochs", "rejoining", "awaiting", "quiet"]
    tables += ["reclaim"]
    times = ["offer_t", "bid_due", "vol_t", "claim_t", "grace_until", "back_t"]
    return [
        Variable("role", EXPLORE),
        Variable("reported", False),
        Variable("out", False),
        Variable("newly_lost", False),
        Variable("lapse_t", -1.0),  # when the latest lapse began; negative: never (mirrored)
        Variable("prev_leader", NO_OBJECT),
        *(Variable(n, NO_OBJECT) for n in ids),
        *(Variable(n, 0.0) for n in floats),
        *(Variable(n, 0) for n in counts),
        *(Variable(n, ()) for n in tables),
        *(Variable(n, NONE) for n in times),
    ]


def initial_mode(
    robot: int, team: Sequence[int], params: Mapping[str, Any]
) -> tuple[str, Mapping[str, Value]]:
    """Every robot starts exploring, each on its own heading (golden-angle spread by id)."""
    return EXPLORE, {"heading": (robot * 2.399963) % (2 * math.pi)}
