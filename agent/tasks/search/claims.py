"""Claims on objects, and what every role answers.

Finding an object and claiming it (Explore's random walk and discovery, Claim); arbitrating
claims, as the arbiter of an object (``team[j % n]``, or the next survivor); hearing offers and
volunteering; and what every robot does when a peer is lost: forget it, and take over as
arbiter (the failover). Also the helpers `agent.tasks.search.teamwork` builds on: reading the
received message, composing one, and the tables a variable holds (a robot's claims as arbiter,
its ignore list, the peers it knows are lost), flat tuples of floats, the only sequence a
variable may hold.

All are guards, resets and sends of the automaton (`agent.tasks.search.automaton`, which
explains the protocol): plain functions of a View.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from agent.automaton.model import Outgoing, Value, View, per_state
from agent.tasks.search.flows import (
    APPROACH,
    ATTACH,
    CLAIM,
    EXPLORE,
    LEAD,
    TRANSPORT,
    SearchConfig,
    cfg,
    current_utility,
    distance_to,
    inward_heading,
    local_claims,
    near_wall_heading,
    obs_of,
    role,
    seen,
    utility,
)
from wire.body import NO_OBJECT, ObjectSeen
from wire.messages import BROADCAST, Scalar

NONE = float("-inf")  # "never", for times
PEER_LOST = "peer_lost"  # injected by team mode's failure detector (`agent.process`)
Assign = dict[str, Value]


# -- messages ------------------------------------------------------------------------------------


def md(view: View, key: str) -> Any:
    """A field of the received message's data."""
    assert view.msg is not None
    return view.msg.data[key]


def sender(view: View) -> int:
    """Who sent the received message."""
    assert view.msg is not None
    return view.msg.sender


def msg(name: str, dest: int, data: Mapping[str, Scalar], reliable: bool = True) -> Outgoing:
    """An event to send (reliable unless said otherwise)."""
    return Outgoing(name, dest, data=data, reliable=reliable)


def object_data(view: View, missing: int) -> dict[str, Scalar]:
    """An offer's (or a recruit's) description of this robot's object and its open slots."""
    return {
        "j": view.int_var("obj"),
        "x": view.float_var("ox"),
        "y": view.float_var("oy"),
        "k": view.int_var("ok"),
        "v": view.float_var("ov"),
        "m": missing,
    }


# -- tables --------------------------------------------------------------------------------------


def arbiter(view: View, obj: int) -> int:
    """The team member that arbitrates claims on `obj`: ``team[obj % n]``, or, once that one
    is lost, the next member in team order (cyclically) that this robot does not know lost.
    A robot once lost arbitrates nothing again, even once it is back (see `is_lost`).

    With a limited radio (`local_claims`) every robot is its own arbiter: see `local_free`."""
    c = cfg(view)
    if local_claims(c):
        return view.robot
    team = c.team
    lost = view.tuple_var("lost")
    if not lost:
        return team[obj % len(team)]
    return arbiter_among(team, lost, obj, view.tuple_var("epochs"))


def arbiter_among(
    team: tuple[int, ...], lost: tuple[float, ...], obj: int, epochs: tuple[float, ...] = ()
) -> int:
    """The arbiter of `obj` once the robots in `lost` are gone (see `arbiter`); should every
    robot have been lost once, the first of those that are back (`epochs`) arbitrates."""
    n = len(team)
    for step in range(n):
        r = team[(obj + step) % n]
        if float(r) not in lost:
            return r
    for step in range(n):
        r = team[(obj + step) % n]
        if row_of(epochs, r, 2) is not None:
            return r
    return team[obj % n]


def in_grace(view: View, obj: int) -> bool:
    """This robot may not grant `obj` yet: it took over arbitration less than handover_s ago
    and `obj` is not one of its own (``team[obj % n]``; it records re-registrations of `obj`
    but grants no new claim), or `obj`'s leader was lost lately (`quiet`)."""
    if quiet(view, obj):
        return True
    if view.now_s >= view.float_var("grace_until"):
        return False
    team = cfg(view).team
    return team[obj % len(team)] != view.robot


def quiet(view: View, obj: int) -> bool:
    """`obj`'s leader was lost less than lease_s + handover_s ago (as this robot learnt it):
    its team may still be on it. A member that was stopped holds its commitment until its own
    lease ends (it is not lost, so nobody released it), and one that runs lets go when it
    learns of the loss, within the detectors' spread; granted at once, the object had more
    robots than it needs (chaos ``--replay 6:979 --family search``: a carrier paused as its
    leader was killed)."""
    row = row_of(view.tuple_var("quiet"), obj, 2)
    return row is not None and view.now_s < row[1]


def is_lost(view: View, robot: int) -> bool:
    """This robot has been told that `robot` is lost and has not taken it back since (a lost
    robot that resumes comes back through `agent.tasks.search.lease`; it has an epoch then)."""
    lost = view.tuple_var("lost")
    if not lost or float(robot) not in lost:
        return False
    return row_of(view.tuple_var("epochs"), robot, 2) is None


