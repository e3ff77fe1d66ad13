"""Search task, part 2: leading (offers, bidding, the books), commitments and carrying, and
how leaders and committed robots react to a lost peer.

Guards, resets and sends of `agent.tasks.search` (which explains the protocol). A leader's
books are the variables ``committed`` (robots it counts, slots taken from the moment it
recruits) and ``attached`` (those that reported their place on the rim).
"""

from __future__ import annotations

import math
from collections.abc import Callable

from agent.automaton.model import Effect, Outgoing, View
from agent.tasks.search import flows as f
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
    cfg,
    vf,
    vi,
    vt,
)
from wire.body import NO_OBJECT, ObjectSeen
from wire.messages import BROADCAST, Scalar

MAX_DETOURS = 3  # a carry still stalled after this many detours pauses


def open_slots(view: View) -> int:
    """Slots the leader has not yet filled."""
    return vi(view, "ok") - 1 - len(vt(view, "committed"))


def _remove(t: tuple[float, ...], robot: int) -> tuple[float, ...]:
    return tuple(x for x in t if int(x) != robot)


# -- predicates shared by a role's handlers and the stale handlers -------------------------------


def recruit_ok(view: View) -> bool:
    """The recruit answers this robot's standing volunteer and its role may be left."""
    mine = md(view, "j") == vi(view, "vol_obj") and sender(view) == vi(view, "vol_leader")
    r = f.role(view)
    free = r in (EXPLORE, CLAIM, APPROACH, ATTACH) or (r == LEAD and not vt(view, "committed"))
    return bool(mine and free)


def _from_team(view: View) -> bool:
    return md(view, "j") == vi(view, "obj") and float(sender(view)) in vt(view, "committed")


def resign_ok(view: View) -> bool:
    """A resignation from one of the robots committed to this leader."""
    r = f.role(view)
    leads = r == LEAD or (r == TRANSPORT and vi(view, "leader") == view.robot)
    return leads and _from_team(view)


def attached_ok(view: View) -> bool:
    """A report of its place from one of the robots committed to this leader."""
    return f.role(view) == LEAD and _from_team(view)


def volunteer_ok(view: View) -> bool:
    """A volunteer for the object this robot leads."""
    return f.role(view) == LEAD and md(view, "j") == vi(view, "obj")


def _from_leader(view: View) -> bool:
    return (
        md(view, "j") == vi(view, "obj")
        and sender(view) == vi(view, "leader")
        and md(view, "t") > vi(view, "go_term")
    )


def go_ok(view: View) -> bool:
    """The leader's go, newer than any go or hold seen."""
    return f.role(view) == ATTACH and _from_leader(view)


def hold_ok(view: View) -> bool:
    """The leader's hold, newer than any go or hold seen."""
    return f.role(view) == TRANSPORT and _from_leader(view)


# -- taking roles --------------------------------------------------------------------------------


