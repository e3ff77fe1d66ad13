"""Cooperative manipulation (paper §5): Dock, Transport = Lead | Follow | Accept, Wait, Done.

Theory of operation
-------------------
*Docking.* Each robot approaches its grasp point (together, or in turn by id) and grasps the
box; it then announces ``docked`` (reliably, to everyone) with its distance to the goal. Once a
robot knows every teammate docked, the one closest to the goal (lowest id on a tie) is
allocated Lead of term 1 and the others Follow: every robot decides from the same messages, so
they agree.

*Exchange (explicit communication).* Lead is exclusive and carries a term. The leader leaves
Lead for Wait *before* it offers term t+1 (reliably) to one robot or to all; each receiver
answers ``accept`` or ``pass``; the leader confirms the first accept (and declines any later
one), or returns to Lead when every receiver passed (it confirmed nobody, so it is still the
only holder). A robot leads only on the confirm of the term it accepted. An accept of an
offer since settled is declined by whoever it reaches, and a robot in Accept that hears a
newer offer answers that one (someone led since: its own will not be confirmed), so that a
robot back from a pause, its queue full of old offers, does not wait in Accept for good.
Offers are made for three reasons:

* ``request`` — a follower senses an obstacle on its own path outside the leader's sensing and
  requests the lead; the leader offers it to the requester, which avoids the obstacle and then
* ``return`` — hands the lead back to the robot it took it from;
* ``resign`` — a unicycle leader whose plan needs a turn tighter than its turning radius offers
  the lead to all; the robot furthest back (the same for everyone) accepts, backs the
  formation up for ``backup_s``, then returns the lead.

*Exchange by passing* (``handover = "pass"``, the paper's §5.1). The leader leaves Lead for
Wait and sends one ``grant`` of term t+1 (reliably) to the robot it hands the lead to: the
requester, the robot it took the lead from, or, resigning, the robot furthest back (the one
that would accept an offer to all). That robot leads on the grant if no robot it knows holds a
term as new, nor the lead (but for the sender); otherwise it refuses it with a ``pass``. The
leader follows once a peer is heard with the granted term; refused, it leads on, or follows a
newer leader. A leader whose heir is lost leads again with the granted term, so that a grant
still in flight finds its term taken (`failover`).

*Implicit communication.* No exchange message at all: the resigning leader enters Wait and
moves backwards for ``back_s``; a follower whose arm feels the box pushed back takes the lead
(backing up if the other resigned, else resuming towards the goal). A robot that just gave the
lead ignores its arm for ``implicit_cooldown_s``, longer than the backup, so the lead passes
one way at a time.

*The tables.* ``build`` declares the modes and ``_edges`` the edges, one row per edge, grouped
by source mode (the names of the modes are `agent.tasks.manipulation.flows`'s constants). The
engine tries the edges of the active modes outer mode first, then by priority, highest first;
no two edges out of one mode share a priority. Lead and Follow consume late exchange messages
alike (``_late_messages``); the edges that react to a lost robot are
`agent.tasks.manipulation.failover`'s.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

from agent.automaton.model import (
    Action,
    Automaton,
    Edge,
    EdgeKind,
    Effect,
    Guard,
    Mode,
    Outgoing,
    Send,
    Value,
    Variable,
    VarKind,
    View,
    timer,
)
from agent.tasks.manipulation import arm
from agent.tasks.manipulation import failover as manip_failover
from agent.tasks.manipulation import flows as f
from agent.tasks.manipulation.flows import (
    ACCEPT,
    DOCK,
    DOCKED,
    DONE,
    FOLLOW,
    LEAD,
    TRANSPORT,
    WAIT,
)
from wire.messages import BROADCAST, Scalar, State

NAME = "manipulation"
A, R, X, S = EdgeKind.ALLOCATION, EdgeKind.REALLOCATION, EdgeKind.EXCHANGE, EdgeKind.SELF
EXCHANGE_MESSAGES = ("request", "offer", "accept", "pass", "confirm", "decline", "grant")


def _msg_term(view: View) -> int:
    assert view.msg is not None
    return view.msg.term


def _sender(view: View) -> int:
    assert view.msg is not None
    return view.msg.sender


def _explicit(view: View) -> bool:
    return bool(f.p(view, "comm") != "implicit")


def _others(view: View) -> int:
    """How many teammates this robot has."""
    return len(f.p(view, "team")) - 1


def _reply(name: str) -> Send:
    """Answer the received message's sender, reliably, with that message's term."""

    def send(view: View) -> list[Outgoing]:
        return [Outgoing(name, _sender(view), _msg_term(view), reliable=True)]

    return send


# -- docking -----------------------------------------------------------------------------------


def _distance_to_goal(view: View) -> float:
    x, y = f.p(view, "dock_xy")[view.robot]
    gx, gy = f.goal_center(view)
    return math.hypot(gx - x, gy - y)


def _announce_docked(view: View) -> list[Outgoing]:
    return [Outgoing("docked", BROADCAST, data={"d": _distance_to_goal(view)}, reliable=True)]


def _count_docked(view: View) -> Mapping[str, Value]:
    assert view.msg is not None
    d = float(view.msg.data.get("d", math.inf))
    assign: dict[str, Value] = {"n_docked": view.int_var("n_docked") + 1}
    assign.update(_better(view, view.msg.sender, d))
    return {**assign, "docked_d": _with_distance(view, view.msg.sender, d)}


def _with_distance(view: View, robot: int, d: float) -> Value:
    """``docked_d`` (flat: robot, distance, robot, distance, ...) with (robot, d) added."""
    return (*view.tuple_var("docked_d"), float(robot), d)


def _docked(view: View) -> list[tuple[int, float]]:
    """(robot, distance to the goal) of each robot known to have docked."""
    return list(manip_failover.docked_distances(view).items())


def _lost_ids(view: View) -> set[int]:
    return {int(r) for r in view.tuple_var("lost")}


def _better(view: View, robot: int, d: float) -> dict[str, Value]:
    best, best_d = view.int_var("best"), view.float_var("best_d")
    if best < 0 or (d, robot) < (best_d, best):
        return {"best": robot, "best_d": d}
    return {}


def _self_docked(view: View) -> Mapping[str, Value]:
    d = _distance_to_goal(view)
    return {**_better(view, view.robot, d), "docked_d": _with_distance(view, view.robot, d)}


def _all_docked(view: View) -> bool:
    """Every teammate has docked, or was lost before it did and is still not heard (it will
    never say so)."""
    docked = {r for r, _ in _docked(view)}
    gone = [r for r in _lost_ids(view) if r not in docked and r not in view.peers]
    return view.int_var("n_docked") + len(gone) >= _others(view)


def _first(view: View) -> int:
    """The robot closest to the goal (lowest id on a tie) among those docked, but for one
    lost and not heard since (a robot only paused is heard again, and counts again): then the
    lowest id among the docked robots still heard, the rule by which the followers of a first
    leader lost at once replace it (`failover`), so that both elect the same robot."""
    best = view.int_var("best")
    if best == view.robot or best in view.peers or best not in _lost_ids(view):
        return best
    live = [r for r, _ in _docked(view) if r == view.robot or r in view.peers]
    return min(live) if live else view.robot


def _elected(view: View) -> bool:
    return _all_docked(view) and f.holding(view) and _first(view) == view.robot and not _led(view)


def _not_elected(view: View) -> bool:
    return _all_docked(view) and f.holding(view) and (_first(view) != view.robot or _led(view))


def _led(view: View) -> bool:
    """A peer already holds the lead (it was elected while this robot was not heard)."""
    return any(manip_failover.holds_lead(s) for s in view.peers.values())


def _first_leader(view: View) -> Mapping[str, Value]:
    return {"term": 1, "reason": "goal"}


def _first_follower(view: View) -> Mapping[str, Value]:
    return {"term": 1, "push_v": f.push_to_goal(view)}


# -- lead side of an exchange ------------------------------------------------------------------


def _offer(view: View, reason: str, dest: int) -> list[Outgoing]:
    """Offer term t+1 to `dest` (explicit communication only): why, and the leader's heading.
    Passing (``handover = "pass"``) it is a grant of the lead to one robot instead: to the
    heir this robot named when it is offered to all."""
    if not _explicit(view):
        return []
    term = view.int_var("term") + 1
    theta = f.obs_of(view).pose[2]
    data: dict[str, Scalar] = {"reason": reason, "hx": math.cos(theta), "hy": math.sin(theta)}
    if f.passing(view):
        return [Outgoing("grant", view.int_var("heir"), term, data, reliable=True)]
    return [Outgoing("offer", dest, term, data, reliable=True)]


def _offer_requester(view: View) -> list[Outgoing]:
    return _offer(view, "request", _sender(view))


def _offer_prev(view: View) -> list[Outgoing]:
    return _offer(view, "return", view.int_var("prev"))


def _offer_all(view: View) -> list[Outgoing]:
    return _offer(view, "resign", BROADCAST)


def _offered(view: View, n_offer: int) -> dict[str, Value]:
    return {"offered": view.int_var("term") + 1, "n_offer": n_offer, "n_pass": 0}


def _offered_one(view: View) -> Mapping[str, Value]:
    return {**_offered(view, 1), "heir": _sender(view), "heir_for": "request"}


def _grant_delivered(view: View) -> bool:
    """A peer is heard with the granted term or a later one: the heir took the grant (only
    it can take that term; later ones descend from it), or the team moved on without this
    robot, which was not heard (an election's term).

    Not the grant's ack: the ack says the grant arrived, not that it was taken (an heir that
    finds it stale refuses it with a ``pass``, `_granted`); gone to Follow on the ack, the
    leader left a team that nobody led (chaos seed 17, run 74, with the pass hand-over). Nor
    the heir in Lead only: cut off as the heir passed the lead on, the robot waited on for good
    and held up the next hand-over (run 343)."""
    return f.passing(view) and _peer_term(view) >= view.int_var("offered")


def _grant_done(view: View) -> Mapping[str, Value]:
    return {"term": view.int_var("offered")}


def _request_for_my_term(view: View) -> bool:
    return _msg_term(view) == view.int_var("term")


def _stale_request(view: View) -> bool:
    return not _request_for_my_term(view)


def _return_due(view: View) -> bool:
    lead_s = view.float_var("lead_s")
    if (_explicit(view) and view.int_var("prev") < 0) or lead_s < float(f.p(view, "lead_min_s")):
        return False
    if view.int_var("prev") not in view.peers and not f.unheard(view):
        # Nobody to give it back to: after a backup, `_backup_over_alone`; after a request,
        # lead on. Returned to a requester lost since, the lead was offered to the dead and
        # the leader waited for its answer to the end of the run (chaos ``--team --replay
        # 9:70``: the requester killed 0.4 s before its obstacle was passed).
        return False
    if view.vars["reason"] == "backup":
        return lead_s >= float(f.p(view, "backup_s"))
    return view.vars["reason"] == "request" and f.obstacle_passed(view)


def _blocked(view: View) -> bool:
    """The plan needs a turn tighter than the turning radius, or the leader has made no
    progress for ``wedge_s_max`` (pressed against something its plan did not see).

    Within ``resign_cooldown_s`` of getting the lead back only the leader of a pair that
    communicates implicitly resigns, and only wedged: its partner, if it hears nothing
    (`flows.unheard`; whatever this robot hears of it), takes a box that stands longer than
    that for a resignation."""
    if view.vars["reason"] == "backup":
        return False
    stuck = view.float_var("wedged_s") >= float(f.p(view, "wedge_s_max"))
    if view.float_var("since_return_s") < float(f.p(view, "resign_cooldown_s")):
        return stuck and not _explicit(view) and f.partner(view) is not None
    return stuck or f.cannot_turn_in_time(view)


def _must_resign(view: View) -> bool:
    """Blocked, with a teammate heard who can back the formation up (or the partner of a pair
    that hears nothing, `flows.unheard`: its arm will feel the resignation)."""
    return (bool(view.peers) or f.unheard(view)) and _blocked(view)


def _must_back_up_alone(view: View) -> bool:
    """Blocked, and no teammate is left to take over: the leader backs up itself (paper §5.2's
    manoeuvre, without the exchange). Not in an unheard pair: its partner would take the box
    standing against its push for a resignation, and lead beside it."""
    return not view.peers and not f.unheard(view) and _blocked(view)


def _backing_up(view: View) -> Mapping[str, Value]:
    return {
        **f.side_failed(view), **f.felt(view), "reason": "backup", "lead_s": 0.0, "wedged_s": 0.0,
    }  # fmt: skip


def _backup_over_alone(view: View) -> bool:
    """Backed up for ``backup_s``, with the robot that resigned to this one no longer heard
    (or none): nobody to give the lead back to, so this robot heads for the goal itself."""
    if view.vars["reason"] != "backup" or view.int_var("prev") in view.peers or f.unheard(view):
        return False
    return view.float_var("lead_s") >= float(f.p(view, "backup_s"))


def _resume_goal(view: View) -> Mapping[str, Value]:
    return {"reason": "goal", "since_return_s": 0.0, "wedged_s": 0.0}


def _resigning(view: View) -> Mapping[str, Value]:
    theta = f.obs_of(view).pose[2]
    heir = f.best_placed_for_backup(view, view.robot, math.cos(theta), math.sin(theta), view.peers)
    # Offered to all, answered by those still heard from: a teammate that died (forgotten by
    # the failure detector) will never answer, and the leader would wait for it for good.
    answers = 1 if f.passing(view) else max(1, len(view.peers))  # passing: the heir alone
    return {
        **_offered(view, answers), **_gave_up(view), **f.side_failed(view), **f.held(view),
        "heir": heir, "heir_for": "resign",
    }  # fmt: skip


def _returning(view: View) -> Mapping[str, Value]:
    heir = view.int_var("prev")
    return {**_offered(view, 1), **_gave_up(view), "heir": heir, "heir_for": "return"}


def _gave_up(view: View) -> dict[str, Value]:
    return {"resigned": True, "saw_lead": False, "resigned_at_s": view.now_s, "moved_s": 0.0}


def _sees_takeover(view: View) -> bool:
    """Since I gave the lead away, a peer has said it leads (or waits, after leading)."""
    if not view.vars["resigned"] or view.vars["saw_lead"]:
        return False
    since = view.float_var("resigned_at_s")
    return any(s.role in (LEAD, WAIT) and s.t_s > since for s in view.peers.values())


def _saw_takeover(view: View) -> Mapping[str, Value]:
    return {"saw_lead": True}


def _accept_matches(view: View) -> bool:
    return _msg_term(view) == view.int_var("offered")


def _take_accepted(view: View) -> Mapping[str, Value]:
    return {"term": _msg_term(view)}


def _count_pass(view: View) -> Mapping[str, Value]:
    return {"n_pass": view.int_var("n_pass") + 1}


def _last_pass(view: View) -> bool:
    """Every robot offered the lead passed (passing: the heir refused the grant), and, passing,
    nobody else is known to hold the lead or a term as new as the one granted."""
    last = _accept_matches(view) and view.int_var("n_pass") + 1 >= view.int_var("n_offer")
    return last and not (f.passing(view) and _led_elsewhere(view))


def _led_elsewhere(view: View) -> bool:
    """A peer holds the lead, or a term at least the one this robot offered: an heir refused
    its grant because the team has a newer leader (elected while this robot was not heard);
    leading on, it would lead beside that one."""
    offered, term = view.int_var("offered"), view.int_var("term")
    return any(
        (manip_failover.holds_lead(s) and s.term >= term) or s.term >= offered
        for s in view.peers.values()
    )


def _refused_led(view: View) -> bool:
    return f.passing(view) and _accept_matches(view) and _led_elsewhere(view)


def _follow_newer(view: View) -> Mapping[str, Value]:
    return {"term": max(view.int_var("term"), _peer_term(view))}


def _not_last_pass(view: View) -> bool:
    return _accept_matches(view) and view.int_var("n_pass") + 1 < view.int_var("n_offer")


def _untaken(view: View) -> Mapping[str, Value]:
    """Nobody took the lead: lead on, and do not offer it again before the cooldown."""
    return {"since_return_s": 0.0}


def _implicit_wait_over(view: View) -> bool:
    period = f.p(view, "back_s") if view.vars["resigned"] else f.p(view, "return_back_s")
    return not _explicit(view) and view.float_var("wait_s") >= float(period)


def _implicit_gave(view: View) -> Mapping[str, Value]:
    """The wait is over: follow. Unheard (`flows.unheard`) it pushes on as it backed, having
    resigned (the robot that took over backs the box up), or towards the goal, having given
    the lead back after a backup."""
    push = view.cmd[0] if _resigned_last(view) else f.push_to_goal(view)
    return {"term": view.int_var("term") + 1, "push_v": push}


# -- follow side of an exchange ----------------------------------------------------------------


def _newer_offer(view: View) -> bool:
    return _msg_term(view) > view.int_var("term")


def _eligible(view: View) -> bool:
    assert view.msg is not None
    if view.msg.data.get("reason") != "resign":
        return True
    hx, hy = float(view.msg.data.get("hx", 1.0)), float(view.msg.data.get("hy", 0.0))
    alive = {*view.peers, view.robot}  # as the resigner names its heir: among those heard
    return f.best_placed_for_backup(view, view.msg.sender, hx, hy, alive) == view.robot


def _answer(newer: Guard, eligible: bool) -> Guard:
    """The guard of an answer to an offer that `newer` admits: accept (`eligible`) or pass."""

    def guard(view: View) -> bool:
        return newer(view) and _eligible(view) == eligible

    return guard


def _stale(view: View) -> bool:
    return _msg_term(view) <= view.int_var("term")


def _pending(view: View) -> Mapping[str, Value]:
    assert view.msg is not None
    reason = str(view.msg.data.get("reason", "return"))
    return {"offered": _msg_term(view), "offer_reason": reason}


def _confirmed(view: View) -> bool:
    return _msg_term(view) == view.int_var("offered")


def _confirmed_too_late(view: View) -> bool:
    """The confirm of this robot's accept, but another robot than the confirming one leads
    meanwhile: this robot was cut off or paused between its accept and the confirm, and the
    team, having lost it, elected a leader (it would lead beside it until it saw that one)."""
    sender = _sender(view)
    others = (s for r, s in view.peers.items() if r != sender)
    return _confirmed(view) and any(manip_failover.holds_lead(s) for s in others)


LEAD_REASON = {"request": "request", "resign": "backup", "return": "goal"}


def _take_lead(view: View) -> Mapping[str, Value]:
    return _lead_taken(view, str(view.vars["offer_reason"]), view.int_var("offered"))


def _lead_taken(view: View, why: str, term: int) -> Mapping[str, Value]:
    """Leading term `term`, handed over by the message's sender for reason `why`."""
    assign: dict[str, Value] = {"term": term, "prev": _sender(view), "lapsed": False}
    if why == "return":
        assign.update(since_return_s=0.0, resigned=False)
    return {**assign, "reason": LEAD_REASON.get(why, "goal")}


