"""Leases on claims, and how a robot whose claims lapsed is taken back.

Theory of operation
-------------------
Team mode's failure detector declares a robot lost once none of its heartbeats was sent within
the heartbeat deadline, and its peers take over what it held (`agent.tasks.search.claims.lose`:
its object is led again, its slots are offered again, its arbitration fails over). A robot
that was only stopped (SIGSTOP, a host that did not run it; the harness's pause) still holds
all of it when it runs again and would act on it beside the robots that took it over: two
leaders of one object, an object with more robots than it needs, books that never agree.

*The lease.* So everything a robot holds in the task — the lead of an object, a commitment to
a leader, a pending claim, its arbiter table — is held on a lease that runs while the robot is
stepped: it ends ``lease_s`` after the robot's latest step, ``lease_s`` being the lease the
engine uses for the run's heartbeat deadline (`agent.liveness.lease_s`: two heartbeat periods
shorter). A peer's deadline runs from the robot's latest heartbeat, sent at most a period
before its latest step, so the lease has ended before any peer can declare the robot lost
(the binding gives each run's ``lease_s``, `rolecast.tasks.search`). A robot that is next
stepped later than that (`claims.resuming`) did nothing meanwhile, so its claims ended when
its lease did: the edge ``lapsed`` that drops them records that time (``lapse_t``; the
binding's task trace dates the change of role by it), and in that step the robot reads nothing
but the rejoin handshake (`claims.from_lost`) and sends nothing for the claims it had
(`claims.send_lost`; retransmissions of what it sent before may still go out, and its peers
drop them, below).

*The lapse* (`lapse`). The robot gives up every role and every book (Explore, no object, no
commitment, volunteer, bid or pending claim, an empty arbiter table), remembers the object it
had (it may come back to it through the protocol, like any robot), counts itself among the
lost (a robot once lost arbitrates nothing again: its peers have handed its arbitration over,
or will on hearing it is back) and broadcasts ``back`` (reliable, with b, the time of the
lapse). Then it is *out* (`claims.is_out`): it claims nothing, volunteers for nothing and reads
nothing but ``back``, ``welcome`` and losses, until every peer it does not count lost has
welcomed it.

*Taking a robot back* (`hear_back`, `admit`). A peer that hears ``back`` first loses the robot,
if it had not already (`claims.lose`): whether or not its failure detector noticed, every peer
then counts the robot lost once, so all agree on the arbiters, and its commitments, slots and
claims end as for any lost robot. Once none of the peer's own roles refers to the robot (the
roles' edges end them: ``leader_lost``, ``member_lost``, ``carrier_lost``), the peer takes it
back: the robot's epoch begins at b (everything it sent before b belongs to the lapsed claims
and is dropped unread) and it gets a ``welcome`` (reliable, naming b). The robot starts an
epoch for each welcomer at the welcome's send time (the welcomer's messages from before it
took the robot back belong to the lapsed claims too), and once all have welcomed it, it takes
part as any robot does.

Why this keeps one leader per object and no object over-committed: a robot's claims end before
any peer can take them over (the lease is shorter than the deadline; a peer that did not
notice the loss takes over only on ``back``, sent after the lapse); nothing sent for a lapsed
claim is read once its sender is back (epochs); and a robot takes part again only once every
peer has let go of whatever referred to it. A robot stopped for longer than its lease but
less than the deadline was noticed by nobody: each peer loses it when its ``back`` arrives, so
the new arbiter's grace (``handover_s``) must outlast the spread of those arrivals, as it must
outlast the spread of the detectors' verdicts. A robot that keeps running while its heartbeats
do not get through (a partition in team mode) does not notice by itself: that needs a lease
confirmed by its peers (`agent.engine`, on exclusive modes), which this task's messages do not
carry. One case of it is caught: a leader cut off across its arbiter's failover, whose
``reclaim`` the new arbiter has not acknowledged within half its grace, lapses the same way
(``unregistered``, `claims.unregistered`), before the new arbiter may grant its object again.
"""

from __future__ import annotations

from agent.automaton.model import Outgoing, View
from agent.tasks.search.claims import (
    Assign,
    epoch_of,
    is_lost,
    is_out,
    lose,
    md,
    msg,
    row_of,
    sender,
    without,
)
from agent.tasks.search.flows import EXPLORE, cfg, role, target_xy
from wire.body import NO_OBJECT
from wire.messages import BROADCAST

# -- the lapse -----------------------------------------------------------------------------------


