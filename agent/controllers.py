"""Controllers of the paper's roles (eqs. 6–11) and a small path planner, as pure functions.

Poses are (x_m, y_m, theta_rad); commands are (vx_mps, vy_mps, omega_radps) for a holonomic
robot and (v_mps, 0, omega_radps) for a unicycle (paper eq. 6). Arm states are
(dx_m, dy_m, ddx_mps, ddy_mps): the compliant arm's deflection in the robot's frame (x ahead,
y to the left) and its rate.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

Pose = tuple[float, float, float]
Point = tuple[float, float]
Cmd = tuple[float, float, float]


def wrap(angle_rad: float) -> float:
    """The angle in (-pi, pi]."""
    return math.atan2(math.sin(angle_rad), math.cos(angle_rad))


def clamp(x: float, limit: float) -> float:
    """x limited to [-limit, limit]."""
    return max(-limit, min(limit, x))


def limit_norm(vx: float, vy: float, limit: float) -> Point:
    """(vx, vy) scaled down to at most `limit` in norm."""
    norm = math.hypot(vx, vy)
    if norm <= limit or norm == 0.0:
        return vx, vy
    return vx * limit / norm, vy * limit / norm


def to_world(pose: Pose, dx: float, dy: float) -> Point:
    """A vector in the robot's frame, expressed in the world frame."""
    c, s = math.cos(pose[2]), math.sin(pose[2])
    return c * dx - s * dy, s * dx + c * dy


def holonomic_to(pose: Pose, target: Point, gain: float, speed_max: float) -> Cmd:
    """Proportional approach of a holonomic robot to a point (paper §5.1, Dock)."""
    vx, vy = limit_norm(gain * (target[0] - pose[0]), gain * (target[1] - pose[1]), speed_max)
    return vx, vy, 0.0


def unicycle_to(
    pose: Pose, target: Point, gain: float, speed_max: float, turn_radius_min_m: float = 0.0
) -> Cmd:
    """Proportional approach of a unicycle to a point: turn toward it, slow while misaligned.

    A unicycle with a minimum turning radius cannot turn on the spot, so it keeps at least half
    its speed while it turns (a target behind it is reached by a loop, not a pivot).
    """
    dx, dy = target[0] - pose[0], target[1] - pose[1]
    err = wrap(math.atan2(dy, dx) - pose[2])
    v = min(speed_max, gain * math.hypot(dx, dy))
    v *= max(0.5, math.cos(err)) if turn_radius_min_m > 0.0 else max(0.0, math.cos(err))
    omega = 2.0 * gain * err
    return v, 0.0, limit_turn(v, omega, turn_radius_min_m)


def limit_turn(v: float, omega: float, turn_radius_min_m: float) -> float:
    """omega limited so the turning radius |v/omega| stays above the minimum (0: no limit)."""
    if turn_radius_min_m <= 0.0:
        return omega
    return clamp(omega, abs(v) / turn_radius_min_m)


def follow_unicycle(
    pose: Pose,
    leader_theta: float,
    leader_v: float,
    distance_m: float,
    arm: tuple[float, float, float, float],
    k_f: float,
    k_g: float,
) -> Cmd:
    """Eqs. 7–8: the rear wheel of a bicycle whose front wheel is the leader, plus arm terms.

    u1 = v_l cos(theta_l - theta) + f(x_a), u2 = (v_l / D) sin(theta_l - theta) + g(x_a), with
    f, g proportional to the arm's deflection ahead and to the left, so the follower moves to
    relax its arm and odometry errors do not accumulate.

    One departure: the heading term turns the follower towards the leader's heading whichever
    way the leader drives (|v_l| for v_l). Read as written, eq. 8 is the kinematics of a
    passive rear wheel, which in reverse turns away from the leader's heading: a leader that
    backs the formation up after a resignation jackknifed the followers ahead of it, the
    formation jammed when it drove on, and the leader resigned at the same place again and
    again (chaos ``--replay 27:285``, four unicycles, timed out without any fault; 27:768).
    """
    err = wrap(leader_theta - pose[2])
    u1 = leader_v * math.cos(err) + k_f * arm[0]
    u2 = (abs(leader_v) / max(distance_m, 1e-6)) * math.sin(err) + k_g * arm[1]
    return u1, 0.0, u2