def _granted(view: View) -> bool:
    """A grant of a term newer than any this robot knows of, with nobody but its sender
    holding the lead (as `_confirmed_too_late` judges a confirm).

    A grant that reaches its heir after the heir was counted lost is stale: its sender took
    the lead back with the granted term (`failover`), so the heir, which leads again only once
    its lease runs, i.e. once it holds a State the sender sent after hearing it again, finds
    that term taken (a paused heir otherwise led beside the sender: `tests/test_handover.py`).
    """
    sender, term = _sender(view), _msg_term(view)
    others = (s for r, s in view.peers.items() if r != sender)
    fresh = term > max(view.int_var("term"), _peer_term(view))
    # a holder of a term older than the sender's gave the lead on since (it waits, unheard)
    return fresh and not any(manip_failover.holds_lead(s) and s.term >= term - 1 for s in others)


def _not_granted(view: View) -> bool:
    return not _granted(view)


_refuse = _reply("pass")  # a grant not taken: its sender, waiting for a taker, leads on


def _take_grant(view: View) -> Mapping[str, Value]:
    assert view.msg is not None
    return _lead_taken(view, str(view.msg.data.get("reason", "return")), _msg_term(view))


def _want_request(view: View) -> bool:
    period_over = view.float_var("req_s") >= float(f.p(view, "request_period_s"))
    return _explicit(view) and period_over and f.sees_unknown_obstacle(view)


