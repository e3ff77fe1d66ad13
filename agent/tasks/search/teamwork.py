"""Teamwork round an object's leader: recruiting, commitments and carrying.

A leader (AttachLead) offers its object, takes bids, recruits and keeps the books: the
variables ``committed`` (robots it counts, slots taken from the moment it recruits) and
``attached`` (those that reported their place on the rim). A robot committed to it (Approach,
Attach) takes a place on the rim and reports it, or leaves for a better role and resigns; then
the team carries the object together (Transport, with its progress watchdog). Also how leaders
and committed robots react to a lost peer, and how a robot in Claim settles a claim it now
arbitrates itself.

All are guards, resets and sends of the automaton (`agent.tasks.search.automaton`, which
explains the protocol): plain functions of a View, on the claims and message helpers of
`agent.tasks.search.claims`.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from agent.automaton.model import Effect, Outgoing, View
from agent.tasks.search.claims import (
    NONE,
    Assign,
    arbiter,
    candidate,
    claim_of,
    ids,
    ignore,
    in_grace,
    is_lost,
    local_free,
    lost_now,
    md,
    msg,
    object_data,
    sender,
    settled,
    table_leader,
    vol_pending,
    without,
)
from agent.tasks.search.flows import (
    APPROACH,
    ATTACH,
    CLAIM,
    EXPLORE,
    LEAD,
    TRANSPORT,
    at_goal,
    cfg,
    current_utility,
    distance_to,
    grasping,
    in_place,
    local_claims,
    role,
    seen,
    target_xy,
    utility,
)
from wire.body import NO_OBJECT, ObjectSeen
from wire.messages import BROADCAST, Scalar

MAX_DETOURS = 3  # a carry still stalled after this many detours pauses
# The roles a robot may leave for a recruit (AttachLead too, while nobody is committed to it).
LEAVABLE = (EXPLORE, CLAIM, APPROACH, ATTACH)


def open_slots(view: View) -> int:
    """Slots the leader has not yet filled."""
    return view.int_var("ok") - 1 - len(view.tuple_var("committed"))


def _remove(t: tuple[float, ...], robot: int) -> tuple[float, ...]:
    return tuple(x for x in t if int(x) != robot)


# -- predicates shared by a role's handlers and the stale handlers -------------------------------


def recruit_ok(view: View) -> bool:
    """The recruit answers this robot's standing volunteer and its role may be left."""
    mine = md(view, "j") == view.int_var("vol_obj") and sender(view) == view.int_var("vol_leader")
    r = role(view)
    free = r in LEAVABLE or (r == LEAD and not view.tuple_var("committed"))
    return bool(mine and free)


def _from_team(view: View) -> bool:
    if md(view, "j") != view.int_var("obj"):
        return False
    return float(sender(view)) in view.tuple_var("committed")


def resign_ok(view: View) -> bool:
    """A resignation from one of the robots committed to this leader."""
    r = role(view)
    leads = r == LEAD or (r == TRANSPORT and view.int_var("leader") == view.robot)
    return leads and _from_team(view)


def attached_ok(view: View) -> bool:
    """A report of its place from one of the robots committed to this leader."""
    return role(view) == LEAD and _from_team(view)


def volunteer_ok(view: View) -> bool:
    """A volunteer for the object this robot leads."""
    return role(view) == LEAD and md(view, "j") == view.int_var("obj")


def _from_leader(view: View) -> bool:
    return (
        md(view, "j") == view.int_var("obj")
        and sender(view) == view.int_var("leader")
        and md(view, "t") > view.int_var("go_term")
    )


def go_ok(view: View) -> bool:
    """The leader's go, newer than any go or hold seen."""
    return role(view) == ATTACH and _from_leader(view)


def hold_ok(view: View) -> bool:
    """The leader's hold, newer than any go or hold seen."""
    return role(view) == TRANSPORT and _from_leader(view)


def newer_term(view: View) -> Assign:
    """A go or hold of the leader's, newer than any seen, that asks for the role this robot
    is in already (a go while carrying, a hold while waiting: it overtook an older hold or
    go): take its term, so the older one, arriving later, is stale. The newest term wins."""
    if role(view) in (ATTACH, TRANSPORT) and _from_leader(view):
        return {"go_term": int(md(view, "t"))}
    return {}


# -- taking roles --------------------------------------------------------------------------------


