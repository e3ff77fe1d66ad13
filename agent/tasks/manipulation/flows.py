"""Flows and guards of the cooperative-manipulation roles (paper §5): pure functions of a View.

Task parameters (``view.params``), set by the composition root from the scenario:
``team`` (ids), ``box`` (object id), ``goal`` (x_min, y_min, x_max, y_max), ``offsets``
({id: (dx, dy)}: each robot's place relative to the box centre once docked), ``dock_xy``
({id: (x, y)}), ``holonomic`` ({id: bool}), ``sensing_m`` ({id: m}), ``turn_radius_m``
({id: m}), ``arena`` ((x_min, y_min, x_max, y_max): the map's extent), ``arm_max_m`` and ``reach_m``
({id: m}: each arm's breaking deflection, and how far outside its anchor a robot docks; read
by `agent.tasks.manipulation.arm`), ``comm``
("explicit" | "implicit"), ``dock_order`` ("together" | "turn"), and the tunables in
``DEFAULTS``.

The names of the roles (the automaton's modes) are declared here, the module the automaton
and its failover edges both build on, so that every module of the task spells them alike.
"""

from __future__ import annotations

import math
from collections.abc import Collection, Mapping
from typing import Any

from agent.automaton.model import Actuation, Value, View
from agent.controllers import (
    UNBOUNDED,
    Bounds,
    Point,
    blocking,
    clamp,
    follow_holonomic,
    follow_unicycle,
    holonomic_to,
    limit_norm,
    limit_turn,
    path_length,
    plan,
    to_world,
    unicycle_to,
    wrap,
)
from wire.body import WALL_ID_BASE, ObjectSeen, Observation
from wire.messages import State

# The modes of the automaton (`agent.tasks.manipulation.automaton`). Traces, scenario files and
# other packages use these strings: their values must not change.
DOCK = "Dock"
DOCKED = "Docked"
TRANSPORT = "Transport"  # composite: Lead | Follow | Accept
LEAD = "Lead"
FOLLOW = "Follow"
ACCEPT = "Accept"
WAIT = "Wait"
DONE = "Done"

DEFAULTS: Mapping[str, Any] = {
    "speed_mps": 0.3,
    "dock_gain": 1.5,
    "formation_gain": 1.5,
    "unicycle_formation_gain": 1.5,
    "arm_gain": 2.0,
    "arm_gain_lateral": 4.0,
    "lookahead_m": 1.6,
    "robot_clearance_m": 0.3,
    "request_period_s": 1.0,
    "lead_min_s": 2.0,
    "resign_cooldown_s": 6.0,
    "backup_s": 3.0,
    "back_speed_mps": 0.15,
    "back_s": 2.5,
    "push_threshold_m": 0.015,
    "stall_s": 1.0,
    "wedge_s_max": 3.0,  # a leader that drives without moving this long resigns
    "return_back_s": 2.5,
    "implicit_cooldown_s": 4.0,
    "goal_slow_m": 0.8,
    "estimate_stale_s": 1.0,  # a follower's news of the leader older than this: yield to the arm
    "silence_s": 3.0,  # a pair that has heard nothing of each other this long: `unheard`
    "heading_gain": 2.0,  # k3 of eq. 11, and a holonomic leader's heading keeping
    "leader_arm_gain": 1.0,  # f, g of eqs. 9-10: a holonomic follower relaxes the leader's arm
    "carry": "as_docked",  # or "lengthwise": a holonomic leader turns the box along its path
    "turn_rate_max": 0.3,  # rad/s: how fast a leader turns the formation (carry lengthwise)
}
EVIDENCE_DT_S = 0.25  # the most time one step adds to an evidence timer (`evidence`)
BOX_LAG_S = 1.0  # the lag of a leader's smoothed box position (`box_speed`)
ARM_SOFT = 0.75  # of the arm's breaking deflection: its reflex begins (`arm`)
ARM_HARD = 0.95  # of the arm's breaking deflection: its reflex alone drives
BODY_AHEAD_MAX = 0.2  # rad: how far a leader's body may turn ahead of the formation it turns
LEAD_SLOW = 0.55  # of a follower's breaking deflection: its leader slows (`team_throttle`)


def p(view: View, name: str) -> Any:
    """A task parameter, else its default."""
    return view.params[name] if name in view.params else DEFAULTS[name]


def passing(view: View) -> bool:
    """Explicit hand-overs pass the lead in one message (``handover = "pass"``, the paper's
    §5.1: the leader "sends another message passing the leadership")."""
    return p(view, "comm") != "implicit" and view.params.get("handover") == "pass"


def obs_of(view: View) -> Observation:
    """The current observation (the manipulation task always steps on one)."""
    obs = view.obs
    assert isinstance(obs, Observation)
    return obs


def box_seen(view: View) -> ObjectSeen | None:
    """The carried box, if in sight."""
    box = p(view, "box")
    for o in obs_of(view).objects:
        if o.id == box:
            return o
    return None


def goal_center(view: View) -> Point:
    """The centre of the goal rectangle."""
    x0, y0, x1, y1 = p(view, "goal")
    return (x0 + x1) / 2.0, (y0 + y1) / 2.0


def box_in_goal(view: View) -> bool:
    """True once the box's centre is inside the goal rectangle."""
    box = box_seen(view)
    if box is None:
        return False
    x0, y0, x1, y1 = p(view, "goal")
    return bool(x0 <= box.x <= x1 and y0 <= box.y <= y1)


def holding(view: View) -> bool:
    """True while this robot's arm holds the box."""
    return bool(obs_of(view).grasping == p(view, "box"))


def holonomic(view: View) -> bool:
    """True if this robot has a holonomic drive."""
    return bool(p(view, "holonomic")[view.robot])


def offset(view: View, robot: int) -> Point:
    """A robot's formation offset from the box centre."""
    dx, dy = p(view, "offsets")[robot]
    return float(dx), float(dy)


def leader_state(view: View) -> State | None:
    """The latest broadcast of the peer that leads the highest term, if any is leading."""
    best: State | None = None
    for state in view.peers.values():
        if state.role == LEAD and (best is None or state.term > best.term):
            best = state
    return best


def leader_velocity(view: View, leader: State) -> tuple[float, float, float]:
    """The leader's commanded velocity in the world frame (vx, vy, omega), from its broadcast.

    A leader broadcasts its own command: a world-frame (vx, vy) for a holonomic drive, a
    forward speed for a unicycle, turned here by the leader's heading. A follower of another
    drive than its leader's would otherwise read one frame as the other. A leader that turns
    the formation on purpose (``wf``, `formation_rate`) gives that rate as the omega.
    """
    d = leader.data
    ux, uy, uw = float(d.get("ux", 0.0)), float(d.get("uy", 0.0)), float(d.get("uw", 0.0))
    wf = d.get("wf")
    if isinstance(wf, float):  # the formation's own turn rate (`formation_rate`)
        uw = wf
    if p(view, "holonomic")[leader.sender]:
        return ux, uy, uw
    theta = leader.pose[2]
    return ux * math.cos(theta), ux * math.sin(theta), uw