def lapse(view: View) -> Assign:
    """Give up everything held (the lease ended ``lease_s`` after the previous step), count
    this robot among the lost, start its own epoch and wait for its peers' welcomes."""
    c = cfg(view)
    me, now = view.robot, view.now_s
    lost = view.tuple_var("lost")
    awaiting = tuple(float(p) for p in c.team if p != me and not is_lost(view, p))
    assign: Assign = {
        "obj": NO_OBJECT,
        "leader": NO_OBJECT,
        "missing": 0,
        "reported": False,
        "committed": (),
        "attached": (),
        "bids": (),
        "hired": (),
        "rejected": (),
        "claim_obj": NO_OBJECT,
        "vol_obj": NO_OBJECT,
        "vol_leader": NO_OBJECT,
        "prev_obj": NO_OBJECT,
        "prev_leader": NO_OBJECT,
        "go_term": 0,
        "claims": (),
        "reclaim": (),
        "deferred": (),
        "answers": (),
        "lost": lost if float(me) in lost else (*lost, float(me)),
        "epochs": (*without(view.tuple_var("epochs"), me, 2), float(me), now),
        "awaiting": awaiting,
        "out": bool(awaiting),
        "back_t": now,
        "lapse_t": min(now, now - view.dt_s + c.lease_s),
    }
    obj = view.int_var("obj")
    if obj != NO_OBJECT and view.int_var("mem_obj") == NO_OBJECT and role(view) != EXPLORE:
        x, y = target_xy(view)
        assign.update(mem_obj=obj, mem_x=x, mem_y=y)
    return assign


def send_back(view: View) -> list[Outgoing]:
    """Tell every peer this robot is back and holds nothing (reliable, to each)."""
    return [msg("back", BROADCAST, {"b": view.float_var("back_t")})]


# -- taking a robot back -------------------------------------------------------------------------


def hear_back(view: View) -> Assign:
    """A peer is back after a lapse: lose it, unless it is lost already, and note that it
    asks to be taken back (a ``back`` older than its current epoch or request is stale)."""
    p, b = sender(view), float(md(view, "b"))
    since = epoch_of(view, p)
    asked = row_of(view.tuple_var("rejoining"), p, 2)
    if p == view.robot or (since is not None and b <= since) or (asked and b <= asked[1]):
        return {"newly_lost": False}
    assign: Assign = {"newly_lost": False} if is_lost(view, p) else lose(view, p)
    assign["rejoining"] = (*without(view.tuple_var("rejoining"), p, 2), float(p), b)
    return assign


def refers(view: View, robot: int) -> bool:
    """One of this robot's roles still refers to `robot`: it leads this robot or is joining
    it, or this robot's books count it."""
    if robot in (view.int_var("leader"), view.int_var("vol_leader")):
        return True
    r = float(robot)
    return r in view.tuple_var("committed") or r in view.tuple_var("attached")


def _admissible(view: View) -> tuple[int, float] | None:
    """The first robot asking to be taken back that no role of this robot refers to."""
    t = view.tuple_var("rejoining")
    for i in range(0, len(t), 2):
        if not refers(view, int(t[i])):
            return int(t[i]), t[i + 1]
    return None


def admit_due(view: View) -> bool:
    """A robot asks to be taken back and nothing here refers to it any more."""
    return bool(view.tuple_var("rejoining")) and _admissible(view) is not None


def admit(view: View) -> Assign:
    """Take it back: its epoch begins when it came back (appended last: `send_welcome`)."""
    found = _admissible(view)
    assert found is not None
    p, b = found
    return {
        "rejoining": without(view.tuple_var("rejoining"), p, 2),
        "epochs": (*without(view.tuple_var("epochs"), p, 2), float(p), b),
    }


def send_welcome(view: View) -> list[Outgoing]:
    """Welcome the robot just taken back (the last epoch), naming the ``back`` it answers."""
    epochs = view.tuple_var("epochs")
    return [msg("welcome", int(epochs[-2]), {"b": epochs[-1]})]


def welcomed(view: View) -> Assign:
    """A peer took this robot back: its epoch begins now; with every welcome in, this robot
    takes part again. A welcome to an earlier ``back``, or from a peer this robot no longer
    waits for (it counts it lost), changes nothing."""
    p, b = sender(view), float(md(view, "b"))
    awaiting = view.tuple_var("awaiting")
    if not is_out(view) or b != view.float_var("back_t") or float(p) not in awaiting:
        return {}
    assert view.msg is not None
    left = tuple(x for x in awaiting if int(x) != p)
    epochs = (*without(view.tuple_var("epochs"), p, 2), float(p), view.msg.t_s)
    return {"awaiting": left, "out": bool(left), "epochs": epochs}