def _requested(view: View) -> Mapping[str, Value]:
    point = f.unknown_obstacle(view)
    assert point is not None
    return {"req_s": 0.0, "avoid_x": point[0], "avoid_y": point[1]}


def _request(view: View) -> list[Outgoing]:
    leader = f.leader_state(view)
    assert leader is not None
    return [Outgoing("request", leader.sender, leader.term, reliable=True)]


def _older_accept(view: View) -> bool:
    """In Wait, an accept of an older term than the one offered: of an offer since settled.

    Lead, Follow and Accept decline every accept (no offer of theirs is pending), Wait the
    older ones, so that the sender does not wait in Accept for a confirm that never comes
    (`--team --replay 10:36`: a robot paused through several hand-overs accepts, on waking,
    the oldest offer in its queue, made by a robot that has offered newer terms since)."""
    return _msg_term(view) < view.int_var("offered")


def _newer_than_pending(view: View) -> bool:
    """An offer newer than the one this robot accepted: someone led since that one was made,
    so it was taken by another (its decline may be on its way) or never will be confirmed."""
    return _msg_term(view) > view.int_var("offered")


def _settled_offer(view: View) -> bool:
    return _msg_term(view) <= view.int_var("offered")


def _implicit_take(view: View) -> bool:
    """Take the lead without a message: this robot is the heir the last leader names, nobody
    leads, and it felt the box stall (the leader backing) or the leader's wait is over. In an
    unheard pair (`flows.unheard`): the box stood against its push long enough, after it felt
    the partner lead."""
    if _explicit(view):
        return False
    if f.unheard(view):  # a pair with no news: the arm alone carries the exchange
        stood = min(view.float_var("stall_s"), view.float_var("follow_s"))  # in this Follow
        moved = view.float_var("moved_s") >= float(f.p(view, "stall_s"))
        return moved and stood >= f.unheard_take_s(view)
    if f.anyone_leading(view):
        return False
    namer = _naming_me(view)
    if namer is None:
        return False
    cooldown = float(f.p(view, "implicit_cooldown_s")) if view.vars["resigned"] else 0.0
    felt = view.float_var("stall_s") >= float(f.p(view, "stall_s"))
    given_up = namer.role != WAIT  # it waited its back_s out and nobody took over
    # A robot that gave the lead away takes it back only after it has heard another robot
    # lead (or wait, which only a leader enters) since, and then heard it stop — or hears
    # its heir name it with a higher term than its own (so someone led after it: all of
    # that robot's States while it led may have been lost).
    later = namer.term > view.int_var("term")
    handed_over = not view.vars["resigned"] or bool(view.vars["saw_lead"]) or later
    waited = view.float_var("follow_s") >= cooldown
    return waited and handed_over and (felt or given_up)