def leader_heading_speed(view: View, leader: State) -> tuple[float, float]:
    """The leader's heading and forward speed as a unicycle follower tracks them (eqs. 7-8):
    a unicycle leader's own; for a holonomic leader, whose heading says nothing of where it
    goes, the direction and speed of its commanded velocity."""
    d = leader.data
    if not p(view, "holonomic")[leader.sender]:
        return leader.pose[2], float(d.get("ux", 0.0))
    vx, vy = float(d.get("ux", 0.0)), float(d.get("uy", 0.0))
    speed = math.hypot(vx, vy)
    if speed < 0.02:
        return leader.pose[2], 0.0
    return math.atan2(vy, vx), speed


def obstacle_points(view: View) -> list[Point]:
    """Nearest points of the obstacles in sight (walls are not obstacles to go round: the
    arena is convex, so a straight path between two points in it stays in it)."""
    return [(o.x, o.y) for o in obs_of(view).obstacles if o.id < WALL_ID_BASE]


def arena_bounds(view: View, margin_m: float) -> Bounds:
    """Where a point keeps margin_m from the arena's walls (``arena``: the map's extent)."""
    if "arena" not in view.params:
        return UNBOUNDED
    x0, y0, x1, y1 = view.params["arena"]
    return x0 + margin_m, y0 + margin_m, x1 - margin_m, y1 - margin_m


def formation_clearance(view: View) -> float:
    """How far the box centre's path must stay from obstacle points to clear the formation."""
    reach = max(math.hypot(*offset(view, r)) for r in p(view, "team"))
    return reach + float(p(view, "robot_clearance_m"))


FELT_MAX = 4  # the obstacle points a leader remembers having felt (`felt`, `held`)


def planning_points(view: View) -> list[Point]:
    """The obstacle points a leader plans around: those in sight, and the last ``FELT_MAX``
    it felt (`felt`: alone, backing up blind; `held`: a follower held out of its sight)."""
    flat = view.tuple_var("felt")
    return [*obstacle_points(view), *zip(flat[0::2], flat[1::2], strict=True)]


def _remember(view: View, x: float, y: float) -> Mapping[str, Value]:
    """Add an obstacle point felt to those remembered, forgetting the oldest past FELT_MAX.

    One point only, replaced at each backup, was not enough: a lone robot pushing from behind
    felt the hidden obstacle on one side of its box, went round it, felt it on the other side,
    forgot the first and went back, for 220 s (chaos ``--team --replay 12:70``)."""
    return {"felt": (*view.tuple_var("felt"), x, y)[-2 * FELT_MAX :]}


def felt(view: View) -> Mapping[str, Value]:
    """A lone leader that backs up wedged with nothing in sight on its way (its sensors reach
    less far than its formation: a robot pushing the box from behind, its teammate dead at the
    front) records an obstacle point where the formation's front meets its way: the box
    centre plus the formation's reach ahead along the way's first leg. Without it the robot
    backed up and drove straight into what it could not see again, every 9 s, until the run
    timed out (chaos ``--replay 27:7884``). One with an obstacle in sight on its way is not
    blind: nothing is recorded. A leader with teammates resigns instead, and records nothing
    here: a point at its formation's front was tried, and the resigner, leading again, went
    round where nothing was (8 of 450 runs that had completed failed); `held` records the one
    case a resigner can tell."""
    if view.float_var("wedged_s") < float(p(view, "wedge_s_max")):
        return {}
    ahead = _way_ahead(view)
    if ahead is None:
        return {}
    start, way, (dx, dy) = ahead
    if blocking(start, way, obstacle_points(view), formation_clearance(view)) >= 0:
        return {}
    front = max(ox * dx + oy * dy for ox, oy in (offset(view, r) for r in p(view, "team")))
    return _remember(view, start[0] + front * dx, start[1] + front * dy)


def _way_ahead(view: View) -> tuple[Point, Point, Point] | None:
    """The box centre, the first waypoint of its plan and the unit direction to it (None when
    the box is at that waypoint)."""
    start = box_centre(view)
    way = box_path(view)[0]
    dx, dy = way[0] - start[0], way[1] - start[1]
    norm = math.hypot(dx, dy)
    return None if norm < 1e-6 else (start, way, (dx / norm, dy / norm))


def held(view: View) -> Mapping[str, Value]:
    """A leader that resigns wedged while a holonomic follower's arm strains (past
    ``LEAD_SLOW``), with no obstacle in its own sight, records an obstacle point just
    ahead of that follower along the way: a robot that can move every way the box does is
    held by something the leader cannot sense. Without it the resigner, leading again after
    the backup, drove the box back to the same place: an implicit team of six, its leader at
    the front killed, traded the lead every few seconds for 250 s while the front follower was
    held at an obstacle 1.03 m from the new leader, past its sensing (chaos ``--team --replay
    11:16``). A unicycle follower's arm strains in a turn too (it cannot slide sideways), which
    says nothing of an obstacle: a point recorded then sent the resigner round nothing, over
    and over (``--replay 27:33``)."""
    if view.float_var("wedged_s") < float(p(view, "wedge_s_max")) or not view.peers:
        return {}
    holonomic_peers = (peer for peer in view.peers if p(view, "holonomic").get(peer, False))
    strain = {peer: peer_strain(view, peer) for peer in holonomic_peers}
    worst = max(strain, key=lambda peer: (strain[peer], -peer), default=-1)
    if worst < 0 or strain[worst] < LEAD_SLOW or obstacle_points(view):
        return {}
    ahead = _way_ahead(view)
    if ahead is None:
        return {}
    (ux, uy), clearance = ahead[2], float(p(view, "robot_clearance_m"))
    x, y, _ = view.peers[worst].pose
    return _remember(view, x + clearance * ux, y + clearance * uy)


def box_path(view: View) -> list[Point]:
    """The leader's plan for the box centre: waypoints to the goal around the obstacles it
    knows of (`planning_points`), round the first one on the side this robot chose for it
    (`detour_side`)."""
    start = box_centre(view)
    clearance = formation_clearance(view)
    bounds = arena_bounds(view, clearance)
    points = planning_points(view)
    side = _kept_side(view, start, points, clearance)
    return plan(start, goal_center(view), points, clearance, bounds=bounds, side=side)


SIDE_SWITCH = 1.5  # a kept detour side is given up once its way is this much longer


def _kept_side(view: View, start: Point, points: list[Point], clearance: float) -> float:
    """The side kept for the first obstacle in the way (0: none kept for it)."""
    side = view.float_var("side")
    hit = blocking(start, goal_center(view), points, clearance)
    if side == 0.0 or hit < 0:
        return 0.0
    px, py = points[hit]
    same = math.hypot(px - view.float_var("side_x"), py - view.float_var("side_y")) < clearance
    return side if same else 0.0