def lost_now(view: View) -> tuple[float, ...]:
    """The peers this robot counts as lost now (told lost, not back)."""
    epochs = view.tuple_var("epochs")
    return tuple(x for x in view.tuple_var("lost") if row_of(epochs, int(x), 2) is None)


def row_of(t: tuple[float, ...], key: int, width: int) -> tuple[float, ...] | None:
    """The row keyed `key` of a flat table of `width`-wide rows (None if there is none)."""
    for i in range(0, len(t), width):
        if int(t[i]) == key:
            return t[i : i + width]
    return None


def epoch_of(view: View, robot: int) -> float | None:
    """When `robot`'s current epoch began for this robot: its messages sent before are stale
    (None: no epoch, every message of a peer that is not lost counts)."""
    row = row_of(view.tuple_var("epochs"), robot, 2)
    return None if row is None else row[1]


def resuming(view: View) -> bool:
    """This step comes after a stretch longer than the lease in which this robot was not
    stepped (stopped, or its host did not run it): every claim it held has lapsed, and its
    peers may have declared it lost (`agent.tasks.search.lease`)."""
    return view.dt_s > cfg(view).lease_s


def is_out(view: View) -> bool:
    """This robot's claims lapsed and it waits for its peers to take it back: it takes part
    in nothing, reads nothing but the rejoin handshake and holds no object."""
    return bool(view.vars["out"])


def table_leader(view: View, obj: int) -> int:
    """The leader this robot's arbiter table gives for `obj` (NO_OBJECT if none)."""
    t = view.tuple_var("claims")
    for i in range(0, len(t), 3):
        if int(t[i]) == obj:
            return int(t[i + 1])
    return NO_OBJECT


def without(t: tuple[float, ...], key: int, width: int) -> tuple[float, ...]:
    """A flat table of `width`-wide rows without the rows keyed `key`."""
    out: list[float] = []
    for i in range(0, len(t), width):
        if int(t[i]) != key:
            out.extend(t[i : i + width])
    return tuple(out)


def ignored(view: View, obj: int) -> bool:
    """True while `obj` is on this robot's ignore list."""
    t = view.tuple_var("ignore")
    return any(int(t[i]) == obj and t[i + 1] > view.now_s for i in range(0, len(t), 2))


def ignore(view: View, obj: int) -> tuple[float, ...]:
    """The ignore list with `obj` added for ignore_s (expired entries dropped)."""
    t = view.tuple_var("ignore")
    kept: list[float] = []
    for i in range(0, len(t), 2):
        if int(t[i]) != obj and t[i + 1] > view.now_s:
            kept += [t[i], t[i + 1]]
    return (*kept, float(obj), view.now_s + cfg(view).ignore_s)


def ids(t: tuple[float, ...]) -> list[int]:
    """Robot ids stored as floats."""
    return [int(x) for x in t]


def vol_pending(view: View) -> bool:
    """This robot stands by a volunteer it sent less than vol_timeout_s ago."""
    if view.int_var("vol_obj") == NO_OBJECT:
        return False
    return view.now_s <= view.float_var("vol_t") + cfg(view).vol_timeout_s


# -- finding objects -----------------------------------------------------------------------------


def candidate(view: View) -> ObjectSeen | None:
    """The nearest object in sight that this robot neither holds nor ignores.

    A remembered object waits until the role taken instead of it is over (back in Explore).
    """
    objects = obs_of(view).objects
    if not objects or is_out(view):
        return None
    best, best_d = None, math.inf
    own = view.int_var("obj")
    mem = view.int_var("mem_obj") if role(view) != EXPLORE else NO_OBJECT
    for o in objects:
        if o.id in (own, mem) or ignored(view, o.id):
            continue
        d = distance_to(view, o.x, o.y)
        if d < best_d:
            best, best_d = o, d
    return best


def local_free(view: View, o: ObjectSeen) -> bool:
    """This robot arbitrates `o`, its table gives it no leader (but maybe this robot) and no
    handover grace keeps it from granting `o`.

    With a limited radio (`local_claims`) a fixed arbiter may be out of reach, so no object is
    free at sight: a finder claims it by a broadcast to the robots near it and listens for
    ``claim_window_s`` (`agent.tasks.search.teamwork.claim_here_free`). The object's leader, or
    an earlier claimer (earlier claim, then lower id), answers ``taken`` (`may_arbitrate`);
    silence makes the finder the leader. A robot sees an object within its sensing radius of
    the object's rim, and a leader stays by its object, so the robots that can claim or lead
    one object lie within 2 x (sensing radius + object radius) of each other: the binding
    requires the radio to reach that far. Safe while no claim or answer is lost."""
    if local_claims(cfg(view)):
        return False
    return (
        arbiter(view, o.id) == view.robot
        and table_leader(view, o.id) in (NO_OBJECT, view.robot)
        and not in_grace(view, o.id)
    )