def take_recruit(view: View) -> Assign:
    """Commit to the recruiting leader's object (remembering the role being left)."""
    return {
        "prev_obj": view.int_var("obj"),
        "prev_leader": view.int_var("leader"),
        "obj": int(md(view, "j")),
        "ox": float(md(view, "x")),
        "oy": float(md(view, "y")),
        "ok": int(md(view, "k")),
        "ov": float(md(view, "v")),
        "missing": int(md(view, "m")),
        "leader": sender(view),
        "go_term": -1,
        "reported": False,
        "vol_obj": NO_OBJECT,
        "vol_leader": NO_OBJECT,
        "claim_obj": NO_OBJECT,
    }


def _lead(view: View, o: tuple[int, float, float, int, float], term: int) -> Assign:
    obj, x, y, k, v = o
    assign: Assign = {
        "prev_obj": view.int_var("obj"),
        "prev_leader": view.int_var("leader"),
        "obj": obj,
        "ox": x,
        "oy": y,
        "ok": k,
        "ov": v,
        "missing": k - 1,
        "leader": view.robot,
        "lead_term": term,
        "committed": (),
        "attached": (),
        "bids": (),
        "offer_t": NONE,
        "go_term": 0,
        "claim_obj": NO_OBJECT,
        "vol_obj": NO_OBJECT,
        "vol_leader": NO_OBJECT,
    }
    if view.int_var("mem_obj") == obj:
        assign["mem_obj"] = NO_OBJECT
    return assign


def lead_granted(view: View) -> Assign:
    """Lead the object whose claim the arbiter granted."""
    o = (
        view.int_var("claim_obj"),
        view.float_var("claim_x"),
        view.float_var("claim_y"),
        view.int_var("claim_k"),
        view.float_var("claim_v"),
    )
    return _lead(view, o, view.int_var("claim_term"))


def lead_local(view: View) -> Assign:
    """Lead an object this robot arbitrates itself and finds free (its table records it)."""
    o = candidate(view) if role(view) == EXPLORE else _better(view, local=True)
    assert o is not None
    term = view.int_var("claim_term") + 1
    claims = (*without(view.tuple_var("claims"), o.id, 3), float(o.id), float(view.robot), term)
    return {**_lead(view, (o.id, o.x, o.y, o.k, o.v), term), "claim_term": term, "claims": claims}


def resign_prev(view: View) -> list[Outgoing]:
    """Tell the leader of the role just left that this robot is no longer committed."""
    leader, obj = view.int_var("prev_leader"), view.int_var("prev_obj")
    if leader in (NO_OBJECT, view.robot) or is_lost(view, leader):
        return []
    return [msg("resign", leader, {"j": obj})]


# -- AttachLead ----------------------------------------------------------------------------------


def offer_due(view: View) -> bool:
    """Open slots and an offer period since the last offer."""
    due = view.now_s >= view.float_var("offer_t") + cfg(view).offer_period_s
    return due and open_slots(view) > 0


def offered(view: View) -> Assign:
    """Note the time of this offer."""
    return {"offer_t": view.now_s}


def offer(view: View) -> list[Outgoing]:
    """Broadcast the role on offer (not reliably: it repeats every offer period)."""
    data = {**object_data(view, open_slots(view)), "t": view.int_var("lead_term")}
    return [msg("offer", BROADCAST, data, reliable=False)]


def bid(view: View) -> Assign:
    """Record a bid; a robot already counted (its recruit crossed this bid) bids no more."""
    if open_slots(view) <= 0 or float(sender(view)) in view.tuple_var("committed"):
        return {}
    bids = view.tuple_var("bids")
    assign: Assign = {"bids": (*without(bids, sender(view), 2), sender(view), md(view, "mu"))}
    if not bids:
        assign["bid_due"] = view.now_s + cfg(view).bid_window_s
    return assign


def bid_refused(view: View) -> list[Outgoing]:
    """A full object declines a new volunteer."""
    counted = float(sender(view)) in view.tuple_var("committed")
    if open_slots(view) > 0 or counted:
        return []
    return [msg("decline", sender(view), {"j": int(md(view, "j"))}, reliable=False)]


def hire_due(view: View) -> bool:
    """Bids in hand and the bidding window over."""
    return bool(view.tuple_var("bids")) and view.now_s >= view.float_var("bid_due")


def hire(view: View) -> Assign:
    """Recruit the highest bids (ties to the lower id) for the open slots."""
    bids = view.tuple_var("bids")
    ranked = sorted((-bids[i + 1], int(bids[i])) for i in range(0, len(bids), 2))
    chosen = tuple(float(r) for _, r in ranked[: max(0, open_slots(view))])
    rejected = tuple(float(r) for _, r in ranked[len(chosen) :])
    committed = (*view.tuple_var("committed"), *chosen)
    return {
        "committed": committed,
        "hired": chosen,
        "rejected": rejected,
        "bids": (),
        "missing": view.int_var("ok") - 1 - len(committed),
    }