def detour_side(view: View) -> tuple[float, float, float] | None:
    """The side to pass the first obstacle in the way on (+1 left, -1 right), with the
    obstacle point, or None with nothing in the way: the side kept for that obstacle while
    its way is at most SIDE_SWITCH times the other's, else the side of the shorter way.

    A leader that chose afresh each tick flipped between two ways round an obstacle by a
    wall (one squeezed by the wall, one round the far side) whenever the box's motion moved
    the obstacle's nearest point or the wall's room across a threshold; the box, pulled
    half one way and half the other, went straight on into the obstacle, and the leader
    resigned at it over and over (chaos ``--replay 23:24``, ``4:2025``)."""
    start = box_centre(view)
    clearance = formation_clearance(view)
    points = planning_points(view)
    hit = blocking(start, goal_center(view), points, clearance)
    if hit < 0:
        return None
    bounds, goal = arena_bounds(view, clearance), goal_center(view)
    ways = {
        side: path_length(start, plan(start, goal, points, clearance, bounds=bounds, side=side))
        for side in (1.0, -1.0)
    }
    kept = _kept_side(view, start, points, clearance)
    if kept != 0.0 and ways[kept] <= SIDE_SWITCH * ways[-kept]:
        side = kept
    else:
        side = 1.0 if ways[1.0] < ways[-1.0] else -1.0
    return side, points[hit][0], points[hit][1]


def side_changed(view: View) -> bool:
    """The side to pass the obstacle in the way on is not the one kept, or the obstacle's
    nearest point has moved on by half the clearance (along a long obstacle: the point kept
    follows it, and so does the side)."""
    choice = detour_side(view)
    if choice is None:
        return False
    moved = math.hypot(choice[1] - view.float_var("side_x"), choice[2] - view.float_var("side_y"))
    return choice[0] != view.float_var("side") or moved > 0.5 * formation_clearance(view)


def side_failed(view: View) -> Mapping[str, Value]:
    """A leader wedged on its way round an obstacle (resigning, or backing up alone) takes
    the other way when it leads there again: the way it kept is blocked by what it could
    not sense (chaos ``--replay 23:333``: pressed against the obstacle on the side it kept,
    four times, when the other way was clear and shorter)."""
    if view.float_var("wedged_s") >= float(p(view, "wedge_s_max")):
        return {"side": -view.float_var("side")}
    return {}


def keep_side(view: View) -> Mapping[str, Value]:
    """Keep the side chosen, and the obstacle point it is for."""
    choice = detour_side(view)
    assert choice is not None  # the guard found an obstacle in the way
    return {"side": choice[0], "side_x": choice[1], "side_y": choice[2]}


def box_centre(view: View) -> Point:
    """The box centre: as sensed, else as this robot estimates it (`box_estimate`)."""
    box = box_seen(view)
    return (box.x, box.y) if box is not None else box_estimate(view)


def box_estimate(view: View) -> Point:
    """Where the box centre is, by this robot's own pose and its place in the formation."""
    x, y, _ = obs_of(view).pose
    ox, oy = offset(view, view.robot)
    return x - ox, y - oy


def latch_dir(view: View) -> Point:
    """The unit direction, in this robot's body frame, from its centre to its latch point.

    The latch point is where the anchor was at the grasp, on the line from the robot towards
    the box centre (docking places a robot outward of its anchor, on that line).
    """
    x, y, th = obs_of(view).pose
    bx, by = box_centre(view)
    c, s = math.cos(th), math.sin(th)
    fx, fy = c * (bx - x) + s * (by - y), -s * (bx - x) + c * (by - y)
    norm = math.hypot(fx, fy)
    return (fx / norm, fy / norm) if norm > 1e-9 else (1.0, 0.0)


def lateral_gain(view: View) -> float:
    """A turn rate per metre of lateral deflection that relaxes the arm where it is now.

    Turning moves a latch ahead of the centre (x > 0) sideways with the turn and one behind
    against it, so the gain is arm_gain_lateral times the latch's x. This is for robots that
    relax their arm on the spot (beside the leader, or yielding to it); a follower in tandem
    keeps eqs. 7-8's g(x_a) as the paper has it: driving on behind the leader, it turns
    towards the pull, and its latch follows as a trailer's hitch does. A robot at the box's
    front with that g beside the leader turns the wrong way and jackknifes until the grasp
    breaks (`tests/test_manipulation_regressions.py`).
    """
    return float(p(view, "arm_gain_lateral")) * latch_dir(view)[0]


def team_strain(view: View) -> float:
    """The largest arm strain among the peers, by their latest states (``ax``, ``ay``)."""
    return max((peer_strain(view, peer) for peer in view.peers), default=0.0)


def peer_strain(view: View, peer: int) -> float:
    """A peer's arm strain by its latest state (0 without a well-formed ``ax``, ``ay``)."""
    arm_max, st = view.params.get("arm_max_m") or {}, view.peers[peer]
    ax, ay, limit = st.data.get("ax"), st.data.get("ay"), arm_max.get(peer)
    if isinstance(ax, float) and isinstance(ay, float) and limit:
        return math.hypot(ax, ay) / float(limit)
    return 0.0


def team_throttle(view: View) -> float:
    """The share of its speed a leader keeps: 1 while every peer's arm is below ``LEAD_SLOW``
    of its limit, falling to 0 at ``ARM_SOFT``, where the follower's own reflex begins.

    A follower held back (by an obstacle only it senses, or a turn it cannot make) would
    otherwise be dragged until its grasp breaks: its reflex alone cannot free it when the
    obstacle is where its latch must go. The leader learns the strain from the follower's
    state (10 Hz); stopping before the reflex begins leaves the box's momentum and the
    state's delay the reflex's margin."""
    strain = team_strain(view)
    return min(1.0, max(0.0, (ARM_SOFT - strain) / (ARM_SOFT - LEAD_SLOW)))


def own_throttle(view: View) -> float:
    """The share of its command a robot passes on to its followers as the formation's
    velocity: the share that is its role's own, 1 below ``ARM_SOFT`` of its arm's limit,
    falling to 0 at ``ARM_HARD``, where its arm's reflex alone drives (`arm.relieve`).

    The reflex's command (move with the box) is no direction for the formation. A leader
    pinned between the box and an obstacle commanded "with the box", into the obstacle, and
    followers that drove that velocity pushed the box further into its arm until the grasp
    broke (chaos ``--replay 6:7230``). Held back, they stop pushing, the box stops, and the
    leader finds itself wedged and backs up. (Throttling from ``LEAD_SLOW``, as for the
    followers' arms, slowed turns that strain the leader's arm: 400 runs at seed 13, 5 more
    timeouts without faults.)"""
    return 1.0 - reflex_blend(view)


def reflex_blend(view: View) -> float:
    """How much of a robot's command is its arm's reflex (`arm.relieve`): 0 below ``ARM_SOFT``
    of its breaking deflection, rising to 1 at ``ARM_HARD``."""
    blend = (arm_strain(view) - ARM_SOFT) / (ARM_HARD - ARM_SOFT)
    return min(1.0, max(0.0, blend))


