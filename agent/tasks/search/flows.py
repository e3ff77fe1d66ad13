"""Parameters, utility, sensing helpers and controllers of the search-and-transport roles.

Utility (paper §6.1)
--------------------
A robot in role r for object j has utility

    μ = 0 in Explore (and Claim), 1 in Transport, otherwise α (v² / (k_w + 1) + 1 / f(d)),

where v is the object's value, d the robot's distance to the object's centre (m) and k_w the
number of robots the object still waits for *besides this robot*: for a role the robot holds,
the slots its leader has not yet filled; for an offered role, the slots that stay open once
this robot takes one (the offer's m − 1). The distance term is

    1 / f(d) = w / (1 + d / d_ref),   i.e.  f(d) = (1 + d / d_ref) / w,

with w = ``prox_weight`` and d_ref = ``d_ref_m`` (the bonus halves at d_ref). α = 1 / (v_max² +
w) normalises the largest value (v = v_max, k_w = 0, d = 0) to 1. The paper leaves f(d) open;
w sets how much being near an object weighs against its value, d_ref how fast that fades. The
defaults, w = 25 = v_max² (being at an object counts as much as the best value) and d_ref = 6 m
(a fifth of the arena), were chosen by sweeping τ on the paper's scenario (d_ref = 15 m moved
the rise in completion time from τ ≈ 0.2 to τ ≈ 0.35); nothing else depends on τ.

Controllers
-----------
Explore is a random walk (the heading is redrawn every few seconds and at walls, by an edge of
`agent.tasks.search.automaton`). Approach, Claim and Attach are potential fields: an attraction
to the target plus a repulsion from objects in the way, with a slide round them on the side the
target lies, so attraction and repulsion never cancel. Attach takes a free place on the rim
(robots in sight hold the others) and waits there, arm ready. In Transport every carrier
latches its arm, then drives the object's way to the goal plus an arm term (as the paper's
followers do, eqs. 9-11): all carriers compute the same way from what all of them see, so they
pull together, and the object moves only when all k pull (the world sizes its friction so).

All parameters reach the flows as one `SearchConfig` (``view.params["cfg"]``), built by the
composition root (`rolecast.tasks.search`) from the scenario and ``DEFAULTS``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

from agent.automaton.model import STOP, Actuation, View
from wire.body import EVENT_GRASP_BROKEN, NO_OBJECT, ObjectSeen, Observation

DEFAULTS: Mapping[str, Any] = {
    "tau": 0.0,
    "speed_mps": 0.5,
    "transport_speed_mps": 0.3,
    "gain": 2.0,
    "arm_gain": 1.0,
    "prox_weight": 25.0,
    "d_ref_m": 6.0,
    "offer_period_s": 1.0,
    "bid_window_s": 0.3,
    "vol_timeout_s": 1.5,
    "claim_timeout_s": 20.0,
    "ignore_s": 10.0,
    "settle_s": 5.0,
    "place_timeout_s": 40.0,
    "turn_s_min": 2.0,
    "turn_s_max": 6.0,
    "wall_margin_m": 0.8,
    "avoid_m": 0.45,
    "rim_gap_m": 0.03,
    "carry_clearance_m": 1.0,
    "stuck_s": 8.0,
    "stuck_m": 0.3,
    "detour_s": 4.0,
    "handover_s": 5.0,
    "lease_s": 2.25,  # the binding gives the run's: agent.liveness.lease_s of its deadline
    "comm_range_m": math.inf,  # the binding gives the team's radio range
    "claim_window_s": 1.0,
}

TOUCH_M = 0.05  # closer than this to an object in the way, a robot backs off before going round
DETOUR_RAD = 1.3  # a stalled carry's way off the straight line to the goal
Point = tuple[float, float]
Velocity = tuple[float, float, float]
EXPLORE, CLAIM, LEAD, ATTACH, APPROACH, TRANSPORT = (
    "Explore",
    "Claim",
    "AttachLead",
    "Attach",
    "Approach",
    "Transport",
)
OBJECT_ROLES = (LEAD, ATTACH, APPROACH, TRANSPORT)  # roles that hold an object
COMMITMENTS = (APPROACH, ATTACH)  # roles that commit a robot to a leader


@dataclass(frozen=True, slots=True)
class SearchConfig:
    """Every parameter of the task, typed: the scenario's facts and the tunables (DEFAULTS)."""

    team: tuple[int, ...]
    goal: tuple[float, float, float, float]  # x_min, y_min, x_max, y_max
    arena: tuple[float, float]  # width_m, height_m
    v_max: float
    obj_radius_m: Mapping[int, float]  # bounding radius of each object
    robot_radius_m: float
    reach_m: float  # the arm's rest length: a grasp reaches this far beyond the rim
    sensing_m: float
    tau: float
    speed_mps: float
    transport_speed_mps: float
    gain: float
    arm_gain: float
    prox_weight: float
    d_ref_m: float
    offer_period_s: float
    bid_window_s: float
    vol_timeout_s: float
    claim_timeout_s: float
    ignore_s: float
    settle_s: float
    place_timeout_s: float
    turn_s_min: float
    turn_s_max: float
    wall_margin_m: float
    avoid_m: float
    rim_gap_m: float
    carry_clearance_m: float
    stuck_s: float
    stuck_m: float
    detour_s: float
    handover_s: float  # a new arbiter's grace: it grants no new claim on what it took over
    lease_s: float  # a robot not stepped for longer has lost every claim (peers may lose it)
    comm_range_m: float  # the shortest radio range in the team (inf: every robot hears all)
    claim_window_s: float  # with a limited radio: how long a claimer listens before it leads


