"""Patrol: a team walks a loop of waypoints behind one Scout; the role passes by utility.

Theory of operation
-------------------
*Roles.* Scout (exclusive) drives along the loop and counts a lap at the first waypoint;
Escort keeps a place in a V behind it; Volunteer has asked for the role; Accept has accepted
it; Wait is a scout handing the role over, stopped (the paper's Wait).

*Allocation.* Every robot starts in Muster, draws its battery and broadcasts its bid μ
reliably. With the n − 1 other bids in, the best bid (lowest id on a tie) is Scout of term 1,
the others Escort: all decide on the same bids, so they agree.

*Reallocation by utility.* μ = battery − w · d, d the distance to the scout's next waypoint;
the battery drains faster in Scout (the modes' rates). The scout broadcasts its μ; an escort
whose own μ beats it by more than τ volunteers, with the scout's term and its bid.

*Exchange.* A scout that has held the role for ``hold_min_s`` takes a volunteer of its term
whose bid beats its own μ: it stops (Wait) and only then offers term t + 1, with the next
waypoint and the laps done; the volunteer accepts, the scout confirms and escorts, and the
volunteer scouts on the confirm. All of it goes through the reliable layer.

*Safety.* Only the holder of term t offers t + 1, once, after leaving Scout; it confirms once,
leaving Wait; a robot enters Scout only on the confirm of the term it accepted. The terms form
one chain, so at most one robot is in Scout at any sim time, whatever the links lose, delay or
duplicate. A volunteer for an old term, or an offer older than the robot knows, is consumed
by a self-transition that does nothing.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

from agent.automaton import (
    Actuation,
    Automaton,
    Edge,
    EdgeKind,
    Effect,
    Mode,
    Outgoing,
    Variable,
    VarKind,
    View,
    timer,
)
from wire.messages import BROADCAST, Event, Scalar, State

NAME = "patrol"
MUSTER, SCOUT, ESCORT = "Muster", "Scout", "Escort"
VOLUNTEER, ACCEPT, WAIT = "Volunteer", "Accept", "Wait"
A, R, X, S = EdgeKind.ALLOCATION, EdgeKind.REALLOCATION, EdgeKind.EXCHANGE, EdgeKind.SELF
DEFAULTS: Mapping[str, Any] = {
    # the mechanism
    "laps": 2, "tau": 0.1, "hold_min_s": 8.0, "volunteer_timeout_s": 3.0,
    # μ = battery − w · d: the battery drawn in Muster, its drain rates, and w
    "battery_min": 0.7, "drain_scout_ps": 0.01, "drain_escort_ps": 0.002,
    "distance_weight_pm": 0.05,
    # driving
    "speed_mps": 0.4, "escort_speed_mps": 0.5, "reach_m": 0.3, "gap_m": 0.8, "avoid_m": 0.6,
}  # fmt: skip
VARIABLES = [
    Variable("battery", 1.0, VarKind.CONTINUOUS),  # drawn in Muster; its rate is each mode's
    Variable("term", 0),  # the last term of the role this robot held or was given
    Variable("offered", 0),  # the term of the exchange under way
    Variable("wp", 1),  # the scout's next waypoint (the robots start near waypoint 0)
    Variable("laps", 0),  # times the scout has reached waypoint 0
    Variable("bids", 0),  # Muster: the bids heard, and the best as (μ, −id)
    Variable("best", (0.0, 0.0)),
    timer("held_s"),  # since this robot became the scout
    timer("vol_s"),  # since it volunteered
]
Point = tuple[float, float]


def build() -> Automaton:
    """The patrol automaton: Muster, Scout (exclusive), Escort, Volunteer, Accept, Wait."""
    scouting = {"battery": _drain("drain_scout_ps")}
    escorting = {"battery": _drain("drain_escort_ps")}
    modes = [
        Mode(MUSTER, on_entry=_muster, emits=("bid",),
             doc="draw the battery and bid for the first term"),
        Mode(SCOUT, scout_flow, on_entry=_start_scouting, rates=scouting, exclusive=True,
             doc="lead to the next waypoint"),
        Mode(ESCORT, escort_flow, rates=escorting, doc="keep a place behind the scout"),
        Mode(VOLUNTEER, escort_flow, on_entry=_start_volunteering, rates=escorting,
             doc="asked the scout for the role"),
        Mode(ACCEPT, escort_flow, rates=escorting, doc="accepted the role; waits for the confirm"),
        Mode(WAIT, rates=escorting, doc="offered the role; stopped until it is accepted"),
    ]  # fmt: skip
    edges = [
        Edge(MUSTER, MUSTER, S, priority=3, receive="bid", reset=_count_bid, name="count_bid"),
        Edge(MUSTER, SCOUT, A, priority=2, guard=_elected, reset=_first_term, name="elected"),
        Edge(MUSTER, ESCORT, A, priority=1, guard=_not_elected, name="not_elected"),
        Edge(ESCORT, VOLUNTEER, R, priority=1, guard=_should_volunteer, send=_volunteer,
             emits=("volunteer",), name="volunteer"),
        Edge(VOLUNTEER, ESCORT, R, priority=1, guard=_volunteer_timed_out, name="give_up"),
        Edge(SCOUT, WAIT, X, priority=2, guard=_takes_volunteer, receive="volunteer",
             reset=_next_term_offered, send=_offer, emits=("offer",), name="hand_over"),
        Edge(VOLUNTEER, ACCEPT, X, priority=2, guard=_newer_offer, receive="offer",
             reset=_take_offer, send=_reply("accept"), emits=("accept",), name="accept"),
        Edge(ESCORT, ACCEPT, X, priority=2, guard=_newer_offer, receive="offer",
             reset=_take_offer, send=_reply("accept"), emits=("accept",), name="accept_late"),
        Edge(WAIT, ESCORT, X, priority=2, guard=_matches_offered, receive="accept",
             reset=_take_offered_term, send=_reply("confirm"), emits=("confirm",), name="confirm"),
        Edge(ACCEPT, SCOUT, X, priority=2, guard=_matches_offered, receive="confirm",
             reset=_take_offered_term, name="confirmed"),
        Edge(SCOUT, SCOUT, S, priority=1, guard=_at_waypoint, reset=_next_waypoint,
             name="waypoint"),
        Edge(SCOUT, SCOUT, S, priority=3, guard=_refuses, receive="volunteer", name="refuse"),
        *(Edge(m, m, S, priority=8, receive="volunteer", name=f"late_volunteer_{m}")
          for m in (ESCORT, VOLUNTEER, ACCEPT, WAIT)),
        *(Edge(m, m, S, priority=9, guard=_stale_offer, receive="offer", name=f"stale_offer_{m}")
          for m in (ESCORT, VOLUNTEER)),
    ]  # fmt: skip
    return Automaton(NAME, modes, edges, VARIABLES, MUSTER, __doc__ or "", state_data=state_data)


def initial_mode(
    robot: int, team: Sequence[int], params: Mapping[str, Any]
) -> tuple[str, Mapping[str, Any]]:
    """Every robot starts in Muster: the bids allocate the first scout."""
    return MUSTER, {}


# -- the loop and the utility -------------------------------------------------------------------


def _p(view: View, name: str) -> float:
    return float(view.params[name])


def _msg(view: View) -> Event:
    assert view.msg is not None  # only edges that receive call this
    return view.msg


def waypoint(view: View, wp: int) -> Point:
    """Waypoint wp of the loop (any int: the loop wraps round)."""
    loop: Sequence[Sequence[float]] = view.params["waypoints_m"]
    x, y = loop[wp % len(loop)]
    return float(x), float(y)


def _distance(view: View, wp: int) -> float:
    x, y, _ = view.obs.pose
    wx, wy = waypoint(view, wp)
    return math.hypot(wx - x, wy - y)


def utility(view: View, wp: int) -> float:
    """μ of this robot as the scout heading for waypoint wp."""
    return view.float_var("battery") - _p(view, "distance_weight_pm") * _distance(view, wp)


def holder(view: View) -> State | None:
    """The latest State of the peer that scouts (or hands the role over), if one is heard."""
    states = [s for s in view.peers.values() if s.role in (SCOUT, WAIT)]
    return max(states, key=lambda s: (s.term, s.sender), default=None)


def state_data(view: View) -> Mapping[str, Scalar]:
    """What each State carries besides role and term: a scout's μ, next waypoint and laps,
    and whether it would hand the role over yet."""
    if view.obs is None:
        return {}
    wp, open_ = view.int_var("wp"), view.float_var("held_s") >= _p(view, "hold_min_s")
    return {"mu": utility(view, wp), "wp": wp, "laps": view.int_var("laps"), "open": open_}


def _drain(which: str) -> Callable[[View], float]:
    return lambda view: -_p(view, which) if view.float_var("battery") > 0.0 else 0.0


def _at_waypoint(view: View) -> bool:
    return _distance(view, view.int_var("wp")) < _p(view, "reach_m")


def _next_waypoint(view: View) -> Mapping[str, Any]:
    wp, n = view.int_var("wp"), len(view.params["waypoints_m"])
    return {"wp": (wp + 1) % n, "laps": view.int_var("laps") + (1 if wp == 0 else 0)}


# -- allocation ---------------------------------------------------------------------------------


def _muster(view: View) -> Effect:
    battery = view.rng.uniform(_p(view, "battery_min"), 1.0)
    mu = battery - _p(view, "distance_weight_pm") * _distance(view, 1)
    bid = Outgoing("bid", BROADCAST, data={"mu": mu}, reliable=True)
    return Effect({"battery": battery, "best": (mu, -view.robot)}, (bid,))


def _count_bid(view: View) -> Mapping[str, Any]:
    m = _msg(view)
    best = max(view.tuple_var("best"), (float(m.data["mu"]), -m.sender))
    return {"bids": view.int_var("bids") + 1, "best": best}


def _mustered(view: View) -> bool:
    return view.int_var("bids") == len(view.params["team"]) - 1


def _elected(view: View) -> bool:
    return _mustered(view) and view.tuple_var("best")[1] == -view.robot


def _not_elected(view: View) -> bool:
    return _mustered(view) and not _elected(view)


def _first_term(view: View) -> Mapping[str, Any]:
    return {"term": 1}


# -- reallocation by utility --------------------------------------------------------------------


def _should_volunteer(view: View) -> bool:
    h = holder(view)
    if h is None or h.role != SCOUT or not h.data.get("open"):
        return False
    return utility(view, int(h.data["wp"])) - float(h.data["mu"]) > _p(view, "tau")


def _volunteer(view: View) -> list[Outgoing]:
    h = holder(view)
    assert h is not None  # the guard found it
    bid = utility(view, int(h.data["wp"]))
    return [Outgoing("volunteer", h.sender, h.term, {"mu": bid}, reliable=True)]


def _start_volunteering(view: View) -> Effect:
    return Effect({"vol_s": 0.0})


def _volunteer_timed_out(view: View) -> bool:
    return view.float_var("vol_s") >= _p(view, "volunteer_timeout_s")


# -- exchange -----------------------------------------------------------------------------------


def _takes_volunteer(view: View) -> bool:
    m, held = _msg(view), view.float_var("held_s") >= _p(view, "hold_min_s")
    mine = utility(view, view.int_var("wp"))
    return m.term == view.int_var("term") and held and float(m.data["mu"]) > mine


def _refuses(view: View) -> bool:
    return not _takes_volunteer(view)


def _next_term_offered(view: View) -> Mapping[str, Any]:
    return {"offered": view.int_var("term") + 1}


def _offer(view: View) -> list[Outgoing]:
    data = {"wp": view.int_var("wp"), "laps": view.int_var("laps")}
    return [Outgoing("offer", _msg(view).sender, view.int_var("term") + 1, data, reliable=True)]


def _newer_offer(view: View) -> bool:
    return _msg(view).term > view.int_var("term")


def _stale_offer(view: View) -> bool:
    return not _newer_offer(view)


def _take_offer(view: View) -> Mapping[str, Any]:
    m = _msg(view)
    return {"offered": m.term, "wp": int(m.data["wp"]), "laps": int(m.data["laps"])}


def _reply(name: str) -> Callable[[View], list[Outgoing]]:
    def send(view: View) -> list[Outgoing]:
        return [Outgoing(name, _msg(view).sender, _msg(view).term, reliable=True)]

    return send


def _matches_offered(view: View) -> bool:
    return _msg(view).term == view.int_var("offered")


def _take_offered_term(view: View) -> Mapping[str, Any]:
    return {"term": view.int_var("offered")}


def _start_scouting(view: View) -> Effect:
    return Effect({"held_s": 0.0})


# -- flows --------------------------------------------------------------------------------------


def _limit(vx: float, vy: float, speed: float) -> tuple[float, float, float]:
    norm = math.hypot(vx, vy)
    k = min(1.0, speed / norm) if norm > 0.0 else 0.0
    return vx * k, vy * k, 0.0


def _go(view: View, target: Point, feed: Point, speed: float) -> Actuation:
    """To the target (plus a feed-forward velocity), then away from close walls, and from
    close robots with a turn to the right, so that two robots that meet head-on pass."""
    x, y, _ = view.obs.pose
    vx, vy, _ = _limit(feed[0] + target[0] - x, feed[1] + target[1] - y, speed)
    near = [(r.pose[0], r.pose[1], _p(view, "avoid_m"), 0.5) for r in view.obs.robots]
    for ox, oy, reach, turn in near + [(o.x, o.y, 0.4, 0.0) for o in view.obs.obstacles]:
        dx, dy = x - ox, y - oy
        d = math.hypot(dx, dy)
        if 1e-6 < d < reach:
            k = 2.0 * (reach - d) / d
            vx, vy = vx + k * (dx + turn * dy), vy + k * (dy - turn * dx)
    return Actuation(_limit(vx, vy, speed))


def _leg(view: View, wp: int) -> tuple[Point, Point, float]:
    """The leg of the loop that ends at waypoint wp: its start, direction and length."""
    (ax, ay), (bx, by) = waypoint(view, wp - 1), waypoint(view, wp)
    length = math.hypot(bx - ax, by - ay) or 1.0
    return (ax, ay), ((bx - ax) / length, (by - ay) / length), length


def _on_loop(view: View, x: float, y: float, wp: int) -> tuple[int, float]:
    """Where a robot heading for waypoint wp is on the loop: the leg (by the waypoint it ends
    at) and how far along it. The leg to wp if it is about as near as the nearest leg, else
    the nearest: a robot that took the role far from the leg to wp (it stopped where it was
    while it was paused) goes round the loop to it, not across what the loop goes round (team
    chaos ``--replay 13:51``: a new scout on the loop's far side headed straight for its
    waypoint and stood pressed against the block inside the loop for good)."""
    legs = []
    for back in range(len(view.params["waypoints_m"])):
        (ax, ay), (ux, uy), length = _leg(view, wp - back)
        s = min(length, max(0.0, (x - ax) * ux + (y - ay) * uy))
        legs.append((math.hypot(ax + s * ux - x, ay + s * uy - y), wp - back, s))
    nearest = min(d for d, _, _ in legs)
    return next((k, s) for d, k, s in legs if d <= nearest + _p(view, "reach_m"))


def _ahead(view: View, k: int, s: float, wp: int, gap: float) -> Point:
    """The point gap along the loop from s on leg k, going no further than waypoint wp."""
    while True:
        (ax, ay), (ux, uy), length = _leg(view, k)
        if s + gap <= length or k == wp:
            t = min(length, s + gap)
            return ax + t * ux, ay + t * uy
        gap, k, s = gap - (length - s), k + 1, 0.0


def scout_flow(view: View) -> Actuation:
    """Along the loop to the next waypoint, aiming a little ahead of the nearest point on it."""
    wp = view.int_var("wp")
    x, y, _ = view.obs.pose
    k, s = _on_loop(view, x, y, wp)
    target = _ahead(view, k, s, wp, _p(view, "gap_m"))
    return _go(view, target, (0.0, 0.0), _p(view, "speed_mps"))


def escort_flow(view: View) -> Actuation:
    """Keep this robot's place in the V behind the scout (stand still while none is heard)."""
    h = holder(view)
    if h is None:
        return Actuation()
    wp = int(h.data["wp"])
    _, (ux, uy), _ = _leg(view, _on_loop(view, h.pose[0], h.pose[1], wp)[0])
    others = [r for r in view.params["team"] if r != h.sender]
    side, gap = others.index(view.robot) - (len(others) - 1) / 2, _p(view, "gap_m")
    back = gap * (1.0 + 0.5 * abs(side))
    target = (h.pose[0] - back * ux - side * gap * uy, h.pose[1] - back * uy + side * gap * ux)
    return _go(view, target, (h.vel[0], h.vel[1]), _p(view, "escort_speed_mps"))