def _naming_me(view: View) -> State | None:
    """The last leader's latest State, if it names this robot its heir: of the peers heard and
    the peers lost (their last State), the one with the highest term (not older than this
    robot's own; in Wait before others of that term, as a resigner keeps its term until its
    wait is over), whose broadcast names the robot to take over from it.

    Every robot that feels the stall of a resignation would otherwise take the lead in the same
    tick; the holder of term t names one heir, so one robot takes term t + 1, whatever the
    links lose (a stale naming carries a term this robot has passed). A lost robot's naming
    counts as much as a heard one's: a leader killed as it resigned named its heir, and an
    older naming still heard from another peer is stale (`--replay 21:7839`: a robot back
    from a pause took the lead on the naming of the leader before, beside the named heir)."""
    known = (*view.peers.values(), *view.gone.values())
    last = max(known, key=lambda s: (s.term, s.role == WAIT), default=None)
    if last is None or last.term < view.int_var("term") or last.role == LEAD:
        return None
    return last if last.data.get("heir") == view.robot else None


def _implicit_took(view: View) -> Mapping[str, Value]:
    term = max(view.int_var("term"), _peer_term(view)) + 1
    if f.unheard(view):
        return _took_unheard(view, term)
    namer = _naming_me(view)
    assert namer is not None  # the guard found the namer
    why = str(namer.data.get("heir_for", "resign"))  # as an offer's reason would say
    took: dict[str, Value] = {
        "term": term, "resigned": False, "prev": namer.sender, "lapsed": False,
    }  # fmt: skip
    if why == "return":  # the lead comes back to me after a backup
        took["since_return_s"] = 0.0
    return {**took, "reason": LEAD_REASON.get(why, "goal")}