def local_claims(c: SearchConfig) -> bool:
    """Claims are settled among the robots near the object (a limited radio), not by a fixed
    arbiter (`agent.tasks.search.claims`)."""
    return c.comm_range_m < math.inf


CONFIG_FIELDS = frozenset(f.name for f in fields(SearchConfig))


def make_config(params: Mapping[str, Any]) -> SearchConfig:
    """The config from task parameters (DEFAULTS fill the tunables); KeyError names a gap."""
    given = {**DEFAULTS, **params}
    values: dict[str, Any] = {}
    for f in fields(SearchConfig):
        if f.name not in given:
            raise KeyError(f"search task: parameter {f.name!r} is missing")
        values[f.name] = float(given[f.name]) if f.type == "float" else given[f.name]
    return SearchConfig(**values)


# -- what a guard or flow reads ------------------------------------------------------------------
# Read every step, so these neither check nor cast (a call each). Variables are read with
# View.int_var, float_var and tuple_var (their types are fixed by their declarations in
# `agent.tasks.search.automaton`; a tuple holds robot ids, bids or a table, as floats).


def cfg(view: View) -> SearchConfig:
    """The task's parameters."""
    return view.params["cfg"]  # type: ignore[no-any-return]


def obs_of(view: View) -> Observation:
    """The current observation (this task always steps on one)."""
    return view.obs  # type: ignore[no-any-return]


def role(view: View) -> str:
    """The current role, as the entry actions record it."""
    return view.vars["role"]  # type: ignore[return-value]


def seen(view: View, obj: int) -> ObjectSeen | None:
    """Object `obj` if it is in sight."""
    for o in obs_of(view).objects:
        if o.id == obj:
            return o
    return None


def target_xy(view: View) -> Point:
    """Where the robot's object is: in sight, else where it was reported."""
    o = seen(view, view.int_var("obj"))
    if o is not None:
        return o.x, o.y
    return view.float_var("ox"), view.float_var("oy")


def distance_to(view: View, x: float, y: float) -> float:
    """Distance (m) from this robot's centre to a point."""
    pose = obs_of(view).pose
    return math.hypot(x - pose[0], y - pose[1])


def grasping(view: View) -> bool:
    """True while the arm holds this robot's object."""
    return bool(obs_of(view).grasping == view.int_var("obj") != NO_OBJECT)


def in_place(view: View) -> bool:
    """The robot's rim is within arm's reach of its object's (less the waiting gap)."""
    o = seen(view, view.int_var("obj"))
    if o is None:
        return False
    c = cfg(view)
    gap_m = distance_to(view, o.x, o.y) - c.obj_radius_m[o.id] - c.robot_radius_m
    return gap_m <= c.reach_m - c.rim_gap_m


# -- utility -------------------------------------------------------------------------------------