def arm_strain(view: View) -> float:
    """The arm's deflection as a fraction of its breaking deflection (0 if not holding)."""
    if not holding(view) or "arm_max_m" not in view.params:
        return 0.0
    arm = obs_of(view).arm
    return math.hypot(arm[0], arm[1]) / float(view.params["arm_max_m"][view.robot])


def grasp(view: View) -> int:
    """The object to hold: the box."""
    return int(p(view, "box"))


# -- flows -------------------------------------------------------------------------------------


def dock_flow(view: View) -> Actuation:
    """Paper §5.1 Dock: proportional approach to the grasp point, asking to grasp the box."""
    obs = obs_of(view)
    if holding(view) or not my_turn_to_dock(view):
        return Actuation(grasp=grasp(view))
    target = tuple(p(view, "dock_xy")[view.robot])
    gain, speed = float(p(view, "dock_gain")), float(p(view, "speed_mps"))
    if holonomic(view):
        u = holonomic_to(obs.pose, (target[0], target[1]), gain, speed)
    else:
        radius = float(p(view, "turn_radius_m")[view.robot])
        u = unicycle_to(obs.pose, (target[0], target[1]), gain, speed, radius)
    return Actuation(u, grasp(view))


def my_turn_to_dock(view: View) -> bool:
    """Docking together: always. In turn: once every lower id has reported docked, or was
    lost before it did and is still not heard (it will never say so)."""
    if p(view, "dock_order") != "turn":
        return True
    flat = view.tuple_var("docked_d")  # robot, distance, robot, distance, ...
    docked = {int(flat[i]) for i in range(0, len(flat), 2)}
    gone = {int(r) for r in view.tuple_var("lost")} - set(view.peers)
    return all(r in docked or r in gone for r in p(view, "team") if r < view.robot)


def hold_flow(view: View) -> Actuation:
    """Stand still, keep holding the box."""
    return Actuation(grasp=grasp(view))


def lead_flow(view: View) -> Actuation:
    """Lead: drive the formation along the planned path, or back up, or stop in the goal."""
    if view.vars["reason"] == "backup":
        return _backup(view)
    path = box_path(view)
    goal = goal_center(view)
    start = box_centre(view)
    wx, wy = path[0]
    dist = math.hypot(wx - start[0], wy - start[1])
    speed = float(p(view, "speed_mps"))
    to_goal = math.hypot(goal[0] - start[0], goal[1] - start[1])
    speed *= min(1.0, max(0.2, to_goal / float(p(view, "goal_slow_m"))))
    if dist < 1e-6:
        return hold_flow(view)
    vx, vy = speed * (wx - start[0]) / dist, speed * (wy - start[1]) / dist
    if holonomic(view):
        return _lead_holonomic(view, start, (vx, vy))
    return _lead_unicycle(view, (wx, wy), start)


def _lead_holonomic(view: View, box_xy: Point, v: Point) -> Actuation:
    """Drive along the path (v) and keep this robot's place beside the box centre; the place
    term may slow the leader along the path by at most half, never stop it: a formation
    that lags (followers that have not yet felt the pull) would otherwise hold the leader
    back for good, each waiting for the other.

    Carrying ``lengthwise`` (``carry`` in the task's parameters), the leader also turns the
    formation about the box centre until the box's heading (its x axis as placed) lies along
    the path, at most ``turn_rate_max``, slowing its way as the error grows (stopped beyond a
    quarter turn): its place turns with it, and the followers' places turn with the leader
    (eqs. 9–11). Otherwise the leader keeps its heading and the box does not turn."""
    x, y, th = obs_of(view).pose
    ox, oy = offset(view, view.robot)
    omega = keep_heading(view)
    if p(view, "carry") == "lengthwise":
        turned = formation_turn(view)
        c, s = math.cos(turned), math.sin(turned)
        ox, oy = c * ox - s * oy, s * ox + c * oy
        if math.hypot(v[0], v[1]) > 1e-9:
            err = _axis_error(view, v, turned)
            rate = _turn_rate(view, err)
            # The body turns with the formation, never far ahead of it: the followers' places
            # turn with the leader's heading (eqs. 9-10), and a body that turned ahead of the
            # box (its arm bending) would send them where the box is not.
            ahead = abs(wrap(th - view.float_var("heading_ref") - turned))
            omega += rate * max(0.0, 1.0 - ahead / BODY_AHEAD_MAX)
            keep = max(0.0, math.cos(err))
            v = (keep * v[0] - rate * oy, keep * v[1] + rate * ox)
    k = float(p(view, "formation_gain"))
    ex, ey = k * (box_xy[0] + ox - x), k * (box_xy[1] + oy - y)
    speed = math.hypot(v[0], v[1])
    if speed > 1e-9:
        along = (ex * v[0] + ey * v[1]) / speed
        if along < -0.5 * speed:  # take back what brakes beyond half the path speed
            cut = -0.5 * speed - along
            ex, ey = ex + cut * v[0] / speed, ey + cut * v[1] / speed
    ux, uy = limit_norm(v[0] + ex, v[1] + ey, 1.5 * float(p(view, "speed_mps")))
    return Actuation((ux, uy, omega), grasp(view))


def _axis_error(view: View, v: Point, turned: float) -> float:
    """The angle from the box's heading (as placed, turned as the formation has) to the way
    the path goes (v)."""
    return wrap(math.atan2(v[1], v[0]) - (float(p(view, "heading0_rad")) + turned))


def _turn_rate(view: View, err: float) -> float:
    """The rate a leader turns the formation at to bring the box's heading along its path."""
    return clamp(float(p(view, "heading_gain")) * err, float(p(view, "turn_rate_max")))


def formation_rate(view: View) -> float | None:
    """The rate at which this robot, leading, turns the formation (carrying lengthwise, a
    holonomic robot; None otherwise): broadcast as ``wf``, which followers feed forward
    (`leader_velocity`) in place of the leader's own turn rate, mostly its heading keeping
    against the box's torques."""
    if p(view, "carry") != "lengthwise" or not holonomic(view) or view.obs is None:
        return None
    start = box_centre(view)
    wx, wy = box_path(view)[0]
    v = (wx - start[0], wy - start[1])
    if math.hypot(v[0], v[1]) < 1e-6:
        return 0.0
    return _turn_rate(view, _axis_error(view, v, formation_turn(view)))


def formation_turn(view: View) -> float:
    """How far the formation has turned since it began to carry (zero unless the box is
    carried ``lengthwise``): the mean turn of the lines from this robot to each peer it
    hears, against the same lines between their docking places, each weighed by its length.
    The robots' positions are held to the box by their arms; their headings are not (a robot
    that turns in place turns ahead of the box, its arm bending). With no peer heard, zero:
    a robot alone cannot tell."""
    if p(view, "carry") != "lengthwise":
        return 0.0
    x, y, _ = obs_of(view).pose
    mx, my = offset(view, view.robot)
    sx = sy = 0.0
    for peer, state in view.peers.items():
        ox, oy = offset(view, peer)
        dx0, dy0 = ox - mx, oy - my
        dx, dy = state.pose[0] - x, state.pose[1] - y
        weight = math.hypot(dx0, dy0)
        if weight < 1e-6 or math.hypot(dx, dy) < 1e-6:
            continue
        turn = math.atan2(dy, dx) - math.atan2(dy0, dx0)
        sx, sy = sx + weight * math.cos(turn), sy + weight * math.sin(turn)
    return math.atan2(sy, sx) if sx != 0.0 or sy != 0.0 else 0.0