def _resigned_last(view: View) -> bool:
    """This robot last left Lead resigning (not giving the lead back after a backup)."""
    return view.vars["heir_for"] == "resign"


def _took_unheard(view: View, term: int) -> Mapping[str, Value]:
    """Taking the lead in an unheard pair: the partner resigned (this robot backs the box up),
    or, if this robot resigned last (`heir_for`), the partner gives the lead back after its
    backup (this robot heads for the goal again)."""
    back = _resigned_last(view)
    took: dict[str, Value] = {
        "term": term, "resigned": False, "prev": f.partner(view), "lapsed": False,
    }  # fmt: skip
    if back:
        took["since_return_s"] = 0.0
    return {**took, "reason": "goal" if back else "backup"}


def _peer_term(view: View) -> int:
    return max((s.term for s in view.peers.values()), default=0)


def _keep_heading(view: View) -> Effect:
    """Entering Transport: the heading a holonomic robot keeps while it carries — the one it
    has, less how far the formation has turned (`flows.formation_turn`; zero unless the box
    is carried lengthwise), so that a robot back from Wait keeps its place's frame."""
    return Effect({"heading_ref": f.obs_of(view).pose[2] - f.formation_turn(view)})


def _settled(view: View) -> Effect:
    """Follow's exit: an election still due is void (this robot leads, or waits on an offer)."""
    return Effect({"elect_due": False})