def found_free(view: View) -> bool:
    """An object in sight that this robot arbitrates and nobody leads."""
    o = candidate(view)
    return o is not None and local_free(view, o)


def found_other(view: View) -> bool:
    """An object in sight to claim through its arbiter (or to join, if it has a leader)."""
    o = candidate(view)
    return o is not None and not local_free(view, o)


def claim_of(view: View, o: ObjectSeen) -> Assign:
    """Variables of a claim on `o` (its term the next of this robot's claim counter)."""
    return {
        "claim_obj": o.id,
        "claim_x": o.x,
        "claim_y": o.y,
        "claim_k": o.k,
        "claim_v": o.v,
        "claim_t": view.now_s,
        "claim_term": view.int_var("claim_term") + 1,
    }


def start_claim(view: View) -> Assign:
    """Explore → Claim: claim the object found; if this robot's table names a leader, join.

    A robot that arbitrates the object but may not grant it yet (a handover grace) keeps the
    claim to itself: `claim_here` settles it once the grace is over.
    """
    o = candidate(view)
    assert o is not None
    assign: Assign = {
        **claim_of(view, o),
        "obj": o.id,
        "ox": o.x,
        "oy": o.y,
        "ok": o.k,
        "ov": o.v,
        "vol_obj": NO_OBJECT,
        "vol_leader": NO_OBJECT,
    }
    leader = table_leader(view, o.id)
    local = local_claims(cfg(view))
    if arbiter(view, o.id) == view.robot and leader != NO_OBJECT and not local:  # join it
        assign.update(claim_obj=NO_OBJECT, vol_obj=o.id, vol_t=view.now_s, vol_leader=leader)
    if view.int_var("mem_obj") == o.id:
        assign["mem_obj"] = NO_OBJECT
    return assign


def join_bid(view: View) -> float:
    """The bid of a robot that found an object with a leader: μ of attaching to it."""
    o = seen(view, view.int_var("obj"))
    d = distance_to(view, o.x, o.y) if o is not None else 0.0
    return utility(view, view.float_var("ov"), view.int_var("ok") - 2, d)


def send_claim(view: View) -> list[Outgoing]:
    """Claim through the arbiter; or, knowing the leader, volunteer to it."""
    if view.int_var("claim_obj") != NO_OBJECT:
        return send_claim_msg(view)
    data: dict[str, Scalar] = {"j": view.int_var("vol_obj"), "mu": join_bid(view)}
    return [msg("volunteer", view.int_var("vol_leader"), data, reliable=False)]


def send_claim_msg(view: View) -> list[Outgoing]:
    """The pending claim, to its object's arbiter (none when that is this robot)."""
    obj = view.int_var("claim_obj")
    data: dict[str, Scalar] = {"j": obj, "t": view.int_var("claim_term")}
    if local_claims(cfg(view)):  # to the robots near the object (see `local_free`)
        return [msg("claim", BROADCAST, data, reliable=False)]
    dest = arbiter(view, obj)
    if dest == view.robot:
        return []
    return [msg("claim", dest, data)]


def claim_over(view: View) -> bool:
    """The claim or the join went unanswered for too long; or the claim is this robot's to
    settle (its arbiter was lost) and the object is out of sight (`granted_ok`)."""
    j = view.int_var("claim_obj")
    if j != NO_OBJECT:
        if view.now_s > view.float_var("claim_t") + cfg(view).claim_timeout_s:
            return True
        mine = arbiter(view, j) == view.robot and not in_grace(view, j)
        return mine and seen(view, j) is None and table_leader(view, j) in (NO_OBJECT, view.robot)
    return not vol_pending(view)


def give_up(view: View) -> Assign:
    """Claim → Explore: leave the object alone for a while."""
    return {
        "ignore": ignore(view, view.int_var("obj")),
        "obj": NO_OBJECT,
        "claim_obj": NO_OBJECT,
        "vol_obj": NO_OBJECT,
        "vol_leader": NO_OBJECT,
    }


def forget_due(view: View) -> bool:
    """Back where the remembered object was, and it is not there (someone delivered it)."""
    mem = view.int_var("mem_obj")
    if mem == NO_OBJECT:
        return False
    reach = cfg(view).sensing_m - 0.5
    near = distance_to(view, view.float_var("mem_x"), view.float_var("mem_y")) < reach
    return near and seen(view, mem) is None


def forget(view: View) -> Assign:
    """Drop the remembered object."""
    return {"mem_obj": NO_OBJECT}


def turn_due(view: View) -> bool:
    """Time to redraw the random walk's heading, or a wall ahead."""
    return view.now_s >= view.float_var("turn_t") or near_wall_heading(view)


