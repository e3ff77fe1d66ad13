"""The arm's reflex: a robot that holds the box never stretches its arm to the breaking point.

A grasp breaks once the arm's spring is deflected beyond ``deflection_m_max`` (`world.sim`).
Pulling alone cannot do it (a robot at full traction T deflects its arm by T / stiffness, well
short of the limit): what breaks grasps is motion the box cannot follow — a unicycle leader
turning towards the next waypoint swings the latch point on its body about its centre, a
follower driving to where a stale estimate says the leader is, a robot holding still while
the others pull. So every carrying flow passes its command through `relieve`: below
``ARM_SOFT`` of the limit (`flows`) the command is the role's own; from there to ``ARM_HARD`` it is
blended into one that moves the latch point towards the anchor, and beyond ``ARM_HARD`` that
command alone drives. The paper's followers relax their arms in eqs. 7-11 (f, g of x_a);
this extends the same compliance to every robot that holds the box, the leader included.

The latch point is at the robot's reach (``reach_m``) along `flows.latch_dir`.
A unicycle moves its latch point (lx, ly) at (v - omega ly, omega lx) in its body frame, so the
command is solved for that velocity; a holonomic robot translates and keeps its heading.
"""

from __future__ import annotations

import math

from agent.automaton.model import Actuation, View
from agent.controllers import Point, limit_norm, limit_turn, to_world
from agent.tasks.manipulation import flows as f

RELIEVE_GAIN = 3.0  # 1/s: latch speed per metre of deflection
LATERAL_MIN = 0.3  # of the reach: a latch this close to the axis cannot be turned sideways


def relieve(view: View, act: Actuation) -> Actuation:
    """The role's command, blended into one that relaxes the arm as it nears its limit."""
    blend = f.reflex_blend(view)
    if blend <= 0.0:
        return act
    relief = _relief(view)
    u = (
        (1.0 - blend) * act.u[0] + blend * relief[0],
        (1.0 - blend) * act.u[1] + blend * relief[1],
        (1.0 - blend) * act.u[2] + blend * relief[2],
    )
    return Actuation(u, act.grasp)


def lead_flow(view: View) -> Actuation:
    """Lead, within the arm's reach, its own and its followers' (`flows.team_throttle`: a
    leader slows, then stops, as a follower's arm nears its limit; held back for
    ``wedge_s_max`` it counts as wedged and backs the formation up, as it would at an
    obstacle). A backup is not slowed: it is what frees the follower."""
    act = f.lead_flow(view)
    if view.vars["reason"] != "backup":
        keep = f.team_throttle(view)
        if keep < 1.0:
            act = Actuation((keep * act.u[0], keep * act.u[1], keep * act.u[2]), act.grasp)
    return relieve(view, act)


def follow_flow(view: View) -> Actuation:
    """Follow (and Accept), within the arm's reach."""
    return relieve(view, f.follow_flow(view))


def wait_flow(view: View) -> Actuation:
    """Wait, within the arm's reach."""
    return relieve(view, f.wait_flow(view))


def hold_flow(view: View) -> Actuation:
    """Hold still, but give way to the box rather than let the grasp break."""
    return relieve(view, f.hold_flow(view))


def _relief(view: View) -> tuple[float, float, float]:
    """A command that moves the latch point with the anchor, and towards it at RELIEVE_GAIN x
    deflection (so the deflection decays even while the box moves away)."""
    obs = f.obs_of(view)
    ax, ay = _anchor_velocity(view)
    tx, ty = ax + RELIEVE_GAIN * obs.arm[0], ay + RELIEVE_GAIN * obs.arm[1]  # body frame
    speed = 1.5 * float(f.p(view, "speed_mps"))
    if f.holonomic(view):
        ux, uy = limit_norm(*to_world(obs.pose, tx, ty), speed)
        return ux, uy, 0.0
    lx, ly = _latch(view)
    omega = ty / lx if abs(lx) > LATERAL_MIN * math.hypot(lx, ly) else 0.0
    v = max(-speed, min(speed, tx + omega * ly))
    radius = float(f.p(view, "turn_radius_m")[view.robot])
    return v, 0.0, limit_turn(v, omega, radius)


def _latch(view: View) -> Point:
    """The latch point in the body frame: towards the box centre, at the robot's reach."""
    fx, fy = f.latch_dir(view)
    reach = float(view.params["reach_m"][view.robot])
    return reach * fx, reach * fy


def _anchor_velocity(view: View) -> Point:
    """The anchor's velocity, in the body frame: the latch point's own plus the arm's rate.

    The arm's rate (``obs.arm[2:]``) is the deflection's derivative in the turning body frame;
    the latch point at l moves at v + omega x l, and the frame's turn adds omega x d.
    """
    obs = f.obs_of(view)
    th = obs.pose[2]
    c, s = math.cos(th), math.sin(th)
    vx, vy = c * obs.vel[0] + s * obs.vel[1], -s * obs.vel[0] + c * obs.vel[1]
    omega = obs.vel[2]
    lx, ly = _latch(view)
    dx, dy, rx, ry = obs.arm
    return vx - omega * ly + rx - omega * dy, vy + omega * lx + ry + omega * dx