def _lead_entry(view: View) -> Effect:
    """Lead's entry: its timers restart, and its smoothed box position starts at the box."""
    bx, by = f.box_centre(view) if view.obs is not None else (0.0, 0.0)
    return Effect({"lead_s": 0.0, "wedged_s": 0.0, "box_fx": bx, "box_fy": by})


def _box_fx_rate(view: View) -> float:
    return f.box_lag_rates(view)[0]


def _box_fy_rate(view: View) -> float:
    return f.box_lag_rates(view)[1]


def _restart(*names: str) -> Action:
    """An entry action that restarts the timers `names`."""

    def action(view: View) -> Effect:
        return Effect(dict.fromkeys(names, 0.0))

    return action


# -- the tables --------------------------------------------------------------------------------


def build() -> Automaton:
    """The manipulation automaton: paper Figure 4 plus Wait (and Accept, Done)."""
    modes = [
        Mode(DOCK, f.dock_flow, doc="approach the grasp point and grasp (paper §5.1)"),
        Mode(DOCKED, arm.hold_flow, doc="holding; waiting for every teammate to dock"),
        Mode(TRANSPORT, initial=FOLLOW, on_entry=_keep_heading,
             doc="carry the box: Lead | Follow"),
        # A leader's wedge counts from its own lead: one that resigned wedged and led again
        # (on a request) found its old count and resigned at once (`--replay 27:447`).
        Mode(LEAD, arm.lead_flow, parent=TRANSPORT, exclusive=True, on_entry=_lead_entry,
             rates={"wedged_s": f.wedge_rate, "box_fx": _box_fx_rate, "box_fy": _box_fy_rate},
             doc="plan the path and drive; broadcast state"),
        Mode(FOLLOW, arm.follow_flow, parent=TRANSPORT, on_entry=_restart("follow_s"),
             on_exit=_settled,
             rates={"stall_s": f.stall_rate, "moved_s": f.moved_rate},
             doc="follow the leader (eqs. 7-8 or 9-11) with arm feedback"),
        Mode(ACCEPT, arm.follow_flow, parent=TRANSPORT,
             doc="accepted an offered lead; waits for the confirm"),
        Mode(WAIT, arm.wait_flow, on_entry=_restart("wait_s"),
             doc="offered or resigned the lead; stopped (explicit) or backing (implicit)"),
        Mode(DONE, f.hold_flow, terminal=True, doc="the box is in the goal"),
    ]  # fmt: skip
    return Automaton(NAME, modes, _edges(), _variables(), DOCK, __doc__ or "", state_data)


def _edges() -> list[Edge]:
    """Every edge, grouped by source mode; a row that does not fit on a line goes on two."""
    return [
        *_dock_edges(),
        Edge(TRANSPORT, DONE, A, priority=9, guard=f.box_in_goal, name="delivered"),
        *_lead_edges(),
        *_wait_edges(),
        *_follow_edges(),
        *_accept_edges(),
        *manip_failover.edges(),  # team mode: a new leader when the leader is lost
    ]


def _dock_edges() -> list[Edge]:
    docked = ("docked",)
    return [
        Edge(DOCK, DOCKED, A, priority=1, guard=f.holding, reset=_self_docked,
             send=_announce_docked, emits=docked, name="grasped"),
        Edge(DOCK, DOCK, S, priority=10, receive="docked", reset=_count_docked, name="count_dock"),
        Edge(DOCKED, DOCKED, S, priority=10, receive="docked", reset=_count_docked,
             name="count_docked"),
        Edge(DOCKED, LEAD, A, priority=2, guard=_elected, reset=_first_leader, name="first_leader"),
        Edge(DOCKED, FOLLOW, A, priority=1, guard=_not_elected, reset=_first_follower,
             name="first_follower"),
    ]  # fmt: skip


def _lead_edges() -> list[Edge]:
    offer = ("offer", "grant")
    return [
        Edge(LEAD, WAIT, X, priority=3, guard=_request_for_my_term, receive="request",
             reset=_offered_one, send=_offer_requester, emits=offer, name="grant_request"),
        Edge(LEAD, WAIT, X, priority=2, guard=_return_due, reset=_returning,
             send=_offer_prev, emits=offer, name="return_lead"),
        Edge(LEAD, WAIT, X, priority=1, guard=_must_resign, reset=_resigning,
             send=_offer_all, emits=offer, name="resign"),
        Edge(LEAD, LEAD, S, priority=0, guard=_must_back_up_alone, reset=_backing_up,
             name="back_up_alone"),
        Edge(LEAD, LEAD, S, priority=-3, guard=f.side_changed, reset=f.keep_side,
             name="detour_side"),
        Edge(LEAD, LEAD, S, priority=-1, guard=_backup_over_alone, reset=_resume_goal,
             name="backup_over_alone"),
        Edge(LEAD, LEAD, S, priority=10, guard=_stale_request, receive="request",
             name="stale_request"),
        Edge(LEAD, LEAD, S, priority=5, receive="grant", send=_refuse, emits=("pass",),
             name="grant_to_leader"),
        *_late_messages(LEAD, accept=(11, "decline_late"), late_pass=(12, "late_pass_lead"),
                        offer=(13, "stale_offer_lead")),
    ]  # fmt: skip