def turn(view: View) -> Assign:
    """A new heading (inwards at a wall) and the time of the next redraw."""
    c = cfg(view)
    if near_wall_heading(view):
        heading = inward_heading(view)
    else:
        heading = view.float_var("heading") + view.rng.uniform(-1.5, 1.5)
    return {"heading": heading, "turn_t": view.now_s + view.rng.uniform(c.turn_s_min, c.turn_s_max)}


# -- claims, as arbiter and as claimer (every role) ------------------------------------------------


def may_arbitrate(view: View) -> bool:
    """The received claim is on an object this robot arbitrates and may grant now; with a
    limited radio, on the object this robot leads or claimed first (see `local_free`)."""
    j = int(md(view, "j"))
    if local_claims(cfg(view)):
        return _local_claimant(view, j)
    return arbiter(view, j) == view.robot and not in_grace(view, j)


def _local_claimant(view: View, j: int) -> bool:
    """This robot leads `j`, is in its leader's team on it, or claims it with the earlier claim
    (time, then id).

    A team's members answer for their leader: they are at the object (or on their way to it),
    within range of whoever sees it, where the leader may not be (one kept from its place, say,
    that drifted away from its object while its team waited docked)."""
    assert view.msg is not None
    if view.int_var("obj") == j and (leads(view) or _in_team(view)):
        return True
    mine = (view.float_var("claim_t"), view.robot)
    return (
        role(view) == CLAIM
        and view.int_var("claim_obj") == j
        and mine
        < (
            view.msg.t_s,
            sender(view),
        )
    )


def arbitrate(view: View) -> Assign:
    """Record the claim when the object has no leader (or this claimer leads it already); with
    a limited radio, nothing (the answer is always ``taken``)."""
    j = int(md(view, "j"))
    if local_claims(cfg(view)):
        return {}
    if table_leader(view, j) in (NO_OBJECT, sender(view)):
        row = (float(j), float(sender(view)), float(md(view, "t")))
        return {"claims": (*without(view.tuple_var("claims"), j, 3), *row)}
    return {}


def _without_claimer(t: tuple[float, ...], obj: int | None, claimer: int) -> tuple[float, ...]:
    """Deferred claims (object, claimer, term) without `claimer`'s (on `obj`, or on any)."""
    out: list[float] = []
    for i in range(0, len(t), 3):
        if int(t[i + 1]) != claimer or (obj is not None and int(t[i]) != obj):
            out.extend(t[i : i + 3])
    return tuple(out)


def defer_claim(view: View) -> Assign:
    """A claim this robot may not answer yet: in a handover grace, or sent by a robot that
    already knows of a loss which makes this robot the arbiter. Answered by `answer_deferred`
    once this robot arbitrates the object and its grace is over."""
    if local_claims(cfg(view)):  # another robot's claim, on an object this one has no say on
        return {}
    j, r = int(md(view, "j")), sender(view)
    rows = _without_claimer(view.tuple_var("deferred"), j, r)
    return {"deferred": (*rows, float(j), float(r), float(md(view, "t")))}


def register(view: View) -> Assign:
    """A leader re-registers its claim after its arbiter was lost: record it unless the table
    names another leader (it does not, when the grace outlasts the spread of detections)."""
    j = int(md(view, "j"))
    if table_leader(view, j) not in (NO_OBJECT, sender(view)):
        return {}
    row = (float(j), float(sender(view)), float(md(view, "t")))
    return {"claims": (*without(view.tuple_var("claims"), j, 3), *row)}


def deferred_due(view: View) -> bool:
    """A deferred claim this robot may now answer."""
    t = view.tuple_var("deferred")
    if not t:
        return False
    for i in range(0, len(t), 3):
        j = int(t[i])
        if arbiter(view, j) == view.robot and not in_grace(view, j):
            return True
    return False


def answer_deferred(view: View) -> Assign:
    """Arbitrate the deferred claims now due, in the order they came (the first one wins)."""
    t, claims = view.tuple_var("deferred"), view.tuple_var("claims")
    kept: list[float] = []
    answers: list[float] = []
    for i in range(0, len(t), 3):
        j, r, term = int(t[i]), int(t[i + 1]), t[i + 2]
        if arbiter(view, j) != view.robot or in_grace(view, j):
            kept.extend(t[i : i + 3])
            continue
        leader = NO_OBJECT
        for k in range(0, len(claims), 3):
            if int(claims[k]) == j:
                leader = int(claims[k + 1])
        if leader in (NO_OBJECT, r):
            claims = (*without(claims, j, 3), float(j), float(r), term)
            leader = r
        answers.extend((float(j), float(r), term, float(leader)))
    return {"deferred": tuple(kept), "claims": claims, "answers": tuple(answers)}


def send_deferred(view: View) -> list[Outgoing]:
    """The answers `answer_deferred` decided on: granted, or taken naming the leader."""
    t = view.tuple_var("answers")
    out = []
    for i in range(0, len(t), 4):
        j, r, term, leader = int(t[i]), int(t[i + 1]), int(t[i + 2]), int(t[i + 3])
        data = grant_data(view, j, term, leader)
        out.append(msg("granted" if leader == r else "taken", r, data))
    return out