def follow_holonomic(
    pose: Pose,
    leader_pose: Pose,
    leader_vel: Cmd,
    place: Pose,
    gains: tuple[float, float, float],
    arm_world: Point,
    k_arm: float,
    leader_arm_world: Point = (0.0, 0.0),
    k_leader_arm: float = 0.0,
) -> Cmd:
    """Eqs. 9–11: proportional control of this robot's pose in the leader's frame.

    ``place`` is the robot's place relative to the leader, in the leader's frame (dx, dy, and
    the heading difference): eqs. 9–10's (D cos theta_l, D sin theta_l) for any offset, eq.
    11's theta_l - theta for a robot docked at another heading than the leader's. The arm
    terms f, g are the paper's: they move the robot so as to relax the leader's estimated arm
    (``leader_arm_world``, the leader's deflection in the world frame: the box moves against
    it); h is 0. Two terms the paper's two-robot law does not have, as a team of any size
    needs them: the leader's velocity is fed forward (the rigid formation's velocity at this
    robot's place, so the robot keeps its place at speed without a steady lag), and the
    robot's own arm term moves it to relax its own arm (as eqs. 7–8 do), which keeps a grasp
    from breaking when the leader's estimate is off.
    """
    k1, k2, k3 = gains
    lx, ly, lth = leader_pose
    c, s = math.cos(lth), math.sin(lth)
    rx, ry = c * place[0] - s * place[1], s * place[0] + c * place[1]
    vx, vy, wl = leader_vel
    fx = k_arm * arm_world[0] - k_leader_arm * leader_arm_world[0]
    fy = k_arm * arm_world[1] - k_leader_arm * leader_arm_world[1]
    ux = vx - wl * ry + k1 * (lx + rx - pose[0]) + fx
    uy = vy + wl * rx + k2 * (ly + ry - pose[1]) + fy
    w = wl + k3 * wrap(lth + place[2] - pose[2])
    return ux, uy, w


def blocking(start: Point, end: Point, points: Sequence[Point], clearance_m: float) -> int:
    """Index of the obstacle point nearest `start` that lies within clearance of the segment."""
    best, best_t = -1, math.inf
    sx, sy = start
    ex, ey = end[0] - sx, end[1] - sy
    length2 = ex * ex + ey * ey
    if length2 == 0.0:
        return -1
    for i, (px, py) in enumerate(points):
        t = ((px - sx) * ex + (py - sy) * ey) / length2
        if not 0.0 < t < 1.0:
            continue
        cx, cy = sx + t * ex, sy + t * ey
        if math.hypot(px - cx, py - cy) < clearance_m and t < best_t:
            best, best_t = i, t
    return best


Bounds = tuple[float, float, float, float]  # x_min, y_min, x_max, y_max
UNBOUNDED: Bounds = (-math.inf, -math.inf, math.inf, math.inf)