def _wait_edges() -> list[Edge]:
    return [
        Edge(WAIT, DONE, A, priority=9, guard=f.box_in_goal, name="delivered_waiting"),
        Edge(WAIT, FOLLOW, X, priority=3, guard=_accept_matches, receive="accept",
             reset=_take_accepted, send=_reply("confirm"), emits=("confirm",), name="accepted"),
        Edge(WAIT, LEAD, X, priority=2, guard=_last_pass, receive="pass", reset=_untaken,
             name="no_taker"),
        Edge(WAIT, FOLLOW, X, priority=1, guard=_implicit_wait_over, reset=_implicit_gave,
             name="implicit_gave"),
        Edge(WAIT, FOLLOW, X, priority=5, guard=_grant_delivered, reset=_grant_done,
             name="granted"),
        # Still waiting to hear its heir lead, a robot may be granted the lead back (the heir
        # led unheard and returned it): taken as a follower takes it; ignored, both waited on
        # each other for good (90% loss).
        Edge(WAIT, LEAD, X, priority=7, guard=_granted, receive="grant", reset=_take_grant,
             name="granted_back"),
        Edge(WAIT, FOLLOW, X, priority=8, guard=_refused_led, receive="pass",
             reset=_follow_newer, name="refused_led"),
        Edge(WAIT, WAIT, S, priority=6, guard=_not_granted, receive="grant", send=_refuse,
             emits=("pass",), name="grant_while_waiting"),
        Edge(WAIT, WAIT, S, priority=10, guard=_not_last_pass, receive="pass", reset=_count_pass,
             name="passed"),
        Edge(WAIT, WAIT, S, priority=0, guard=_sees_takeover, reset=_saw_takeover,
             name="saw_takeover_wait"),
        Edge(WAIT, WAIT, S, priority=11, receive="request", name="request_while_waiting"),
        Edge(WAIT, WAIT, S, priority=12, guard=_stale, receive="offer", name="stale_offer_wait"),
        Edge(WAIT, WAIT, S, priority=14, guard=_older_accept, receive="accept",
             send=_reply("decline"), emits=("decline",), name="decline_late_wait"),
    ]  # fmt: skip


def _follow_edges() -> list[Edge]:
    return [
        Edge(FOLLOW, ACCEPT, X, priority=3, guard=_answer(_newer_offer, True), receive="offer",
             reset=_pending, send=_reply("accept"), emits=("accept",), name="take_offer"),
        Edge(FOLLOW, LEAD, X, priority=2, guard=_implicit_take, reset=_implicit_took,
             name="implicit_take"),
        Edge(FOLLOW, FOLLOW, S, priority=0, guard=_sees_takeover, reset=_saw_takeover,
             name="saw_takeover"),
        Edge(FOLLOW, FOLLOW, S, priority=1, guard=_want_request, reset=_requested,
             send=_request, emits=("request",), name="request_lead"),
        Edge(FOLLOW, FOLLOW, S, priority=10, guard=_answer(_newer_offer, False),
             receive="offer", send=_reply("pass"), emits=("pass",), name="pass_offer"),
        *_late_messages(FOLLOW, offer=(11, "stale_offer"), accept=(12, "decline_late_follow"),
                        late_pass=(13, "late_pass")),
        Edge(FOLLOW, FOLLOW, S, priority=14, receive="request", name="request_to_follower"),
        Edge(FOLLOW, FOLLOW, S, priority=8, guard=_not_granted, receive="grant", send=_refuse,
             emits=("pass",), name="granted_too_late"),
        Edge(FOLLOW, LEAD, X, priority=7, guard=_granted, receive="grant", reset=_take_grant,
             name="take_grant"),
    ]  # fmt: skip


def _accept_edges() -> list[Edge]:
    return [
        Edge(ACCEPT, FOLLOW, X, priority=6, guard=_confirmed_too_late, receive="confirm",
             name="confirmed_too_late"),
        Edge(ACCEPT, LEAD, X, priority=3, guard=_confirmed, receive="confirm", reset=_take_lead,
             name="confirmed"),
        Edge(ACCEPT, FOLLOW, X, priority=2, guard=_confirmed, receive="decline", name="declined"),
        Edge(ACCEPT, ACCEPT, S, priority=10, guard=_settled_offer, receive="offer",
             name="stale_offer_accept"),
        Edge(ACCEPT, ACCEPT, S, priority=9, guard=_answer(_newer_than_pending, True),
             receive="offer", reset=_pending, send=_reply("accept"), emits=("accept",),
             name="take_newer_offer"),
        Edge(ACCEPT, FOLLOW, X, priority=8, guard=_answer(_newer_than_pending, False),
             receive="offer", send=_reply("pass"), emits=("pass",), name="pass_newer_offer"),
        Edge(ACCEPT, ACCEPT, S, priority=13, receive="accept",
             send=_reply("decline"), emits=("decline",), name="decline_late_accepting"),
        Edge(ACCEPT, ACCEPT, S, priority=12, receive="grant", send=_refuse, emits=("pass",),
             name="grant_while_accepting"),
    ]  # fmt: skip


_Late = tuple[int, str]  # a late-message edge: (priority, name)