def _in_team(view: View) -> bool:
    """This robot is committed to a leader of its object (Approach, Attach, or carrying it)."""
    r = role(view)
    return r in (APPROACH, ATTACH, TRANSPORT) and view.int_var("leader") not in (
        NO_OBJECT,
        view.robot,
    )


def answer_claim(view: View) -> list[Outgoing]:
    """granted (to the object's leader) or taken (naming the leader; with a limited radio,
    this robot if it leads the object or claimed it first, else the leader of its team)."""
    j = int(md(view, "j"))
    if local_claims(cfg(view)):
        leader = view.int_var("leader") if _in_team(view) else view.robot
    else:
        leader = table_leader(view, j)
    data = grant_data(view, j, int(md(view, "t")), leader)
    return [msg("granted" if leader == sender(view) else "taken", sender(view), data)]


def release(view: View) -> Assign:
    """Drop a claim its leader gave up, if it is still the claim of that term."""
    j, t = int(md(view, "j")), view.tuple_var("claims")
    for i in range(0, len(t), 3):
        if int(t[i]) == j and int(t[i + 1]) == sender(view) and int(t[i + 2]) == md(view, "t"):
            return {"claims": t[:i] + t[i + 3 :]}
    return {}


def answers_claim(view: View) -> bool:
    """The received answer is to this robot's pending claim (its object and term)."""
    mine = md(view, "j") == view.int_var("claim_obj") and md(view, "t") == view.int_var(
        "claim_term"
    )
    return bool(mine)


def granted_ok(view: View) -> bool:
    """The grant answers this robot's pending claim, and, if the arbiter asks for it
    (`grant_data`), the object is in sight."""
    if role(view) not in (CLAIM, APPROACH) or not answers_claim(view):
        return False
    assert view.msg is not None
    return not view.msg.data.get("s") or seen(view, int(md(view, "j"))) is not None


def grant_data(view: View, j: int, term: int, leader: int) -> dict[str, Scalar]:
    """What an answer to a claim says: the object, the claim's term, its leader; and ``s``
    from an arbiter that knows of a loss. Without losses an object's claim leaves the table
    only when its leader gives the object up undelivered, so the table remembers the leader
    of every object delivered; a lost leader's claims are dropped (and a new arbiter's table
    lacks what the lost one knew), so such an arbiter may grant an object that was delivered
    just before: delivered objects vanish from sight, and ``s`` asks the claimer to take the
    grant only if it sees the object."""
    data: dict[str, Scalar] = {"j": j, "t": term, "l": leader}
    if view.tuple_var("lost"):
        data["s"] = 1
    return data


def drop_granted(view: View) -> Assign:
    """A grant this robot will not take: if it answers its pending claim (the arbiter asked
    for the object in sight, and it is not), the claim is over (a robot in Claim gives the
    object up)."""
    if role(view) in (CLAIM, APPROACH) and answers_claim(view):
        return {"claim_obj": NO_OBJECT}
    return {}


def taken(view: View) -> Assign:
    """The object has a leader: a robot in Claim volunteers to it; one in Approach moves on.

    A leader this robot knows lost means the arbiter has not heard of the loss yet: claim
    again (next term), until it has and releases the lost leader's claim.
    """
    j = int(md(view, "j"))
    if j != view.int_var("claim_obj") or md(view, "t") != view.int_var("claim_term"):
        return {}
    if is_lost(view, int(md(view, "l"))):
        return {"claim_term": view.int_var("claim_term") + 1}
    if role(view) == CLAIM:
        leader = int(md(view, "l"))
        return {"claim_obj": NO_OBJECT, "vol_obj": j, "vol_leader": leader, "vol_t": view.now_s}
    return {"claim_obj": NO_OBJECT, "ignore": ignore(view, j)}


def send_taken(view: View) -> list[Outgoing]:
    """After `taken`: the claim again (the leader named is lost), or the volunteer to join."""
    if is_lost(view, int(md(view, "l"))) and md(view, "j") == view.int_var("claim_obj"):
        if view.int_var("claim_term") == int(md(view, "t")) + 1:
            return send_claim_msg(view)
        return []
    return send_join(view)


def send_join(view: View) -> list[Outgoing]:
    """A robot in Claim told the object's leader: volunteer to it."""
    if role(view) != CLAIM or view.float_var("vol_t") != view.now_s:
        return []
    data: dict[str, Scalar] = {"j": view.int_var("vol_obj"), "mu": join_bid(view)}
    return [msg("volunteer", view.int_var("vol_leader"), data, reliable=False)]


def unclaim_stale(view: View) -> list[Outgoing]:
    """A grant nobody waits for any more: give the claim back at once."""
    data: dict[str, Scalar] = {"j": int(md(view, "j")), "t": int(md(view, "t"))}
    return [msg("unclaim", sender(view), data)]