def send_hire(view: View) -> list[Outgoing]:
    """Recruits (reliable), declines, and a last offer with m = 0 once the object is full."""
    missing = view.int_var("missing")
    out = [msg("recruit", r, object_data(view, missing)) for r in ids(view.tuple_var("hired"))]
    obj = view.int_var("obj")
    out += [msg("decline", r, {"j": obj}, False) for r in ids(view.tuple_var("rejected"))]
    if missing == 0:
        out.append(msg("offer", BROADCAST, object_data(view, 0), reliable=False))
    return out


def drop(view: View) -> Assign:
    """A committed robot resigned: free its slot."""
    committed = _remove(view.tuple_var("committed"), sender(view))
    return {
        "committed": committed,
        "attached": _remove(view.tuple_var("attached"), sender(view)),
        "missing": view.int_var("ok") - 1 - len(committed),
    }


def count_attached(view: View) -> Assign:
    """A committed robot is at its place."""
    attached = _remove(view.tuple_var("attached"), sender(view))
    return {"attached": (*attached, float(sender(view)))}


def team_ready(view: View) -> bool:
    """The leader is at its place and every other robot it needs reported attached."""
    need = view.int_var("ok") - 1
    ready = len(view.tuple_var("attached")) >= need and len(view.tuple_var("committed")) == need
    return ready and in_place(view)


def start_transport(view: View) -> Assign:
    """The next term of go/hold."""
    return {"go_term": view.int_var("go_term") + 1, "missing": 0}


def send_team(name: str) -> Callable[[View], list[Outgoing]]:
    """Send `name` (go or hold, with the term) to every robot the leader counts."""

    def send(view: View) -> list[Outgoing]:
        data: dict[str, Scalar] = {"j": view.int_var("obj"), "t": view.int_var("go_term")}
        return [msg(name, r, data) for r in ids(view.tuple_var("committed"))]

    return send


def leave_lead(view: View) -> Assign:
    """Give up an object nobody is committed to: release the claim, remember the object."""
    obj = view.int_var("obj")
    assign: Assign = {
        **take_recruit(view),
        "mem_obj": obj,
        "mem_x": view.float_var("ox"),
        "mem_y": view.float_var("oy"),
        "prev_term": view.int_var("lead_term"),
        "prev_leader": NO_OBJECT,
        "committed": (),
        "attached": (),
        "bids": (),
    }
    if arbiter(view, obj) == view.robot:
        assign["claims"] = without(view.tuple_var("claims"), obj, 3)
    return assign


def send_unclaim(view: View) -> list[Outgoing]:
    """Release the claim at the arbiter, with its term (a late release spares a newer claim)."""
    obj = view.int_var("prev_obj")
    if arbiter(view, obj) == view.robot:
        return []
    return [msg("unclaim", arbiter(view, obj), {"j": obj, "t": view.int_var("prev_term")})]


def abort(view: View) -> Assign:
    """A resignation crossed the go: back to AttachLead, next term."""
    return {**drop(view), "go_term": view.int_var("go_term") + 1}


# -- Attach and Approach -------------------------------------------------------------------------


def report_due(view: View) -> bool:
    """At its place on the rim and not yet told the leader."""
    return in_place(view) and not view.vars["reported"]


def reported(view: View) -> Assign:
    """The place has been reported."""
    return {"reported": True}


def report(view: View) -> list[Outgoing]:
    """Tell the leader this robot is at its place."""
    return [msg("attached", view.int_var("leader"), {"j": view.int_var("obj")})]


def no_room(view: View) -> bool:
    """In Attach for place_timeout_s and still not at a place on the rim (none it can reach)."""
    late = view.now_s > view.float_var("role_t") + cfg(view).place_timeout_s
    return late and not view.vars["reported"]


def cannot_latch(view: View) -> bool:
    """A carrier (not the leader) that has not latched its arm for place_timeout_s."""
    late = view.now_s > view.float_var("role_t") + cfg(view).place_timeout_s
    return late and view.int_var("leader") != view.robot and not grasping(view)


def quit_object(view: View) -> Assign:
    """Give the object up (its leader will hear a resignation) and leave it be for a while."""
    return {
        "prev_obj": view.int_var("obj"),
        "prev_leader": view.int_var("leader"),
        "ignore": ignore(view, view.int_var("obj")),
        "obj": NO_OBJECT,
        "leader": NO_OBJECT,
        "reported": False,
    }