def _lead_unicycle(view: View, waypoint: Point, box_xy: Point) -> Actuation:
    """Drive to where this robot is when the box centre is at the waypoint.

    That place is the robot's offset from the box as it is now, not as it was docked: a
    formation that has turned carries its robots round with it, and a leader aiming by the
    docked offset would bring the box centre up to the formation's radius off its path, and
    circle the goal.
    """
    x, y, _ = obs_of(view).pose
    ox, oy = x - box_xy[0], y - box_xy[1]
    target = (waypoint[0] + ox, waypoint[1] + oy)
    radius = float(p(view, "turn_radius_m")[view.robot])
    u = unicycle_to(obs_of(view).pose, target, 1.0, float(p(view, "speed_mps")), radius)
    return Actuation(u, grasp(view))


def _backup(view: View) -> Actuation:
    back = -float(p(view, "back_speed_mps"))
    if holonomic(view):
        theta = obs_of(view).pose[2]
        return Actuation((back * math.cos(theta), back * math.sin(theta), 0.0), grasp(view))
    return Actuation((back, 0.0, 0.0), grasp(view))


def wait_flow(view: View) -> Actuation:
    """Wait: stop (explicit); reverse at constant speed (implicit resignation).

    A leader that was driving forward backs up; one that was backing up drives forward.
    """
    if p(view, "comm") != "implicit":
        return hold_flow(view)
    back = _backup(view)
    if view.vars["reason"] == "backup":
        return Actuation((-back.u[0], -back.u[1], 0.0), back.grasp)
    return back


def follow_flow(view: View) -> Actuation:
    """Follow: eqs. 9–11 (holonomic) or 7–8 (unicycle), on the leader's broadcast estimates."""
    obs = obs_of(view)
    leader = leader_state(view)
    arm = obs.arm
    if leader is None:
        if unheard(view):
            return _push_unheard(view)
        if p(view, "comm") == "implicit" and not steerless(view):
            return Actuation(view.cmd, grasp(view))  # keep pushing as the last leader asked
        return hold_flow(view)
    if unheard(view):
        return _push_unheard(view)
    if view.now_s - leader.t_s > float(p(view, "estimate_stale_s")):
        return _yield_to_arm(view)
    if holonomic(view):
        k = float(p(view, "formation_gain"))
        u = follow_holonomic(
            obs.pose,
            (leader.pose[0], leader.pose[1], leader_frame(leader)),
            (*leader_velocity(view, leader)[:2], leader_frame_rate(leader)),
            place_from_leader(view, leader),
            (k, k, float(p(view, "heading_gain"))),
            to_world(obs.pose, arm[0], arm[1]),
            float(p(view, "arm_gain")),
            leader_arm(leader),
            float(p(view, "leader_arm_gain")),
        )
        ux, uy = limit_norm(u[0], u[1], 1.5 * float(p(view, "speed_mps")))
        return Actuation((ux, uy, u[2]), grasp(view))
    if _in_tandem(view, leader):
        return _follow_unicycle(view, leader)
    return _follow_unicycle_beside(view, leader)


def steerless(view: View) -> bool:
    """Nobody leads because the last leader cannot steer: its lease lapsed (this robot's or a
    peer's, ``lapsed`` in its state), or it was lost leading (a lost robot's last state says
    it led, with a term no robot heard has passed).

    Implicit followers otherwise push on, while nobody leads, as the last leader asked: that
    is how a resigner's heir feels it back off (`stalled`). A lapsed or lost leader is no
    resigner: followers that pushed on drove the box blind (chaos ``--replay 23:1470``: a
    leader whose lease lapsed in a partition pushed on as it had led, into an obstacle, while
    five robots pushed the box on, until its grasp broke)."""
    if view.vars.get("lapsed") is True or any(
        s.data.get("lapsed") is True for s in view.peers.values()
    ):
        return True
    newest = max((s.term for s in view.peers.values()), default=-1)
    return any(s.role == LEAD and s.term >= newest for s in view.gone.values())


def place_from_leader(view: View, leader: State) -> tuple[float, float, float]:
    """This robot's place relative to the leader, in the leader's frame (eqs. 9–11): its
    docking offset from the leader's, and its heading less the leader's, both as they were
    when each began to carry (``heading_ref``; the leader broadcasts its own as ``href``).
    So the place turns as the leader's frame does (`leader_frame`). A leader whose state
    lacks ``href`` is taken not to have turned: the place stays fixed in the world, at the
    heading this robot kept."""
    me, them = offset(view, view.robot), offset(view, leader.sender)
    rx, ry = me[0] - them[0], me[1] - them[1]
    lth = carrying_heading(leader)
    c, s = math.cos(lth), math.sin(lth)
    return c * rx + s * ry, -s * rx + c * ry, wrap(view.float_var("heading_ref") - lth)


def leader_frame(leader: State) -> float:
    """The heading of the leader's frame (eqs. 9–11): the heading it began to carry at
    (``href``) turned as it turns the formation (``turn``, carrying lengthwise), not the
    heading of its body, which the box's torques twist (a holonomic leader twisted by 80°
    swung its followers' places round it until a grasp broke: chaos ``--replay 22:7533``).
    A leader whose state lacks ``href``: its body's heading."""
    turn = leader.data.get("turn", 0.0)
    if not isinstance(leader.data.get("href"), float):
        return leader.pose[2]
    return carrying_heading(leader) + (turn if isinstance(turn, float) else 0.0)


def leader_frame_rate(leader: State) -> float:
    """The rate at which `leader_frame` turns, fed forward with the leader's velocity: the
    rate it turns the formation at (``wf``, carrying lengthwise), else none for a leader whose
    frame is fixed by ``href``. Not the leader's body's turn rate: a unicycle leader turning on
    the spot, or a holonomic one keeping its heading, turns its body and not the box, and
    followers fed that rate swung round it while their places stood still, until a grasp broke
    (chaos ``--replay 25:6018``: a unicycle leader turning on the spot at 1 rad/s in a team of
    five). A leader whose state lacks ``href``: its commanded turn rate."""
    wf, uw = leader.data.get("wf"), leader.data.get("uw", 0.0)
    if isinstance(wf, float):
        return wf
    if isinstance(leader.data.get("href"), float):
        return 0.0
    return uw if isinstance(uw, float) else 0.0


def carrying_heading(leader: State) -> float:
    """The heading the leader began to carry at (``href``), or its body's if its state lacks it."""
    ref = leader.data.get("href")
    return ref if isinstance(ref, float) else leader.pose[2]