def utility(view: View, v: float, k_w: int, d_m: float) -> float:
    """μ = α (v² / (k_w + 1) + 1 / f(d)), with f and α as the module docstring defines them."""
    c = cfg(view)
    prox = c.prox_weight / (1.0 + d_m / c.d_ref_m)
    return (v * v / (max(0, k_w) + 1) + prox) / (c.v_max * c.v_max + c.prox_weight)


def current_utility(view: View) -> float:
    """μ of the role this robot performs now."""
    r = role(view)
    if r == TRANSPORT:
        return 1.0
    if r not in OBJECT_ROLES:
        return 0.0
    x, y = target_xy(view)
    return utility(view, view.float_var("ov"), view.int_var("missing"), distance_to(view, x, y))


# -- controllers ---------------------------------------------------------------------------------


def _limit(vx: float, vy: float, speed: float) -> Velocity:
    norm = math.hypot(vx, vy)
    if norm > speed:
        return vx * speed / norm, vy * speed / norm, 0.0
    return vx, vy, 0.0


def _avoid(
    view: View, at: Point, heading: Point, skip: int, reach_m: float, horizon_m: float = math.inf
) -> Point:
    """Repulsion from the objects in sight (but `skip`) near `at`, with a slide round them.

    The slide is the tangent on the side the unit vector `heading` leans to, so repulsion and
    attraction never cancel (a potential field's local minimum). Objects whose centre lies
    beyond `horizon_m` are left out.
    """
    objects = obs_of(view).objects
    if not objects:
        return 0.0, 0.0
    c = cfg(view)
    ax = ay = 0.0
    for o in objects:
        if o.id == skip:
            continue
        dx, dy = at[0] - o.x, at[1] - o.y
        dist = math.hypot(dx, dy)
        clear = dist - c.obj_radius_m[o.id] - reach_m
        if clear >= c.avoid_m or dist < 1e-9 or dist > horizon_m:
            continue
        push = 2.0 * (c.avoid_m - clear) / c.avoid_m
        ux, uy = dx / dist, dy / dist
        side = 1.0 if heading[1] * ux - heading[0] * uy >= 0.0 else -1.0
        if clear < TOUCH_M:  # pressed against it (a carried object, say): back off first
            ax, ay = ax + 2.0 * ux - heading[0], ay + 2.0 * uy - heading[1]
        ax += push * (ux - side * uy)
        ay += push * (uy + side * ux)
    return ax, ay


def _make_way(view: View, at: Point, heading: Point) -> Point:
    """A sidestep round robots just ahead on `heading`: two robots pushing together would
    shove a third (each drives with the same traction), so a robot goes round, not through."""
    robots = obs_of(view).robots
    if not robots:
        return 0.0, 0.0
    near = 4.0 * cfg(view).robot_radius_m
    ax = ay = 0.0
    for r in robots:
        dx, dy = at[0] - r.pose[0], at[1] - r.pose[1]
        dist = math.hypot(dx, dy)
        if dist >= near or dist < 1e-9 or dx * heading[0] + dy * heading[1] > 0.0:
            continue  # far, or behind
        push = (near - dist) / near
        ux, uy = dx / dist, dy / dist
        side = 1.0 if heading[1] * ux - heading[0] * uy >= 0.0 else -1.0
        ax += push * (ux - 2.0 * side * uy)
        ay += push * (uy + 2.0 * side * ux)
    return ax, ay


def go_to(view: View, x: float, y: float, skip: int) -> Actuation:
    """Drive at speed towards (x, y), round objects in the way."""
    pose = obs_of(view).pose
    dx, dy = x - pose[0], y - pose[1]
    dist = math.hypot(dx, dy)
    if dist < 1e-6:
        return STOP
    c = cfg(view)
    vx, vy = dx / dist, dy / dist
    ax, ay = _avoid(view, (pose[0], pose[1]), (vx, vy), skip, c.robot_radius_m)
    bx, by = _make_way(view, (pose[0], pose[1]), (vx, vy))
    ux, uy = c.speed_mps * (vx + ax + bx), c.speed_mps * (vy + ay + by)
    return Actuation(_limit(ux, uy, c.speed_mps))