def target_sensed(view: View) -> bool:
    """The object being approached is in sight."""
    return seen(view, view.int_var("obj")) is not None


def _better(view: View, *, local: bool) -> ObjectSeen | None:
    """An object in sight whose AttachLead role beats this approach by more than τ."""
    if view.int_var("claim_obj") != NO_OBJECT or vol_pending(view) or not settled(view):
        return None
    o = candidate(view)
    if o is None or local_free(view, o) != local:
        return None
    if not local and arbiter(view, o.id) == view.robot:
        return None  # this robot's own table gives it a leader
    bid = utility(view, o.v, o.k - 1, distance_to(view, o.x, o.y))
    return o if bid - current_utility(view) > cfg(view).tau else None


def better_free(view: View) -> bool:
    """A free object (arbitrated here) worth leading more than this approach."""
    return _better(view, local=True) is not None


def better_remote(view: View) -> bool:
    """An object worth leading more than this approach: claim it (keep approaching)."""
    return _better(view, local=False) is not None


def claim_better(view: View) -> Assign:
    """The claim on the better object."""
    o = _better(view, local=False)
    assert o is not None
    return claim_of(view, o)


# -- Transport -----------------------------------------------------------------------------------


def go(view: View) -> Assign:
    """The leader's go: its term."""
    return {"go_term": int(md(view, "t")), "missing": 0}


def held(view: View) -> Assign:
    """The leader's hold: its term."""
    return {"go_term": int(md(view, "t"))}


def delivered(view: View) -> bool:
    """The carried object is in the goal: seen there (the world retires it at this tick), or
    vanished by the goal. Taken at the tick it is seen in, before any edge that would hold the
    object again (a carrier lost, a resignation at that tick: `carrier_lost` would go back to
    AttachLead on an object about to vanish)."""
    o = seen(view, view.int_var("obj"))
    return o.delivered if o is not None else at_goal(view)


def lead_delivered(view: View) -> bool:
    """A leader back in AttachLead sees its object delivered: the object it had carried slid
    into the goal after its carrier was lost (seen delivered, the world retires it at this
    tick; or vanished by the goal after a go). Without it the leader went on hiring for the
    object that was gone, and a robot took it 14 s after its delivery (chaos ``--replay
    33:9028 --family search``: the carrier killed 0.4 s before the box reached the goal)."""
    carried = view.int_var("go_term") >= 1
    return (carried or seen(view, view.int_var("obj")) is not None) and delivered(view)


def free(view: View) -> Assign:
    """Transport → Explore: hold nothing, count nobody."""
    return {
        "obj": NO_OBJECT,
        "leader": NO_OBJECT,
        "committed": (),
        "attached": (),
        "bids": (),
        "missing": 0,
        "reported": False,
    }


def start_carry(view: View) -> Effect:
    """Enter Transport: start the progress watchdog from where the object is now."""
    x, y = target_xy(view)
    t = view.now_s + cfg(view).stuck_s
    assign: Assign = {"role": TRANSPORT, "role_t": view.now_s, "carry_x": x, "carry_y": y}
    return Effect({**assign, "carry_t": t, "detour": 0, "detours": 0, "pause_until": 0.0})


def watch_due(view: View) -> bool:
    """Time for the watchdog's look at how far the object went."""
    return view.now_s >= view.float_var("carry_t")


def watch(view: View) -> Assign:
    """A stalled carry detours sideways, each time longer; still stalled, it pauses.

    All carriers act alike: their watchdogs started within a tick of each other and the side
    comes from the object's id and the number of pauses so far, which they share. A detour
    keeps to one side (round a crowd, not back and forth in front of it); a pause (pulling
    nothing, still holding) lets a robot pinned against the object get away, and the next
    detours take the other side.
    """
    c = cfg(view)
    o = seen(view, view.int_var("obj"))
    x, y = (o.x, o.y) if o is not None else (view.float_var("carry_x"), view.float_var("carry_y"))
    assign: Assign = {"carry_x": x, "carry_y": y, "carry_t": view.now_s + c.stuck_s}
    stalled = math.hypot(x - view.float_var("carry_x"), y - view.float_var("carry_y")) < c.stuck_m
    if not stalled:
        assign["detours"] = 0
    if view.now_s >= view.float_var("detour_until"):
        assign["detour"] = 0
    if not stalled or view.int_var("detour") != 0 or view.now_s < view.float_var("pause_until"):
        return assign
    count, pauses = view.int_var("detours") + 1, view.int_var("pauses")
    if count > MAX_DETOURS:
        assign.update(detours=0, pauses=pauses + 1, pause_until=view.now_s + 2 * c.detour_s)
        return assign
    side = 1 if (view.int_var("obj") + pauses) % 2 else -1
    until = view.now_s + c.detour_s * count
    assign.update(detour=side, detours=count, detour_until=until)
    return assign