# -- volunteering (every role) ------------------------------------------------------------------


def settled(view: View) -> bool:
    """Explore, or a role taken at least settle_s ago: only then are new roles weighed.

    Without it, two robots each one short of a team could swap teams for ever at τ = 0.
    """
    return role(view) == EXPLORE or view.now_s >= view.float_var("role_t") + cfg(view).settle_s


def _may_volunteer(view: View) -> bool:
    v = view.vars
    r = v["role"]
    if r in (TRANSPORT, CLAIM) or (r == LEAD and v["committed"]):
        return False
    return v["claim_obj"] == NO_OBJECT and not vol_pending(view) and settled(view)


@per_state  # every offer heard asks it: the answer changes only with the robot's state
def _bidder(view: View) -> tuple[float, float, float] | None:
    """This robot's side of any bid it would make now: where it stands and μ of the role it
    performs; None if it may not volunteer at all."""
    if not _may_volunteer(view):
        return None
    pose = obs_of(view).pose
    return pose[0], pose[1], current_utility(view)


def hear_offer(view: View) -> Assign:
    """Track the own leader's open slots; volunteer when μ_new − μ_cur > τ. An arbiter by
    failover also learns the leader from the offer (`registered_by_offer`)."""
    # Every robot hears every offer: most change nothing, so the common case is kept cheap.
    registered = registered_by_offer(view) if view.vars["lost"] else {}
    answer = _answer_offer(view)
    return {**registered, **answer} if registered else answer


def _answer_offer(view: View) -> Assign:
    event = view.msg
    assert event is not None
    data, v = event.data, view.vars
    j, m = int(data["j"]), int(data["m"])
    if j == v["obj"]:
        if event.sender == v["leader"] and v["role"] != LEAD:
            return {"missing": m}
        return {}
    if m <= 0:
        return {}
    bidder = _bidder(view)
    if bidder is None:
        return {}
    px, py, mu_now = bidder
    x, y = float(data["x"]), float(data["y"])
    c = cfg(view)
    d, reach_m = math.hypot(x - px, y - py), recruit_reach_m(c, j)  # as `distance_to`
    if d > reach_m:
        return _head_for(view, x, y, d - reach_m)
    bid = utility(view, float(data["v"]), m - 1, d)
    if bid - mu_now <= c.tau:
        return {}
    return {"vol_obj": j, "vol_leader": event.sender, "vol_t": view.now_s, "vol_mu": bid}


def _head_for(view: View, x: float, y: float, gap_m: float) -> Assign:
    """An explorer that hears an offer from beyond its recruit reach walks towards the object
    (until it is near enough to volunteer, at a later offer)."""
    if role(view) != EXPLORE:
        return {}
    px, py = obs_of(view).pose[0], obs_of(view).pose[1]
    heading = math.atan2(y - py, x - px)
    return {"heading": heading, "turn_t": view.now_s + gap_m / cfg(view).speed_mps + 1.0}


def recruit_reach_m(c: SearchConfig, obj: int) -> float:
    """How far from object `obj` a robot may volunteer to its leader: anywhere with an
    unlimited radio; with a limited one, near enough that the leader (within sensing range of
    the object's rim) still hears it, and it the recruit, after both moved for the volunteer's
    timeout (so the leader never counts a robot its recruit cannot reach)."""
    if not local_claims(c):
        return math.inf
    return c.comm_range_m - (c.sensing_m + c.obj_radius_m[obj]) - handshake_margin_m(c)


def handshake_margin_m(c: SearchConfig) -> float:
    """How much a volunteer and its leader may move apart before the recruit comes."""
    return 2 * c.speed_mps * c.vol_timeout_s


def registered_by_offer(view: View) -> Assign:
    """An offer tells an arbiter by failover who leads the object: record it, as `register`
    records a ``reclaim``, when the table names no leader.

    A leader re-registers with its new arbiter by a reliable ``reclaim``, but a partition
    over the failover can hold that back for longer than the new arbiter's grace; a table
    that lacks the leader then grants the object to a second one. A leader that recruits
    broadcasts its offer every offer period, with its lead term (so that its later
    ``unclaim`` matches the row): the first offer heard after the partition heals restores
    the row. Only after a failover (``team[j % n]`` is not this robot) is the table known to
    lack rows; the object's own arbiter learns of every leader from the claim it granted.
    With no peer lost, `arbiter` gives the object's own, so nothing is recorded.
    """
    assert view.msg is not None
    j, t = int(md(view, "j")), view.msg.data.get("t")
    team = cfg(view).team
    if local_claims(cfg(view)):  # no tables kept for others: a leader answers for itself
        return {}
    if t is None or team[j % len(team)] == view.robot or arbiter(view, j) != view.robot:
        return {}
    if table_leader(view, j) != NO_OBJECT:
        return {}
    row = (float(j), float(sender(view)), float(t))
    return {"claims": (*view.tuple_var("claims"), *row)}