def leader_arm(leader: State) -> Point:
    """The leader's arm deflection as it broadcast it (``ax``, ``ay``, in its own frame),
    in the world frame: the x̂_a of eqs. 9–11 (zero if its state lacks it)."""
    ax, ay = leader.data.get("ax"), leader.data.get("ay")
    if not isinstance(ax, float) or not isinstance(ay, float):
        return 0.0, 0.0
    return to_world(leader.pose, ax, ay)


def _in_tandem(view: View, leader: State) -> bool:
    """This robot's place is behind or ahead of the leader's, along the box's heading (the
    case of the paper's eqs. 7-8), rather than beside it."""
    me, them = offset(view, view.robot), offset(view, leader.sender)
    rx, ry = me[0] - them[0], me[1] - them[1]
    h0 = float(p(view, "heading0_rad"))
    along = rx * math.cos(h0) + ry * math.sin(h0)
    return abs(along) > 0.5 * math.hypot(rx, ry)


def _follow_unicycle_beside(view: View, leader: State) -> Actuation:
    """A unicycle beside the leader tracks its own formation point.

    Eqs. 7-8 make the follower the rear wheel of a bicycle whose front wheel is the leader;
    beside the leader that has no meaning (two robots abreast would steer apart). Instead the
    robot's place — its docking offset from the leader's, turned as the leader has turned —
    moves with the leader's velocity plus the leader's turn rate times the lever arm (a point
    of one rigid formation); the robot drives that velocity, corrected towards the place,
    turning to its direction, and relaxes its arm as in eqs. 7-8.
    """
    obs = obs_of(view)
    x, y, th = obs.pose
    lx, ly, lth = leader.pose
    vlx, vly, wl = leader_velocity(view, leader)
    me, them = offset(view, view.robot), offset(view, leader.sender)
    turn = lth - float(p(view, "heading0_rad"))
    c, s = math.cos(turn), math.sin(turn)
    rx, ry = (
        c * (me[0] - them[0]) - s * (me[1] - them[1]),
        s * (me[0] - them[0]) + c * (me[1] - them[1]),
    )
    k = float(p(view, "unicycle_formation_gain"))
    dx = vlx - wl * ry + k * (lx + rx - x)
    dy = vly + wl * rx + k * (ly + ry - y)
    speed = math.hypot(dx, dy)
    v = dx * math.cos(th) + dy * math.sin(th) + float(p(view, "arm_gain")) * obs.arm[0]
    heading = math.atan2(dy, dx) if speed > 0.02 else lth
    if v < 0.0 and speed > 0.02:  # going backwards: point the tail, not the nose
        heading = wrap(heading + math.pi)
    omega = 2.0 * wrap(heading - th) + lateral_gain(view) * obs.arm[1]
    radius = float(p(view, "turn_radius_m")[view.robot])
    return Actuation((v, 0.0, limit_turn(v, omega, radius)), grasp(view))


def keep_heading(view: View) -> float:
    """A holonomic robot's turn rate that keeps the heading it had as it began to carry
    (turned as the formation has turned, `formation_turn`, when the box is carried
    lengthwise).

    Its heading is otherwise free, and the box's contact torques turn it (20-40 degrees): its
    arm, fixed to its body, then no longer points where it was docked and it stops pulling.
    """
    ref = view.float_var("heading_ref") + formation_turn(view)
    err = wrap(ref - obs_of(view).pose[2])
    return float(p(view, "heading_gain")) * err


def _yield_to_arm(view: View) -> Actuation:
    """Follow the box by the arm alone: move so as to relax it, as far as the drive allows.

    A follower whose latest news of the leader is older than ``estimate_stale_s`` (its
    broadcasts lost, or the leader cut off) would otherwise drive to where the leader was:
    while the leader drives on, the arms stretch until a grasp breaks. Yielding to the arm,
    the follower goes where the box pulls it, as the paper's implicit communication does.
    """
    obs = obs_of(view)
    k = float(p(view, "arm_gain"))
    if holonomic(view):
        ax, ay = to_world(obs.pose, obs.arm[0], obs.arm[1])
        ux, uy = limit_norm(k * ax, k * ay, 1.5 * float(p(view, "speed_mps")))
        return Actuation((ux, uy, keep_heading(view)), grasp(view))
    v = k * obs.arm[0]
    omega = lateral_gain(view) * obs.arm[1]
    radius = float(p(view, "turn_radius_m")[view.robot])
    return Actuation((v, 0.0, limit_turn(v, omega, radius)), grasp(view))


def _push_unheard(view: View) -> Actuation:
    """An unheard follower (`unheard`): eqs. 7-8 with the leader's state estimated by what this
    robot holds: its heading as the box's axis (the line from this robot through the box
    centre, the way this robot faces), its speed as the push this robot last made
    (``push_v``); the arm's deflection trims both.

    Yielding to the arm alone, it would leave a box that needs both robots standing; pushing
    on, it keeps the formation going, and the box stands against it only when the other robot
    stops or reverses, or the box is caught."""
    obs = obs_of(view)
    x, y, th = obs.pose
    bx, by = box_centre(view)
    axis = math.atan2(by - y, bx - x)
    if math.cos(wrap(axis - th)) < 0.0:
        axis = wrap(axis + math.pi)
    other = partner(view)
    assert other is not None  # unheard: a pair
    me, them = offset(view, view.robot), offset(view, other)
    distance = max(0.3, math.hypot(me[0] - them[0], me[1] - them[1]))
    arm_k, lateral_k = float(p(view, "arm_gain")), float(p(view, "arm_gain_lateral"))
    v, _, omega = follow_unicycle(
        obs.pose, axis, view.float_var("push_v"), distance, obs.arm, arm_k, lateral_k
    )
    radius = float(p(view, "turn_radius_m")[view.robot])
    return Actuation((v, 0.0, limit_turn(v, omega, radius)), grasp(view))


def _follow_unicycle(view: View, leader: State) -> Actuation:
    """Eqs. 7–8, plus a proportional term on this robot's place in the formation.

    The paper's eqs. 7–8 are for two robots in tandem; with more robots beside and behind the
    leader, each follower also steers towards its own formation point (its docking offset from
    the leader's, turned with the leader's heading), as the paper's other cases do.
    """
    obs = obs_of(view)
    lx, ly, l_pose_th = leader.pose
    lth, v_l = leader_heading_speed(view, leader)
    me, them = offset(view, view.robot), offset(view, leader.sender)
    distance = max(0.3, math.hypot(me[0] - them[0], me[1] - them[1]))
    u = follow_unicycle(
        obs.pose,
        lth,
        v_l,
        distance,
        obs.arm,
        float(p(view, "arm_gain")),
        float(p(view, "arm_gain_lateral")),
    )
    turn = l_pose_th - float(p(view, "heading0_rad"))  # how far the formation has turned
    c, s = math.cos(turn), math.sin(turn)
    rx, ry = me[0] - them[0], me[1] - them[1]
    tx, ty = lx + c * rx - s * ry - obs.pose[0], ly + s * rx + c * ry - obs.pose[1]
    th = obs.pose[2]
    ex, ey = math.cos(th) * tx + math.sin(th) * ty, -math.sin(th) * tx + math.cos(th) * ty
    k = float(p(view, "unicycle_formation_gain"))
    v = u[0] + k * ex
    omega = u[2] + k * ey * (1.0 if v >= 0.0 else -1.0)
    radius = float(p(view, "turn_radius_m")[view.robot])
    return Actuation((v, 0.0, limit_turn(v, omega, radius)), grasp(view))