# -- a lost peer ---------------------------------------------------------------------------------


def _has_lost(t: tuple[float, ...], lost: tuple[float, ...]) -> bool:
    return any(x in lost for x in t)


def member_lost(view: View) -> bool:
    """The leader counts (or has as attached) a robot it knows is lost."""
    if not view.tuple_var("lost"):
        return False
    lost = lost_now(view)
    if _has_lost(view.tuple_var("committed"), lost):
        return True
    return _has_lost(view.tuple_var("attached"), lost)


def drop_lost(view: View) -> Assign:
    """Free the slots of the lost robots, and offer them at once."""
    lost = lost_now(view)
    committed = tuple(x for x in view.tuple_var("committed") if x not in lost)
    return {
        "committed": committed,
        "attached": tuple(x for x in view.tuple_var("attached") if x not in lost),
        "missing": view.int_var("ok") - 1 - len(committed),
        "offer_t": NONE,
    }


def carrier_lost(view: View) -> bool:
    """A carrying leader lost one of its carriers: the object cannot move with fewer."""
    return view.int_var("leader") == view.robot and member_lost(view)


def halt(view: View) -> Assign:
    """Transport → AttachLead: free the lost carriers' slots, the next term of go/hold."""
    return {**drop_lost(view), "go_term": view.int_var("go_term") + 1}


def leader_lost(view: View) -> bool:
    """The leader this robot is committed to, or carries with, is lost."""
    leader = view.int_var("leader")
    return leader != view.robot and is_lost(view, leader)


def release_lost(view: View) -> Assign:
    """Committed or carrying → Explore: the commitment ends with its leader. The object is
    remembered (unless another is), so the robot goes back to it and claims it afresh: one of
    the robots that were on it takes the lead, through the object's arbiter."""
    assign: Assign = {
        "obj": NO_OBJECT,
        "leader": NO_OBJECT,
        "missing": 0,
        "reported": False,
        "claim_obj": NO_OBJECT,
        "vol_obj": NO_OBJECT,
        "vol_leader": NO_OBJECT,
    }
    obj = view.int_var("obj")
    if view.int_var("mem_obj") == NO_OBJECT and obj != NO_OBJECT:
        x, y = target_xy(view)
        assign.update(mem_obj=obj, mem_x=x, mem_y=y)
    return assign


def _claim_here(view: View) -> bool:
    j = view.int_var("claim_obj")
    if j == NO_OBJECT or arbiter(view, j) != view.robot or in_grace(view, j):
        return False
    c = cfg(view)  # a limited radio: the claim is this robot's once nobody answered in time
    return not local_claims(c) or view.now_s >= view.float_var("claim_t") + c.claim_window_s


def claim_here_free(view: View) -> bool:
    """In Claim, with a claim that this robot now arbitrates itself (its arbiter was lost),
    the grace over, no other leader recorded and the object in sight: it leads (out of
    sight, the claim is over: `claim_over`)."""
    j = view.int_var("claim_obj")
    free = _claim_here(view) and table_leader(view, j) in (NO_OBJECT, view.robot)
    return free and seen(view, j) is not None


def claim_here_taken(view: View) -> bool:
    """As `claim_here_free`, but another leader re-registered the object: join it."""
    return _claim_here(view) and table_leader(view, view.int_var("claim_obj")) not in (
        NO_OBJECT,
        view.robot,
    )


def lead_here(view: View) -> Assign:
    """Lead the object of the claim this robot grants itself (recorded in its table)."""
    j, term = view.int_var("claim_obj"), view.int_var("claim_term")
    claims = (*without(view.tuple_var("claims"), j, 3), float(j), float(view.robot), float(term))
    return {**lead_granted(view), "claims": claims}


def join_here(view: View) -> Assign:
    """Volunteer to the leader this robot's table records for the object it claimed."""
    j = view.int_var("claim_obj")
    leader = table_leader(view, j)
    return {"claim_obj": NO_OBJECT, "vol_obj": j, "vol_leader": leader, "vol_t": view.now_s}