def send_volunteer(view: View) -> list[Outgoing]:
    """The volunteer that hearing this offer decided on, if any."""
    if view.vars["vol_t"] != view.now_s or view.vars["vol_obj"] != md(view, "j"):
        return []
    data: dict[str, Scalar] = {"j": view.int_var("vol_obj"), "mu": view.float_var("vol_mu")}
    return [msg("volunteer", sender(view), data, reliable=False)]


def declines_mine(view: View) -> bool:
    """A decline of the volunteer this robot stands by."""
    return md(view, "j") == view.int_var("vol_obj") and sender(view) == view.int_var("vol_leader")


def decline_ok(view: View) -> bool:
    """A decline of the volunteer a robot in Claim stands by (it ends the Claim)."""
    return role(view) == CLAIM and declines_mine(view)


def clear_vol(view: View) -> Assign:
    """A decline: stop standing by that volunteer."""
    if declines_mine(view):
        return {"vol_obj": NO_OBJECT, "vol_leader": NO_OBJECT}
    return {}


def decline(view: View) -> list[Outgoing]:
    """Decline the received volunteer."""
    return [msg("decline", sender(view), {"j": int(md(view, "j"))}, reliable=False)]


def resign_stale(view: View) -> list[Outgoing]:
    """Refuse a recruit this robot cannot take: the leader frees the slot."""
    return [msg("resign", sender(view), {"j": int(md(view, "j"))})]


# -- a lost peer (every role) ---------------------------------------------------------------------


def from_lost(view: View) -> bool:
    """The received message is dropped unread: its sender is lost (and not back), or the
    message was sent before the sender's current epoch began (before it was taken back, or
    before it took this robot back: whatever it sent then, or was still in a mailbox, belongs
    to claims that have lapsed), or this robot's own claims have lapsed (`resuming`, `is_out`:
    then it reads only the rejoin handshake, ``back`` and ``welcome``, and losses)."""
    if _reads_everyone(view):  # the common case, once per state: nobody lost, no epochs
        return False
    if view.vars["out"] or resuming(view):
        return True
    lost, epochs = view.tuple_var("lost"), view.tuple_var("epochs")
    p = sender(view)
    row = row_of(epochs, p, 2)
    if row is not None:
        assert view.msg is not None
        return view.msg.t_s < row[1]
    return float(p) in lost


@per_state  # every message heard asks it
def _reads_everyone(view: View) -> bool:
    """No message is dropped as from a lost peer: none is lost, no epoch began, this robot's
    own claims stand (`from_lost` is False whoever sent the message)."""
    v = view.vars
    return not v["out"] and not resuming(view) and not v["lost"] and not v["epochs"]


def leads(view: View) -> bool:
    """This robot leads its object (AttachLead, or Transport as the leader)."""
    r = role(view)
    return r == LEAD or (r == TRANSPORT and view.int_var("leader") == view.robot)


def _successor(
    team: tuple[int, ...], lost: tuple[float, ...], robot: int, epochs: tuple[float, ...]
) -> int:
    """Who arbitrates what `robot` arbitrated, once the robots in `lost` (with it) are gone."""
    return arbiter_among(team, lost, team.index(robot), epochs) if robot in team else NO_OBJECT


def _claim_afresh(view: View, obj: int) -> Assign:
    """A claim on this robot's object `obj` made afresh (its term the next)."""
    return {
        "claim_obj": obj,
        "claim_x": view.float_var("ox"),
        "claim_y": view.float_var("oy"),
        "claim_k": view.int_var("ok"),
        "claim_v": view.float_var("ov"),
        "claim_t": view.now_s,
        "claim_term": view.int_var("claim_term") + 1,
    }


def note_lost(view: View) -> Assign:
    """A peer is lost (``peer_lost``, its sender): the books every role keeps forget it (see
    `lose`); nothing changes if this robot counts it lost already."""
    p = sender(view)
    if p == view.robot or is_lost(view, p):
        return {"newly_lost": False}
    return lose(view, p)