def plan(
    start: Point,
    goal: Point,
    points: Sequence[Point],
    clearance_m: float,
    depth: int = 4,
    bounds: Bounds = UNBOUNDED,
    side: float = 0.0,
) -> list[Point]:
    """Waypoints from start to goal that keep clearance from the obstacle points.

    A blocked segment is split at a detour point beside the first blocking obstacle point, on
    the side away from it, and both halves are planned again (to a bounded depth). Detour
    points are kept within `bounds` (the arena less the clearance, as far as its walls are
    known), so that a detour beside an obstacle near a wall does not lead into the wall.
    `side` (+1 left of the way to the goal, -1 right, 0 chosen as above) fixes the side of
    the first detour: a leader keeps the side it chose for an obstacle (`flows.detour_side`).
    A start already within clearance of the point heads out first (`_escape`).
    """
    hit = blocking(start, goal, points, clearance_m)
    if hit < 0 or depth == 0:
        return [goal]
    px, py = points[hit]
    ex, ey = goal[0] - start[0], goal[1] - start[1]
    norm = math.hypot(ex, ey)
    nx, ny = -ey / norm, ex / norm
    t = ((px - start[0]) * ex + (py - start[1]) * ey) / (norm * norm)
    cx, cy = start[0] + t * ex, start[1] + t * ey
    lateral = (cx - px) * nx + (cy - py) * ny
    if side != 0.0:
        detour = _detour((px, py), (side * nx, side * ny), clearance_m, bounds)
    else:
        detour = _detour_either((px, py), (nx, ny), lateral, clearance_m, bounds)
    if math.hypot(start[0] - px, start[1] - py) < clearance_m:
        head = [_escape(start, (px, py), detour, clearance_m, bounds), detour]
    else:
        head = plan(start, detour, points, clearance_m, depth - 1, bounds)
        if ((head[0][0] - start[0]) * ex + (head[0][1] - start[1]) * ey) <= 0.0:
            head = [detour]  # a way round that starts backwards: head for the detour itself
    return head + plan(detour, goal, points, clearance_m, depth - 1, bounds)


ESCAPE_TURN = 0.6  # rad: how far round the obstacle point an escape waypoint leads


def _escape(start: Point, at: Point, detour: Point, clearance_m: float, bounds: Bounds) -> Point:
    """A start already within clearance of obstacle point `at` heads out to the clearance
    circle, part of the way round towards the detour: the way to the detour itself would
    cut inside the circle, where the formation touches the obstacle."""
    here = math.atan2(start[1] - at[1], start[0] - at[0])
    there = math.atan2(detour[1] - at[1], detour[0] - at[0])
    turn = max(-ESCAPE_TURN, min(ESCAPE_TURN, math.remainder(there - here, 2.0 * math.pi)))
    r = 1.05 * clearance_m
    return _within((at[0] + r * math.cos(here + turn), at[1] + r * math.sin(here + turn)), bounds)


def _detour_either(
    at: Point, normal: Point, lateral: float, clearance_m: float, bounds: Bounds
) -> Point:
    """The detour beside `at` on the side away from it (`lateral`: how far the way passes on
    the left of it), or on the other side if a wall leaves no room there."""
    # Nearly head-on, either side would do: take the right one, so the choice does not flip
    # from one replanning to the next.
    side = 1.0 if lateral > 0.2 * clearance_m else -1.0
    nx, ny = normal
    detour = _detour(at, (side * nx, side * ny), clearance_m, bounds)
    if math.hypot(detour[0] - at[0], detour[1] - at[1]) < clearance_m:  # a wall leaves no room
        other = _detour(at, (-side * nx, -side * ny), clearance_m, bounds)
        if math.hypot(other[0] - at[0], other[1] - at[1]) >= clearance_m:
            detour = other
    return detour


def path_length(start: Point, path: Sequence[Point]) -> float:
    """The length of the polyline from start through the waypoints."""
    total, (x, y) = 0.0, start
    for wx, wy in path:
        total += math.hypot(wx - x, wy - y)
        x, y = wx, wy
    return total


def _detour(at: Point, normal: Point, clearance_m: float, bounds: Bounds) -> Point:
    """The detour point beside obstacle point `at`, along `normal`, within bounds."""
    return _within(
        (at[0] + normal[0] * 1.5 * clearance_m, at[1] + normal[1] * 1.5 * clearance_m), bounds
    )


def _within(point: Point, bounds: Bounds) -> Point:
    """The point moved into bounds (to the middle of an axis whose bounds cross)."""
    x0, y0, x1, y1 = bounds
    x = (x0 + x1) / 2.0 if x0 > x1 else min(max(point[0], x0), x1)
    y = (y0 + y1) / 2.0 if y0 > y1 else min(max(point[1], y0), y1)
    return x, y