def explore_flow(view: View) -> Actuation:
    """Explore: a random walk on the current heading, or back to a remembered object."""
    if view.int_var("mem_obj") != NO_OBJECT:
        return go_to(view, view.float_var("mem_x"), view.float_var("mem_y"), NO_OBJECT)
    c = cfg(view)
    heading = view.float_var("heading")
    pose = obs_of(view).pose
    vx, vy = math.cos(heading), math.sin(heading)
    ax, ay = _avoid(view, (pose[0], pose[1]), (vx, vy), NO_OBJECT, c.robot_radius_m)
    bx, by = _make_way(view, (pose[0], pose[1]), (vx, vy))
    ux, uy = c.speed_mps * (vx + ax + bx), c.speed_mps * (vy + ay + by)
    return Actuation(_limit(ux, uy, c.speed_mps))


def approach_flow(view: View) -> Actuation:
    """Approach: towards the offered object's reported position."""
    return go_to(view, view.float_var("ox"), view.float_var("oy"), view.int_var("obj"))


def claim_flow(view: View) -> Actuation:
    """Claim: close in on the object found, without touching it, while the claim settles."""
    o = seen(view, view.int_var("obj"))
    if o is None:
        return approach_flow(view)
    c = cfg(view)
    pose = obs_of(view).pose
    dx, dy = pose[0] - o.x, pose[1] - o.y
    dist = max(1e-6, math.hypot(dx, dy))
    stand_m = c.obj_radius_m[o.id] + 3.0 * c.robot_radius_m
    if dist <= stand_m:
        return STOP
    return go_to(view, o.x + dx / dist * stand_m, o.y + dy / dist * stand_m, o.id)


def attach_flow(view: View) -> Actuation:
    """Attach (and AttachLead): to a free place on the rim, then wait there, arm ready.

    The arm latches only when the team carries (Transport): a waiting robot holds nothing.
    """
    o = seen(view, view.int_var("obj"))
    if o is None:
        return approach_flow(view)
    return Actuation(_to_place(view, o, cfg(view).rim_gap_m))


def _to_place(view: View, o: ObjectSeen, gap_m: float) -> Velocity:
    """Towards a free place on the rim of `o` (`gap_m` off it), round the robots there."""
    c = cfg(view)
    pose = obs_of(view).pose
    dx, dy = pose[0] - o.x, pose[1] - o.y
    ring_m = c.obj_radius_m[o.id] + c.robot_radius_m + gap_m
    here = math.atan2(dy, dx)
    turn = math.remainder(free_angle(view, o, here, ring_m) - here, 2 * math.pi)
    angle, radius = here + turn, ring_m
    if abs(turn) > 0.25:  # round the outside of the robots already there: out, then along
        radius = ring_m + 3.0 * c.robot_radius_m
        angle = here if math.hypot(dx, dy) < radius - 0.1 else here + max(-0.6, min(0.6, turn))
    tx, ty = o.x + radius * math.cos(angle), o.y + radius * math.sin(angle)
    ux, uy = c.gain * (tx - pose[0]), c.gain * (ty - pose[1])
    norm = math.hypot(ux, uy)
    if norm > 1e-9:  # round other objects (a carried one, say) on the way to the place
        ax, ay = _avoid(view, (pose[0], pose[1]), (ux / norm, uy / norm), o.id, c.robot_radius_m)
        speed = min(norm, c.speed_mps)
        ux, uy = ux + speed * ax, uy + speed * ay
    return _limit(ux, uy, c.speed_mps)


def free_angle(view: View, o: ObjectSeen, want: float, ring_m: float) -> float:
    """The angle round `o` nearest `want` that no robot in sight takes and a wall leaves room."""
    c = cfg(view)
    band = ring_m + 2.0 * c.robot_radius_m
    taken = [
        math.atan2(r.pose[1] - o.y, r.pose[0] - o.x)
        for r in obs_of(view).robots
        if math.hypot(r.pose[1] - o.y, r.pose[0] - o.x) < band
    ]
    width = 2.0 * math.asin(min(1.0, (c.robot_radius_m + 0.04) / ring_m))
    margin = c.robot_radius_m + 0.05
    w, h = c.arena
    others = [(p.x, p.y, c.obj_radius_m[p.id] + margin) for p in obs_of(view).objects if p is not o]
    for step in range(12):
        for sign in (1.0, -1.0):
            angle = want + sign * step * 0.3
            x, y = o.x + ring_m * math.cos(angle), o.y + ring_m * math.sin(angle)
            if not (margin <= x <= w - margin and margin <= y <= h - margin):
                continue  # no room between the object and a wall
            if any(math.hypot(x - ox, y - oy) < room for ox, oy, room in others):
                continue  # nor between it and another object
            if all(abs(math.remainder(angle - a, 2 * math.pi)) >= width for a in taken):
                return angle
    return want