# -- guards ------------------------------------------------------------------------------------


def sees_unknown_obstacle(view: View) -> bool:
    """A follower sees an obstacle on its own path that lies outside the leader's sensing."""
    return unknown_obstacle(view) is not None


def unknown_obstacle(view: View) -> Point | None:
    """The obstacle point on this follower's path that the leader cannot sense, if any."""
    leader = leader_state(view)
    if leader is None or not holonomic(view):
        return None
    obs = obs_of(view)
    x, y, _ = obs.pose
    d = _travel_direction(view, leader)
    ahead = (x + d[0] * float(p(view, "lookahead_m")), y + d[1] * float(p(view, "lookahead_m")))
    points = obstacle_points(view)
    hit = blocking((x, y), ahead, points, float(p(view, "robot_clearance_m")))
    if hit < 0:
        return None
    lx, ly, _ = leader.pose
    reach = float(p(view, "sensing_m")[leader.sender])
    if math.hypot(points[hit][0] - lx, points[hit][1] - ly) <= reach:
        return None
    return points[hit]


def _travel_direction(view: View, leader: State) -> Point:
    vx, vy, _ = leader_velocity(view, leader)
    speed = math.hypot(vx, vy)
    if speed > 0.05:
        return vx / speed, vy / speed
    gx, gy = goal_center(view)
    x, y, _ = obs_of(view).pose
    dist = max(1e-6, math.hypot(gx - x, gy - y))
    return (gx - x) / dist, (gy - y) / dist


def obstacle_passed(view: View) -> bool:
    """The obstacle this robot took the lead to avoid is behind the box (or out of mind)."""
    ox, oy = view.vars["avoid_x"], view.vars["avoid_y"]
    assert isinstance(ox, float) and isinstance(oy, float)
    box = box_seen(view)
    if box is None or not math.isfinite(ox):
        return True
    gx, gy = goal_center(view)
    dist = max(1e-6, math.hypot(gx - box.x, gy - box.y))
    ahead = ((ox - box.x) * (gx - box.x) + (oy - box.y) * (gy - box.y)) / dist
    return ahead < -float(p(view, "robot_clearance_m"))


def cannot_turn_in_time(view: View) -> bool:
    """A unicycle leader cannot clear the obstacle on its plan within its turning radius.

    The obstacle point, in the leader's frame, lies ox ahead and oy aside; clearing it by the
    formation's clearance needs a sideways shift of delta = clearance - |oy|, which an arc of
    radius R gains only over sqrt(2 R delta - delta^2) of forward travel.
    """
    if holonomic(view):
        return False
    box = box_seen(view)
    if box is None:
        return False
    points = planning_points(view)
    clearance = formation_clearance(view)
    hit = blocking((box.x, box.y), goal_center(view), points, clearance)
    if hit < 0:
        return False
    x, y, theta = obs_of(view).pose
    px, py = points[hit][0] - x, points[hit][1] - y
    ox = math.cos(theta) * px + math.sin(theta) * py
    oy = -math.sin(theta) * px + math.cos(theta) * py
    delta = clearance - abs(oy)
    if ox <= float(p(view, "robot_clearance_m")) or delta <= 0.0:
        return False  # an obstacle already beside the leader is being passed, not met
    radius = float(p(view, "turn_radius_m")[view.robot])
    needed = radius if delta >= radius else math.sqrt(2 * radius * delta - delta * delta)
    return ox < needed


def wedged(view: View) -> bool:
    """The robot drives but hardly moves (a leader pressed against something, or boxed in, or
    held back by a follower's strained arm, `team_throttle`): speeds compared with its
    command, a holonomic robot's being a world-frame (vx, vy), a unicycle's a forward speed.

    A holonomic leader reads the box's speed (`box_speed`), wedged under a tenth of its
    command: its own body rocks in its arm's give, a second one way and a second back, while
    a follower holds the box at an obstacle the leader cannot see (chaos ``--team --replay
    11:16``: it drove so for 250 s), and a box that needs all three of its robots crawls at a
    fifth of their command, their bodies with it, which is progress (``--team --replay 11:24``,
    fault-free: its leader resigned every 3 s to the end). A unicycle leader is wedged by its
    body's speed under three tenths of its command, or the box's under a tenth (the box's
    alone, tried, turned slow pushes of unicycle teams into resignation loops: 1 of 450 runs).
    Also wedged: a unicycle that turns on the spot but hardly turns (the formation holds it),
    a robot whose arm is strained past ``ARM_SOFT`` and hardly moves (the box holds it back,
    and the arm's reflex, `agent.tasks.manipulation.arm`, has taken over its command)."""
    obs, u = obs_of(view), view.cmd
    if arm_strain(view) > ARM_SOFT and math.hypot(obs.vel[0], obs.vel[1]) < 0.02:
        return True
    if team_throttle(view) < 0.5:  # a follower's arm holds the formation back
        return True
    v_cmd = math.hypot(u[0], u[1]) if holonomic(view) else abs(u[0])
    if v_cmd > 0.05:
        box = box_speed(view)
        box_stands = box is not None and box < 0.1 * v_cmd
        if box is not None and holonomic(view):
            return box_stands
        return box_stands or math.hypot(obs.vel[0], obs.vel[1]) < 0.3 * v_cmd
    w_cmd = 0.0 if holonomic(view) else abs(u[2])
    return w_cmd > 0.2 and abs(obs.vel[2]) < 0.3 * w_cmd


def box_speed(view: View) -> float | None:
    """The box centre's speed over about the last ``BOX_LAG_S``: its distance from its
    smoothed position (``box_fx``, ``box_fy``: a first-order lag, `box_lag_rates`) over the
    lag. None while the smoothing settles (the first 3 lags of a lead, as Lead's entry starts
    it at the box) or while the formation turns about the box (carrying lengthwise)."""
    if view.float_var("lead_s") < 3.0 * BOX_LAG_S:
        return None
    turn = formation_rate(view)
    if turn is not None and abs(turn) > 0.05:
        return None
    bx, by = box_centre(view)
    return math.hypot(bx - view.float_var("box_fx"), by - view.float_var("box_fy")) / BOX_LAG_S


def box_lag_rates(view: View) -> tuple[float, float]:
    """The rates of the smoothed box position: towards the box, at 1 / ``BOX_LAG_S``."""
    if view.obs is None:
        return 0.0, 0.0
    bx, by = box_centre(view)
    return (bx - view.float_var("box_fx")) / BOX_LAG_S, (by - view.float_var("box_fy")) / BOX_LAG_S