def _late_messages(mode: str, *, offer: _Late, accept: _Late, late_pass: _Late) -> list[Edge]:
    """Self-transitions of `mode` that consume what reaches it late (Lead and Follow alike): an
    offer of a term it already has, an accept (of an offer since settled: declined), a pass.
    The rows come in priority order, lowest first, as each mode's table declared them."""
    decline = ("decline",)
    rows = [
        Edge(mode, mode, S, priority=offer[0], guard=_stale, receive="offer", name=offer[1]),
        Edge(mode, mode, S, priority=accept[0], receive="accept",
             send=_reply("decline"), emits=decline, name=accept[1]),
        Edge(mode, mode, S, priority=late_pass[0], receive="pass", name=late_pass[1]),
    ]  # fmt: skip
    return sorted(rows, key=lambda edge: edge.priority)


def _variables() -> list[Variable]:
    ints = ("term", "offered", "n_offer", "n_pass", "n_docked")
    return [
        *(Variable(name, 0) for name in ints),
        Variable("best", -1),
        Variable("docked_d", ()),  # robot, distance to the goal, ... of each docked robot
        Variable("lost", ()),  # the ids of teammates lost while docking (failover)
        Variable("prev", -1),
        Variable("heir", -1),  # whom this robot, leaving Lead, names to take over (implicit)
        Variable("heir_for", ""),  # and why: request, return or resign, as an offer says
        Variable("best_d", math.inf),
        Variable("side", 0.0),  # the side a leader passes the obstacle in its way on (flows)
        Variable("side_x", math.inf),  # and that obstacle's nearest point
        Variable("side_y", math.inf),
        Variable("avoid_x", math.inf),
        Variable("avoid_y", math.inf),
        Variable("felt", ()),  # obstacle points the leader felt, x, y, ... (`flows.felt`, `held`)
        Variable("reason", "goal"),
        Variable("offer_reason", ""),
        Variable("resigned", False),
        Variable("saw_lead", False),
        Variable("lapsed", False),  # this robot's lease lapsed while it led (failover)
        Variable("lapsed_at_s", 0.0),  # when it found its lease lapsed (failover)
        Variable("elect_due", False),  # a loss found the lead gone, nobody elected yet
        Variable("resigned_at_s", 0.0),
        Variable("push_v", 0.0),  # an unheard follower's push (`flows.unheard`), m/s forward
        Variable("heading_ref", 0.0),  # a holonomic robot's heading as it began to carry
        timer("lead_s"),
        timer("wait_s"),
        timer("follow_s"),
        Variable("stall_s", 0.0, VarKind.CONTINUOUS, 0.0),
        Variable("moved_s", 0.0, VarKind.CONTINUOUS, 0.0),  # `flows.moved_rate`
        Variable("wedged_s", 0.0, VarKind.CONTINUOUS, 0.0),
        Variable("box_fx", 0.0, VarKind.CONTINUOUS, 0.0),  # the box, smoothed (`box_speed`)
        Variable("box_fy", 0.0, VarKind.CONTINUOUS, 0.0),
        Variable("req_s", 1e9, VarKind.CONTINUOUS, 1.0),
        Variable("since_return_s", 1e9, VarKind.CONTINUOUS, 1.0),
    ]


def initial_mode(
    robot: int, team: Sequence[int], params: Mapping[str, Any]
) -> tuple[str, Mapping[str, Value]]:
    """Every robot starts docking; or, with start = "transport", already at its grasp point.

    Starting at the grasp points, every robot knows from the scenario alone who is closest to
    the goal, so the first leader is agreed without a message.
    """
    if params.get("start", "dock") != "transport":
        return DOCK, {}
    gx = (params["goal"][0] + params["goal"][2]) / 2
    gy = (params["goal"][1] + params["goal"][3]) / 2
    dist = {r: math.hypot(gx - x, gy - y) for r, (x, y) in params["dock_xy"].items()}
    best = min(team, key=lambda r: (dist[r], r))
    return DOCKED, {"n_docked": len(team) - 1, "best": best, "best_d": dist[best]}


def state_data(view: View) -> Mapping[str, Scalar]:
    """Broadcast with the state: the arm's deflection (the leader's x_a of eqs. 9–11), the
    heading it began to carry at (``href``: the leader's frame of eqs. 9–11 turns from it),
    the command, which followers take as the formation's velocity (`flows.leader_velocity`),
    and carrying lengthwise the rate it turns the formation at (``wf``) — all held back as
    this robot's own arm strains (`flows.own_throttle`)."""
    obs = f.obs_of(view) if view.obs is not None else None
    if obs is None:
        return {}
    keep = f.own_throttle(view)
    ux, uy, uw = (keep * u for u in view.cmd)
    heir, why = view.int_var("heir"), str(view.vars["heir_for"])
    data: dict[str, Scalar] = {
        "ax": obs.arm[0], "ay": obs.arm[1], "ux": ux, "uy": uy, "uw": uw, "heir": heir,
        "heir_for": why, "lapsed": bool(view.vars["lapsed"]),
        "href": view.float_var("heading_ref"),
    }  # fmt: skip
    wf = f.formation_rate(view)
    if wf is not None:
        data["wf"] = keep * wf
        data["turn"] = f.formation_turn(view)
    return data