def lose(view: View, p: int) -> Assign:
    """Peer `p` is lost: the books every role keeps forget it.

    It joins the lost peers, and arbitrates nothing again (the first time it is lost); its
    epoch ends (a robot that was lost comes back only by rejoining); its claims (as a leader)
    leave this robot's arbiter table and its deferred claims and bids are dropped; this robot
    no longer waits for its welcome. The robot that now arbitrates what the lost peer did
    starts its handover grace. A volunteer to the lost peer is void: a robot in Claim that was
    joining it claims the object afresh. A pending claim the lost peer was to answer goes to
    the new arbiter (`send_lost`), or stays with this robot in Claim if that is it (an
    optional claim from Approach is dropped). A leader that now arbitrates its own object
    records its claim itself. The roles' own edges do the rest
    (`agent.tasks.search.automaton`).
    """
    lost, epochs = view.tuple_var("lost"), view.tuple_var("epochs")
    newly = float(p) not in lost  # it arbitrated until now
    now_lost = (*lost, float(p)) if newly else lost
    now_epochs = without(epochs, p, 2)
    c = cfg(view)
    claims = view.tuple_var("claims")
    kept: list[float] = []
    until = view.now_s + c.lease_s + c.handover_s
    hushed = view.tuple_var("quiet")
    for i in range(0, len(claims), 3):
        if int(claims[i + 1]) != p:
            kept.extend(claims[i : i + 3])
        else:  # the lost leader's object: granted again once its team has let go
            hushed = (*without(hushed, int(claims[i]), 2), claims[i], until)
    hushed = _unexpired(hushed, view.now_s)
    awaiting = tuple(x for x in view.tuple_var("awaiting") if int(x) != p)
    assign: Assign = {
        "lost": now_lost,
        "epochs": now_epochs,
        "newly_lost": newly,
        "awaiting": awaiting,
        "out": is_out(view) and bool(awaiting),
        "deferred": _without_claimer(view.tuple_var("deferred"), None, p),
        "bids": without(view.tuple_var("bids"), p, 2),
        "quiet": hushed,
    }
    if newly and _successor(c.team, now_lost, p, now_epochs) == view.robot:
        assign["grace_until"] = view.now_s + c.handover_s
    r, obj = role(view), view.int_var("obj")
    if view.int_var("vol_leader") == p:
        assign.update(vol_obj=NO_OBJECT, vol_leader=NO_OBJECT)
        if r == CLAIM and view.int_var("claim_obj") == NO_OBJECT and view.int_var("vol_obj") == obj:
            assign.update(_claim_afresh(view, obj))
    pending = view.int_var("claim_obj")
    if newly and pending != NO_OBJECT and arbiter_among(c.team, lost, pending, epochs) == p:
        if r == APPROACH and arbiter_among(c.team, now_lost, pending, now_epochs) == view.robot:
            assign["claim_obj"] = NO_OBJECT
        else:
            assign["claim_t"] = view.now_s
    inherit = newly and obj != NO_OBJECT and arbiter_among(c.team, lost, obj, epochs) == p
    new_arbiter = arbiter_among(c.team, now_lost, obj, now_epochs) if inherit else NO_OBJECT
    term = float(view.int_var("lead_term"))
    if inherit and leads(view) and new_arbiter == view.robot:
        kept = [*without(tuple(kept), obj, 3), float(obj), float(view.robot), term]
    elif inherit and leads(view) and not local_claims(c):  # re-registered by `send_lost`
        assign["reclaim"] = (float(obj), term, view.now_s + c.handover_s / 2.0)
    assign["claims"] = tuple(kept)
    return assign


def unregistered(view: View) -> bool:
    """This robot leads an object whose arbiter was lost, and its ``reclaim`` has not reached
    the new arbiter within half the new arbiter's grace (``handover_s``): it may be cut off,
    and once the grace is over the new arbiter, whose table lacks it, grants the object to
    another robot (chaos ``--replay 6:9070 --family search``: a leader partitioned across the
    failover). It gives up all it held, as a robot whose lease lapsed does
    (`agent.tasks.search.lease`), well before then; the other half of the grace covers the
    spread of the detectors' verdicts and the acknowledgement's flight."""
    row = view.tuple_var("reclaim")
    if not row or view.now_s < row[2] or not leads(view):
        return False
    obj = view.int_var("obj")
    if int(row[0]) != obj or row[1] != float(view.int_var("lead_term")):
        return False
    return ("reclaim", arbiter(view, obj)) in view.awaiting


def _unexpired(rows: tuple[float, ...], now_s: float) -> tuple[float, ...]:
    """The (object, until) rows of `quiet` still running."""
    out: list[float] = []
    for i in range(0, len(rows), 2):
        if rows[i + 1] > now_s:
            out.extend(rows[i : i + 2])
    return tuple(out)


def send_lost(view: View) -> list[Outgoing]:
    """After `lose`: a leader whose arbiter was lost re-registers with the new one
    (``reclaim``, with its lead term, so its later release matches); a claim the lost peer
    was to answer, or one made afresh, goes to the object's arbiter now. A robot whose own
    claims lapsed this step sends nothing: the lapse drops them all."""
    if resuming(view):
        return []
    p = sender(view)
    team = cfg(view).team
    out: list[Outgoing] = []
    obj = view.int_var("obj")
    if view.vars["newly_lost"] and leads(view) and obj != NO_OBJECT:
        before = tuple(x for x in view.tuple_var("lost") if int(x) != p)
        if arbiter_among(team, before, obj, view.tuple_var("epochs")) == p:
            dest = arbiter(view, obj)
            if dest != view.robot:
                out.append(msg("reclaim", dest, {"j": obj, "t": view.int_var("lead_term")}))
    if view.int_var("claim_obj") != NO_OBJECT and view.float_var("claim_t") == view.now_s:
        out += send_claim_msg(view)
    return out