def evidence(view: View) -> float:
    """The rate at which an evidence timer (wedged, stalled) counts: 1, but over a step longer
    than ``EVIDENCE_DT_S`` (a robot that was paused, or stalled and catching up) only that much
    time in all — it observed nothing in between, and a pause is no proof of being stuck."""
    return 1.0 if view.dt_s <= EVIDENCE_DT_S else EVIDENCE_DT_S / view.dt_s


def wedge_rate(view: View) -> float:
    """Rate of the leader's wedge timer: counts while wedged, drops to zero at once otherwise."""
    if view.obs is not None and wedged(view):
        return evidence(view)
    return -view.float_var("wedged_s") / view.dt_s if view.dt_s > 0 else 0.0


def stalled(view: View) -> bool:
    """The robot pushes but does not move, its arm loaded against its own command.

    This is how a follower feels, through its compliant arm, a leader that reverses (implicit
    communication): the box stops while the follower still drives it.
    """
    obs = obs_of(view)
    u = view.cmd
    if holonomic(view):
        return False
    v_cmd, v_meas = u[0], obs.vel[0] * math.cos(obs.pose[2]) + obs.vel[1] * math.sin(obs.pose[2])
    pushed = math.hypot(obs.arm[0], obs.arm[1]) > float(p(view, "push_threshold_m"))
    loaded = obs.arm[0] * v_cmd < 0.0 and pushed
    return abs(v_cmd) > 0.05 and abs(v_meas) < 0.3 * abs(v_cmd) and loaded


def stall_rate(view: View) -> float:
    """Rate of the stall timer: counts while stalled, drops to zero at once otherwise."""
    if view.obs is not None and stalled(view):
        return evidence(view)
    value = view.vars["stall_s"]
    assert isinstance(value, float)
    return -value / view.dt_s if view.dt_s > 0 else 0.0


def partner(view: View) -> int | None:
    """The other robot of a pair of unicycles that holds the box at its two ends (front and
    back, along its heading: the paper's Labmates of Figs. 7-9), or None for any other team."""
    team: list[int] = p(view, "team")
    if len(team) != 2 or view.robot not in team or any(p(view, "holonomic")[r] for r in team):
        return None
    other = team[0] if team[1] == view.robot else team[1]
    me, them = offset(view, view.robot), offset(view, other)
    rx, ry = me[0] - them[0], me[1] - them[1]
    h0 = float(p(view, "heading0_rad"))
    along = rx * math.cos(h0) + ry * math.sin(h0)
    return other if abs(along) > 0.5 * math.hypot(rx, ry) else None


def unheard(view: View) -> bool:
    """Implicit communication in a pair (`partner`) that has heard nothing of the other robot
    for ``silence_s`` (nor learnt that it was lost): the exchange rests on the arm alone.

    A box one robot cannot move alone (k = 2) needs the follower's push, so a follower that
    hears nothing pushes on as it last did (``push_v``, `follow_flow`), and all its arm can
    feel of the other is whether the box moves: a resigner reversing stops it, and so does a
    box caught on something. So a follower takes the lead once it has felt the partner lead
    since its own last lead (`moved_rate`) and the box has then stood against its push for
    `unheard_take_s`: longer than a leader of a pair drives a box that stands (it resigns
    once wedged, ``wedge_s_max``, even within its resign cooldown; one that took over to back
    the formation up gives the lead back after ``backup_s``, rather than lead on from
    behind: `automaton`). Beyond two robots physics cannot tell the followers which of them
    is to lead, and a holonomic robot may drive the box any way: the broadcasts decide."""
    if p(view, "comm") != "implicit":
        return False
    other = partner(view)
    if other is None or other in view.gone:
        return False
    state = view.peers.get(other)
    return state is None or view.now_s - state.t_s > float(p(view, "silence_s"))


def push_to_goal(view: View) -> float:
    """The forward speed a unicycle pushes at to carry the box towards the goal (reversing if
    it faces away): an unheard follower's first estimate of its leader's (`unheard`)."""
    x, y, th = obs_of(view).pose if view.obs is not None else (0.0, 0.0, 0.0)
    gx, gy = goal_center(view)
    ahead = math.cos(th) * (gx - x) + math.sin(th) * (gy - y)
    return math.copysign(float(p(view, "speed_mps")), ahead)


def unheard_take_s(view: View) -> float:
    """How long the box must stand against an unheard follower's push before it takes the lead
    (`unheard`): the stall's own evidence time, past the longest a leader drives a box that
    stands (``wedge_s_max``, or ``backup_s`` backing up) after it has found it standing — its
    smoothed box speed (`box_speed`) falls under a tenth of its command ln 10 ≈ 2.3 lags after
    the box stops, so three lags (generated pair 300, fault-free but unheard: with one second
    for it, the follower took the lead 0.9 s before the wedged leader resigned)."""
    wedge, backup = float(p(view, "wedge_s_max")), float(p(view, "backup_s"))
    return float(p(view, "stall_s")) + max(wedge, backup) + 3.0 * BOX_LAG_S


def moved_rate(view: View) -> float:
    """Rate of the moved timer, which counts (never back) the time a follower has moved the
    way it pushes (``push_v``) since it last left Lead (reset then): the partner of an unheard
    pair leads then, as two followers' pushes oppose (one backs, one heads for the goal), and
    so an unheard follower takes a box that stands for a resignation only after it has felt the
    partner lead since its own (`unheard`): a stand that began before the partner took the
    lead is no sign that it gave it up (generated pair 19: the two took the lead 2.3 s apart,
    the first turning on the spot against the standing box)."""
    push = view.float_var("push_v")
    if view.obs is None or abs(push) < 0.05:
        return 0.0
    obs = obs_of(view)
    ahead = obs.vel[0] * math.cos(obs.pose[2]) + obs.vel[1] * math.sin(obs.pose[2])
    return evidence(view) if ahead * math.copysign(1.0, push) >= 0.3 * abs(push) else 0.0


def anyone_leading(view: View) -> bool:
    """True if some peer's latest broadcast (however old) says it leads.

    Implicit takeovers rest on this for safety: a follower takes the lead only once it has
    heard the leader say it no longer leads, so a stall that is not a resignation (the box
    caught on something) can never make a second leader. Loss only delays the takeover.
    """
    return any(s.role == LEAD for s in view.peers.values())


def best_placed_for_backup(
    view: View, resigner: int, hx: float, hy: float, among: Collection[int] | None = None
) -> int:
    """The robot furthest back along the resigning leader's heading (all robots agree), of
    `among` if given (a leader naming its heir names one it still hears, not a lost one)."""
    team: list[int] = p(view, "team")
    others = [r for r in team if r != resigner and (among is None or r in among)] or [
        r for r in team if r != resigner
    ]
    return min(others, key=lambda r: (hx * offset(view, r)[0] + hy * offset(view, r)[1], r))