def transport_flow(view: View) -> Actuation:
    """Transport: latch the arm, then drive the object's way to the goal plus an arm term."""
    obj = view.int_var("obj")
    o = seen(view, obj)
    if o is None:  # shoved out of sight: back to where the object was last seen
        return go_to(view, view.float_var("carry_x"), view.float_var("carry_y"), obj)
    obs = obs_of(view)
    if obs.events and f"{EVENT_GRASP_BROKEN}:{obj}" in obs.events:
        return STOP  # the world re-arms an arm that broke once it is asked for nothing
    if not grasping(view):  # latch first (the arm reaches from the waiting place)
        return Actuation(STOP.u if in_place(view) else _to_place(view, o, 0.0), obj)
    if view.now_s < view.float_var("pause_until"):  # the watchdog's pause: hold, pull nothing
        return Actuation(grasp=obj)
    vx, vy = carry_velocity(view, o)
    cos, sin = math.cos(obs.pose[2]), math.sin(obs.pose[2])
    k = cfg(view).arm_gain
    ux = vx + k * (cos * obs.arm[0] - sin * obs.arm[1])  # the arm's deflection, world frame
    uy = vy + k * (sin * obs.arm[0] + cos * obs.arm[1])
    return Actuation(_limit(ux, uy, cfg(view).speed_mps), obj)


def carry_velocity(view: View, o: ObjectSeen) -> Point:
    """The object's velocity to the goal, round the other objects near it.

    Every carrier's centre lies within r_obj + robot radius + reach of the object's, so every
    carrier sees the objects whose centres lie within the horizon below: all steer alike.
    """
    c = cfg(view)
    x0, y0, x1, y1 = c.goal
    dx, dy = (x0 + x1) / 2.0 - o.x, (y0 + y1) / 2.0 - o.y
    dist = max(1e-6, math.hypot(dx, dy))
    hx, hy = dx / dist, dy / dist
    if view.int_var("detour") and view.now_s < view.float_var("detour_until"):
        turn = view.int_var("detour") * DETOUR_RAD  # the watchdog saw the carry stall
        cos, sin = math.cos(turn), math.sin(turn)
        hx, hy = hx * cos - hy * sin, hx * sin + hy * cos
    r_obj = c.obj_radius_m[o.id]
    horizon = c.sensing_m - (r_obj + c.robot_radius_m + c.reach_m)
    ax, ay = _avoid(view, (o.x, o.y), (hx, hy), o.id, r_obj + c.carry_clearance_m, horizon)
    speed = c.transport_speed_mps
    vx, vy, _ = _limit(speed * (hx + ax), speed * (hy + ay), speed)
    return vx, vy


def near_wall_heading(view: View) -> bool:
    """True when the robot is near a wall and its heading points into it."""
    c = cfg(view)
    x, y, _ = obs_of(view).pose
    w, h = c.arena
    margin = c.wall_margin_m
    if margin < x < w - margin and margin < y < h - margin:
        return False
    heading = view.float_var("heading")
    cx, cy = math.cos(heading), math.sin(heading)
    return (
        (x <= margin and cx < 0)
        or (x >= w - margin and cx > 0)
        or (y <= margin and cy < 0)
        or (y >= h - margin and cy > 0)
    )


def at_goal(view: View) -> bool:
    """The robot is where a carrier of an object just delivered would be: by the goal."""
    c = cfg(view)
    x, y, _ = obs_of(view).pose
    x0, y0, x1, y1 = c.goal
    dx, dy = max(x0 - x, 0.0, x - x1), max(y0 - y, 0.0, y - y1)
    reach = max(c.obj_radius_m.values(), default=0.0) + c.robot_radius_m + c.reach_m
    return math.hypot(dx, dy) <= reach + 0.5


def inward_heading(view: View) -> float:
    """A heading towards the arena's interior, jittered so robots do not file in lines."""
    x, y, _ = obs_of(view).pose
    w, h = cfg(view).arena
    return math.atan2(h / 2.0 - y, w / 2.0 - x) + view.rng.uniform(-1.0, 1.0)