def take_recruit(view: View) -> Assign:
    """Commit to the recruiting leader's object (remembering the role being left)."""
    return {
        "prev_obj": vi(view, "obj"),
        "prev_leader": vi(view, "leader"),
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
        "prev_obj": vi(view, "obj"),
        "prev_leader": vi(view, "leader"),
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
    if vi(view, "mem_obj") == obj:
        assign["mem_obj"] = NO_OBJECT
    return assign


def lead_granted(view: View) -> Assign:
    """Lead the object whose claim the arbiter granted."""
    o = (
        vi(view, "claim_obj"),
        vf(view, "claim_x"),
        vf(view, "claim_y"),
        vi(view, "claim_k"),
        vf(view, "claim_v"),
    )
    return _lead(view, o, vi(view, "claim_term"))


def lead_local(view: View) -> Assign:
    """Lead an object this robot arbitrates itself and finds free (its table records it)."""
    o = candidate(view) if f.role(view) == EXPLORE else _better(view, local=True)
    assert o is not None
    term = vi(view, "claim_term") + 1
    claims = (*without(vt(view, "claims"), o.id, 3), float(o.id), float(view.robot), term)
    return {**_lead(view, (o.id, o.x, o.y, o.k, o.v), term), "claim_term": term, "claims": claims}


def resign_prev(view: View) -> list[Outgoing]:
    """Tell the leader of the role just left that this robot is no longer committed."""
    leader, obj = vi(view, "prev_leader"), vi(view, "prev_obj")
    if leader in (NO_OBJECT, view.robot) or is_lost(view, leader):
        return []
    return [msg("resign", leader, {"j": obj})]


# -- AttachLead ----------------------------------------------------------------------------------


def offer_due(view: View) -> bool:
    """Open slots and an offer period since the last offer."""
    due = view.now_s >= vf(view, "offer_t") + cfg(view).offer_period_s
    return due and open_slots(view) > 0


def offered(view: View) -> Assign:
    """Note the time of this offer."""
    return {"offer_t": view.now_s}


def offer(view: View) -> list[Outgoing]:
    """Broadcast the role on offer (not reliably: it repeats every offer period)."""
    return [msg("offer", BROADCAST, object_data(view, open_slots(view)), reliable=False)]


def bid(view: View) -> Assign:
    """Record a bid; a robot already counted (its recruit crossed this bid) bids no more."""
    if open_slots(view) <= 0 or float(sender(view)) in vt(view, "committed"):
        return {}
    bids = vt(view, "bids")
    assign: Assign = {"bids": (*without(bids, sender(view), 2), sender(view), md(view, "mu"))}
    if not bids:
        assign["bid_due"] = view.now_s + cfg(view).bid_window_s
    return assign


def bid_refused(view: View) -> list[Outgoing]:
    """A full object declines a new volunteer."""
    counted = float(sender(view)) in vt(view, "committed")
    if open_slots(view) > 0 or counted:
        return []
    return [msg("decline", sender(view), {"j": int(md(view, "j"))}, reliable=False)]


def hire_due(view: View) -> bool:
    """Bids in hand and the bidding window over."""
    return bool(vt(view, "bids")) and view.now_s >= vf(view, "bid_due")


def hire(view: View) -> Assign:
    """Recruit the highest bids (ties to the lower id) for the open slots."""
    bids = vt(view, "bids")
    ranked = sorted((-bids[i + 1], int(bids[i])) for i in range(0, len(bids), 2))
    chosen = tuple(float(r) for _, r in ranked[: max(0, open_slots(view))])
    rejected = tuple(float(r) for _, r in ranked[len(chosen) :])
    committed = (*vt(view, "committed"), *chosen)
    return {
        "committed": committed,
        "hired": chosen,
        "rejected": rejected,
        "bids": (),
        "missing": vi(view, "ok") - 1 - len(committed),
    }


def send_hire(view: View) -> list[Outgoing]:
    """Recruits (reliable), declines, and a last offer with m = 0 once the object is full."""
    missing = vi(view, "missing")
    out = [msg("recruit", r, object_data(view, missing)) for r in ids(vt(view, "hired"))]
    obj = vi(view, "obj")
    out += [msg("decline", r, {"j": obj}, False) for r in ids(vt(view, "rejected"))]
    if missing == 0:
        out.append(msg("offer", BROADCAST, object_data(view, 0), reliable=False))
    return out


def drop(view: View) -> Assign:
    """A committed robot resigned: free its slot."""
    committed = _remove(vt(view, "committed"), sender(view))
    return {
        "committed": committed,
        "attached": _remove(vt(view, "attached"), sender(view)),
        "missing": vi(view, "ok") - 1 - len(committed),
    }


def count_attached(view: View) -> Assign:
    """A committed robot is at its place."""
    attached = _remove(vt(view, "attached"), sender(view))
    return {"attached": (*attached, float(sender(view)))}


def team_ready(view: View) -> bool:
    """The leader is at its place and every other robot it needs reported attached."""
    need = vi(view, "ok") - 1
    ready = len(vt(view, "attached")) >= need and len(vt(view, "committed")) == need
    return ready and f.in_place(view)


def start_transport(view: View) -> Assign:
    """The next term of go/hold."""
    return {"go_term": vi(view, "go_term") + 1, "missing": 0}


def send_team(name: str) -> Callable[[View], list[Outgoing]]:
    """Send `name` (go or hold, with the term) to every robot the leader counts."""

    def send(view: View) -> list[Outgoing]:
        data: dict[str, Scalar] = {"j": vi(view, "obj"), "t": vi(view, "go_term")}
        return [msg(name, r, data) for r in ids(vt(view, "committed"))]

    return send


def leave_lead(view: View) -> Assign:
    """Give up an object nobody is committed to: release the claim, remember the object."""
    obj = vi(view, "obj")
    assign: Assign = {
        **take_recruit(view),
        "mem_obj": obj,
        "mem_x": vf(view, "ox"),
        "mem_y": vf(view, "oy"),
        "prev_term": vi(view, "lead_term"),
        "prev_leader": NO_OBJECT,
        "committed": (),
        "attached": (),
        "bids": (),
    }
    if arbiter(view, obj) == view.robot:
        assign["claims"] = without(vt(view, "claims"), obj, 3)
    return assign


def send_unclaim(view: View) -> list[Outgoing]:
    """Release the claim at the arbiter, with its term (a late release spares a newer claim)."""
    obj = vi(view, "prev_obj")
    if arbiter(view, obj) == view.robot:
        return []
    return [msg("unclaim", arbiter(view, obj), {"j": obj, "t": vi(view, "prev_term")})]


def abort(view: View) -> Assign:
    """A resignation crossed the go: back to AttachLead, next term."""
    return {**drop(view), "go_term": vi(view, "go_term") + 1}


# -- Attach and Approach -------------------------------------------------------------------------


def report_due(view: View) -> bool:
    """At its place on the rim and not yet told the leader."""
    return f.in_place(view) and not view.vars["reported"]


def reported(view: View) -> Assign:
    """The place has been reported."""
    return {"reported": True}


def report(view: View) -> list[Outgoing]:
    """Tell the leader this robot is at its place."""
    return [msg("attached", vi(view, "leader"), {"j": vi(view, "obj")})]


def no_room(view: View) -> bool:
    """In Attach for place_timeout_s and still not at a place on the rim (none it can reach)."""
    late = view.now_s > vf(view, "role_t") + cfg(view).place_timeout_s
    return late and not view.vars["reported"]


def cannot_latch(view: View) -> bool:
    """A carrier (not the leader) that has not latched its arm for place_timeout_s."""
    late = view.now_s > vf(view, "role_t") + cfg(view).place_timeout_s
    return late and vi(view, "leader") != view.robot and not f.grasping(view)


def quit_object(view: View) -> Assign:
    """Give the object up (its leader will hear a resignation) and leave it be for a while."""
    return {
        "prev_obj": vi(view, "obj"),
        "prev_leader": vi(view, "leader"),
        "ignore": ignore(view, vi(view, "obj")),
        "obj": NO_OBJECT,
        "leader": NO_OBJECT,
        "reported": False,
    }


def target_sensed(view: View) -> bool:
    """The object being approached is in sight."""
    return f.seen(view, vi(view, "obj")) is not None


def _better(view: View, *, local: bool) -> ObjectSeen | None:
    """An object in sight whose AttachLead role beats this approach by more than τ."""
    if vi(view, "claim_obj") != NO_OBJECT or vol_pending(view) or not settled(view):
        return None
    o = candidate(view)
    if o is None or local_free(view, o) != local:
        return None
    if not local and arbiter(view, o.id) == view.robot:
        return None  # this robot's own table gives it a leader
    bid = f.utility(view, o.v, o.k - 1, f.distance_to(view, o.x, o.y))
    return o if bid - f.current_utility(view) > cfg(view).tau else None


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
    """The carried object vanished by the goal: delivered and retired."""
    return f.seen(view, vi(view, "obj")) is None and f.at_goal(view)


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
    x, y = f.target_xy(view)
    t = view.now_s + cfg(view).stuck_s
    assign: Assign = {"role": TRANSPORT, "role_t": view.now_s, "carry_x": x, "carry_y": y}
    return Effect({**assign, "carry_t": t, "detour": 0, "detours": 0, "pause_until": 0.0})


def watch_due(view: View) -> bool:
    """Time for the watchdog's look at how far the object went."""
    return view.now_s >= vf(view, "carry_t")


def watch(view: View) -> Assign:
    """A stalled carry detours sideways, each time longer; still stalled, it pauses.

    All carriers act alike: their watchdogs started within a tick of each other and the side
    comes from the object's id and the number of pauses so far, which they share. A detour
    keeps to one side (round a crowd, not back and forth in front of it); a pause (pulling
    nothing, still holding) lets a robot pinned against the object get away, and the next
    detours take the other side.
    """
    c = cfg(view)
    o = f.seen(view, vi(view, "obj"))
    x, y = (o.x, o.y) if o is not None else (vf(view, "carry_x"), vf(view, "carry_y"))
    assign: Assign = {"carry_x": x, "carry_y": y, "carry_t": view.now_s + c.stuck_s}
    stalled = math.hypot(x - vf(view, "carry_x"), y - vf(view, "carry_y")) < c.stuck_m
    if not stalled:
        assign["detours"] = 0
    if view.now_s >= vf(view, "detour_until"):
        assign["detour"] = 0
    if not stalled or vi(view, "detour") != 0 or view.now_s < vf(view, "pause_until"):
        return assign
    count, pauses = vi(view, "detours") + 1, vi(view, "pauses")
    if count > MAX_DETOURS:
        assign.update(detours=0, pauses=pauses + 1, pause_until=view.now_s + 2 * c.detour_s)
        return assign
    side = 1 if (vi(view, "obj") + pauses) % 2 else -1
    until = view.now_s + c.detour_s * count
    assign.update(detour=side, detours=count, detour_until=until)
    return assign


# -- a lost peer ---------------------------------------------------------------------------------


def _has_lost(t: tuple[float, ...], lost: tuple[float, ...]) -> bool:
    return any(x in lost for x in t)


def member_lost(view: View) -> bool:
    """The leader counts (or has as attached) a robot it knows is lost."""
    lost = vt(view, "lost")
    if not lost:
        return False
    return _has_lost(vt(view, "committed"), lost) or _has_lost(vt(view, "attached"), lost)


def drop_lost(view: View) -> Assign:
    """Free the slots of the lost robots, and offer them at once."""
    lost = vt(view, "lost")
    committed = tuple(x for x in vt(view, "committed") if x not in lost)
    return {
        "committed": committed,
        "attached": tuple(x for x in vt(view, "attached") if x not in lost),
        "missing": vi(view, "ok") - 1 - len(committed),
        "offer_t": NONE,
    }


def carrier_lost(view: View) -> bool:
    """A carrying leader lost one of its carriers: the object cannot move with fewer."""
    return vi(view, "leader") == view.robot and member_lost(view)


def halt(view: View) -> Assign:
    """Transport → AttachLead: free the lost carriers' slots, the next term of go/hold."""
    return {**drop_lost(view), "go_term": vi(view, "go_term") + 1}


def leader_lost(view: View) -> bool:
    """The leader this robot is committed to, or carries with, is lost."""
    leader = vi(view, "leader")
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
    obj = vi(view, "obj")
    if vi(view, "mem_obj") == NO_OBJECT and obj != NO_OBJECT:
        x, y = f.target_xy(view)
        assign.update(mem_obj=obj, mem_x=x, mem_y=y)
    return assign


def _claim_here(view: View) -> bool:
    j = vi(view, "claim_obj")
    return j != NO_OBJECT and arbiter(view, j) == view.robot and not in_grace(view, j)


def claim_here_free(view: View) -> bool:
    """In Claim, with a claim that this robot now arbitrates itself (its arbiter was lost),
    the grace over and no other leader recorded: it leads."""
    return _claim_here(view) and table_leader(view, vi(view, "claim_obj")) in (
        NO_OBJECT,
        view.robot,
    )


def claim_here_taken(view: View) -> bool:
    """As `claim_here_free`, but another leader re-registered the object: join it."""
    return _claim_here(view) and table_leader(view, vi(view, "claim_obj")) not in (
        NO_OBJECT,
        view.robot,
    )


def lead_here(view: View) -> Assign:
    """Lead the object of the claim this robot grants itself (recorded in its table)."""
    j, term = vi(view, "claim_obj"), vi(view, "claim_term")
    claims = (*without(vt(view, "claims"), j, 3), float(j), float(view.robot), float(term))
    return {**lead_granted(view), "claims": claims}


def join_here(view: View) -> Assign:
    """Volunteer to the leader this robot's table records for the object it claimed."""
    j = vi(view, "claim_obj")
    leader = table_leader(view, j)
    return {"claim_obj": NO_OBJECT, "vol_obj": j, "vol_leader": leader, "vol_t": view.now_s}
