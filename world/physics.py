"""The world's rigid-body physics: the only module that imports pymunk.

Theory of operation
-------------------
The world is a top-down pymunk space without gravity, in SI units (metres, kilograms,
seconds, newtons). Walls and obstacles are shapes on the static body. Everything that touches
the ground does so through joints whose ``max_force`` is a friction or traction force and whose
``max_bias`` is 0, so they correct velocities only, never positions (pymunk's top-down vehicle
and tank examples):

* **Robots** are discs. Each has a kinematic *control body* joined to it by a PivotJoint
  (``max_force`` = traction, N) and a GearJoint (``max_force`` = traction x radius, N m). The
  drive model sets the control body's velocity; the joints drag the robot towards it with at
  most the traction force, so a robot pushing a wall stalls, and a robot standing still
  resists being shoved with the same force. A holonomic robot's set point is a world-frame
  velocity. A unicycle's set point is (v, omega): before every substep its control velocity is
  re-aimed along the heading the robot will have at the end of that substep, so it has no
  sideways slip unless a sideways force beats its traction (a skid).
* **Objects** are boxes or discs tied to the static body by a PivotJoint and a GearJoint: ground
  friction. The friction force of an object that needs k robots is (k - 1/2) x T, with T the
  reference traction: k - 1 robots pulling in the same direction add up to (k - 1) T, which is
  1/2 T short of breaking it free, while k robots exceed it by 1/2 T. The torque limit is that
  force times the object's bounding radius, the largest lever arm a robot can pull on, so k - 1
  robots cannot twist it loose either. The margin of T/2 absorbs the transient of a pull that
  starts with a jerk (an arm damped near critically keeps that overshoot small).
* **Arms** are DampedSprings of rest length 0 from a latch point fixed on the robot to an anchor
  fixed on the object: an isotropic 2D spring, so the deflection (anchor minus latch point) is
  force / stiffness in any direction. A grasp latches where the anchor is, so it starts with
  zero deflection; it is checked once per step and removed when the deflection exceeds the
  arm's maximum (the object is dropped).

The space is stepped single-threaded with a fixed iteration count and a fixed order of adding
bodies, so a run is deterministic. Idle free objects may sleep (pymunk wakes them on contact or
when a spring is attached); robots never sleep, being jointed to kinematic bodies. Body state is
read for all bodies at once with `pymunk.batch`, by name: where each field sits in a batch
record is probed once on a body of known state (`batch_columns`), because releases pack the
fields in different orders (7.3 position before angle, 7.4 angle before position).

The few bodies touched every step (the arms' ends checked for overload, the control bodies of
ramping robots, the unicycles re-aimed every substep) are read and set through chipmunk's own
functions (`pymunk._chipmunk.lib`, which pymunk's properties call) on each body's C pointer:
pymunk's ``position`` builds a Vec2d per read, and its setters check their argument, which
costs more than the call itself. A control body's velocity or angular velocity is set only
when the set point's value is a new one: setting a kinematic body to the value it has changes
nothing in chipmunk (it wakes dynamic bodies only).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import pymunk
import pymunk.batch
from pymunk._chipmunk import ffi as _ffi
from pymunk._chipmunk import lib as _chipmunk

from scenarios.geometry import bounding_radius, box_vertices, counter_clockwise
from scenarios.schema import (
    Arm,
    BoxObject,
    BoxObstacle,
    CarriedObject,
    DiscObstacle,
    Obstacle,
    Robot,
    Scenario,
)
from world.drive import DriveLimits, SetPoint

COLLISION_SLOP_M = 0.001
IDLE_SPEED_MPS = 0.002
VECTOR_GRIPS_MIN = 6  # from this many grips on, check deflections with numpy
FEW_BODIES_MAX = 12  # robots and objects up to which their state is read body by body
_FIELDS = (
    pymunk.batch.BodyFields.BODY_ID
    | pymunk.batch.BodyFields.POSITION
    | pymunk.batch.BodyFields.ANGLE
    | pymunk.batch.BodyFields.VELOCITY
    | pymunk.batch.BodyFields.ANGULAR_VELOCITY
)

Vec = tuple[float, float]
Space = pymunk.Space  # for the world's benchmark hook (`WorldSim.space`)
_PROBE = (11.0, 12.0, 13.0, 14.0, 15.0, 16.0)  # x, y, theta, vx, vy, omega: all distinct


def batch_columns() -> tuple[int, ...]:
    """Where x, y, theta, vx, vy and omega sit in a `pymunk.batch` record of ``_FIELDS``:
    read off one body whose state is known, so no release's packing order is assumed."""
    space, body = pymunk.Space(), pymunk.Body(1.0, 1.0)
    body.position, body.angle = _PROBE[:2], _PROBE[2]
    body.velocity, body.angular_velocity = _PROBE[3:5], _PROBE[5]
    space.add(body)
    buffer = pymunk.batch.Buffer()
    pymunk.batch.get_space_bodies(space, _FIELDS, buffer)
    record = list(np.frombuffer(buffer.float_buf(), dtype=np.float64))
    if sorted(record) != sorted(_PROBE):
        raise RuntimeError(f"pymunk.batch: unexpected body record {record}")
    return tuple(record.index(v) for v in _PROBE)


_COLUMNS = batch_columns()
_get_position = _chipmunk.cpBodyGetPosition
_get_velocity = _chipmunk.cpBodyGetVelocity
_get_angle = _chipmunk.cpBodyGetAngle
_get_angular_velocity = _chipmunk.cpBodyGetAngularVelocity
_local_to_world = _chipmunk.cpBodyLocalToWorld
_velocity_at = _chipmunk.cpBodyGetVelocityAtWorldPoint
_set_velocity = _chipmunk.cpBodySetVelocity
_set_angular_velocity = _chipmunk.cpBodySetAngularVelocity
CVec = Any  # a chipmunk cpVect (cffi): fields x and y


def _vector(xy: Vec) -> CVec:
    """A chipmunk vector of (x, y), for the calls above."""
    return _ffi.new("cpVect *", xy)[0]


@dataclass(slots=True)
class RobotBody:
    """A robot's body, its control body and its drive."""

    id: int
    body: pymunk.Body
    control: pymunk.Body
    radius_m: float
    limits: DriveLimits
    arm: Arm
    body_c: object = None  # the bodies' chipmunk pointers (see the module docstring)
    control_c: object = None

    def __post_init__(self) -> None:
        self.body_c, self.control_c = self.body._body, self.control._body


@dataclass(slots=True)
class ObjectBody:
    """An object to carry: its body, shape and what it needs."""

    id: int
    body: pymunk.Body
    shape: pymunk.Shape
    k: int
    v: float
    radius_m: float  # bounding radius
    anchors: tuple[Vec, ...]
    retired: bool = False
    body_c: object = None  # the body's chipmunk pointer

    def __post_init__(self) -> None:
        self.body_c = self.body._body


@dataclass(slots=True)
class Grip:
    """A grasp in force: the arm's spring from a robot's latch point to an object's anchor."""

    robot: int  # index into Physics.robots
    obj: int  # index into Physics.objects
    spring: pymunk.DampedSpring
    latch_local: Vec
    anchor_local: Vec
    deflection_sq_max: float
    robot_c: object = None  # the two bodies' chipmunk pointers
    obj_c: object = None
    latch_c: object = None  # the two local points as chipmunk vectors, made once
    anchor_c: object = None


def _ground_joints(
    ground: pymunk.Body, body: pymunk.Body, force_n: float, torque_nm: float
) -> tuple[pymunk.Constraint, pymunk.Constraint]:
    pivot = pymunk.PivotJoint(ground, body, (0.0, 0.0), (0.0, 0.0))
    gear = pymunk.GearJoint(ground, body, 0.0, 1.0)
    for joint, limit in ((pivot, force_n), (gear, torque_nm)):
        joint.max_bias = 0.0
        joint.max_force = limit
    return pivot, gear


class Physics:
    """The pymunk space of one scenario, with robots, objects, arms and drive set points."""

    def __init__(self, sc: Scenario) -> None:
        self.space = pymunk.Space(threaded=False)
        self.space.iterations = sc.physics.solver_iterations
        self.space.collision_slop = COLLISION_SLOP_M
        self.space.idle_speed_threshold = IDLE_SPEED_MPS
        sleep_s = sc.physics.sleep_time_s
        self.space.sleep_time_threshold = sleep_s if sleep_s > 0 else math.inf
        self._friction = sc.physics.contact_friction
        if sc.physics.traction_n_ref is None:
            raise ValueError("physics.traction_n_ref is unset: resolve the scenario first")
        self._traction_ref_n = sc.physics.traction_n_ref
        self._add_walls(sc)
        for obstacle in sc.obstacles:
            self._add_obstacle(obstacle)
        self.robots = [self._add_robot(sc, r) for r in sc.robots]
        self.objects = [self._add_object(o) for o in sc.objects]
        self.grips: dict[int, Grip] = {}
        self._grip_cache: tuple[list[Grip], np.ndarray, np.ndarray, np.ndarray] | None = None
        self._unicycles: dict[int, tuple[object, object, float, float]] = {}
        n = len(self.robots)
        self._last_set: list[tuple[float | None, ...]] = [(None, None, None)] * n  # set points
        self._buffer = pymunk.batch.Buffer()
        bodies = [r.body for r in self.robots] + [o.body for o in self.objects]
        self._wanted_ids = np.array([b.id for b in bodies], dtype=np.uintp)
        self._bodies_c = [b._body for b in bodies]
        self.few_bodies = len(bodies) <= FEW_BODIES_MAX  # read with `read_rows`
        self._seen_ids = b""  # the body ids of the latest read, in pymunk's order
        self._take = np.zeros(0, dtype=np.intp)  # where each wanted value sits in a read

    # -- building ---------------------------------------------------------------------------

    def _add_static(self, shape: pymunk.Shape) -> None:
        shape.friction = self._friction
        self.space.add(shape)

    def _add_walls(self, sc: Scenario) -> None:
        if not sc.arena.walls:
            return
        w, h, t = sc.arena.width_m, sc.arena.height_m, sc.arena.wall_thickness_m
        r = t / 2  # a segment's radius; its inner face lies on the arena's edge
        ends = (
            ((-t, -r), (w + t, -r)),
            ((w + r, -t), (w + r, h + t)),
            ((w + t, h + r), (-t, h + r)),
            ((-r, h + t), (-r, -t)),
        )
        for a, b in ends:
            self._add_static(pymunk.Segment(self.space.static_body, a, b, r))

    def _add_obstacle(self, obstacle: Obstacle) -> None:
        ground = self.space.static_body
        if isinstance(obstacle, DiscObstacle):
            shape: pymunk.Shape = pymunk.Circle(ground, obstacle.radius_m, obstacle.center_m)
        elif isinstance(obstacle, BoxObstacle):
            corners = box_vertices(obstacle.center_m, obstacle.size_m, obstacle.angle_rad)
            shape = pymunk.Poly(ground, corners)
        else:
            shape = pymunk.Poly(ground, counter_clockwise(obstacle.vertices_m))
        self._add_static(shape)

    def _add_robot(self, sc: Scenario, robot: Robot) -> RobotBody:
        rtype = sc.robot_type(robot)
        radius = rtype.diameter_m / 2
        moment = pymunk.moment_for_circle(rtype.mass_kg, 0.0, radius)
        body = pymunk.Body(rtype.mass_kg, moment)
        control = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
        for b in (body, control):
            b.position = robot.pose[0], robot.pose[1]
            b.angle = robot.pose[2]
        shape = pymunk.Circle(body, radius)
        shape.friction = self._friction
        pivot, gear = _ground_joints(control, body, rtype.traction_n, rtype.traction_n * radius)
        self.space.add(body, shape, control, pivot, gear)
        return RobotBody(robot.id, body, control, radius, DriveLimits.of(rtype), sc.arm_of(robot))

    def _add_object(self, obj: CarriedObject) -> ObjectBody:
        body = pymunk.Body()
        body.position = obj.pose[0], obj.pose[1]
        body.angle = obj.pose[2]
        if isinstance(obj, BoxObject):
            shape: pymunk.Shape = pymunk.Poly.create_box(body, obj.size_m)
        else:
            shape = pymunk.Circle(body, obj.radius_m)
        shape.mass = obj.mass_kg
        shape.friction = self._friction
        radius = bounding_radius(obj)
        friction_n = (obj.k - 0.5) * self._traction_ref_n  # see the module docstring
        pivot, gear = _ground_joints(self.space.static_body, body, friction_n, friction_n * radius)
        self.space.add(body, shape, pivot, gear)
        return ObjectBody(obj.id, body, shape, obj.k, obj.v, radius, obj.anchors_m)

    # -- driving and stepping ---------------------------------------------------------------

    def set_setpoint(self, index: int, sp: SetPoint) -> None:
        """Drive robot `index` towards set point `sp` (see `world.drive`).

        A value that is the very float last set (the ramp hands on its target's own floats) is
        not set again; a value equal but not identical is (0.0 and -0.0 compare equal)."""
        robot = self.robots[index]
        control = robot.control_c
        omega, last = sp[2], self._last_set[index]
        self._last_set[index] = sp
        if omega is not last[2]:
            _set_angular_velocity(control, omega)
        if not robot.limits.unicycle:
            if sp[0] is not last[0] or sp[1] is not last[1]:
                _set_velocity(control, (sp[0], sp[1]))
        elif sp[0] != 0.0:
            self._unicycles[index] = (control, robot.body_c, sp[0], omega)
        else:
            self._unicycles.pop(index, None)
            _set_velocity(control, (0.0, 0.0))

    def step(self, dt_s: float, substeps: int) -> None:
        """Advance the space by dt_s in `substeps` equal substeps."""
        h = dt_s / substeps
        unicycles = list(self._unicycles.values()) if self._unicycles else ()
        for _ in range(substeps):
            for control, body, v, omega in unicycles:
                heading = _get_angle(body) + omega * h  # the robot's heading after the substep
                _set_velocity(control, (v * math.cos(heading), v * math.sin(heading)))
            self.space.step(h)

    # -- state ------------------------------------------------------------------------------

    def read_rows(self) -> list[list[float]]:
        """`read_state`'s rows as lists, read body by body through chipmunk's calls: for a few
        bodies, fewer calls than the batch and its arrays (`FEW_BODIES_MAX`)."""
        rows = []
        for body_c in self._bodies_c:
            p, v = _get_position(body_c), _get_velocity(body_c)
            rows.append([p.x, p.y, _get_angle(body_c), v.x, v.y, _get_angular_velocity(body_c)])
        return rows

    def read_state(self) -> np.ndarray:
        """Rows: robots then objects; columns x_m, y_m, theta_rad, vx_mps, vy_mps, omega_radps."""
        self._buffer.clear()
        pymunk.batch.get_space_bodies(self.space, _FIELDS, self._buffer)
        id_bytes = self._buffer.int_buf()
        values = np.frombuffer(self._buffer.float_buf(), dtype=np.float64)
        if id_bytes != self._seen_ids:  # the order changes when bodies sleep
            self._seen_ids = bytes(id_bytes)
            ids = np.frombuffer(self._seen_ids, dtype=np.uintp)
            order = np.argsort(ids, kind="stable")
            rows = order[np.searchsorted(ids, self._wanted_ids, sorter=order)]
            self._take = (rows[:, None] * 6 + np.array(_COLUMNS)).ravel()  # rows, fields in order
        return values.take(self._take).reshape(-1, 6)

    # -- arms -------------------------------------------------------------------------------

    def _anchor_world(self, robot: RobotBody, obj: ObjectBody) -> pymunk.Vec2d:
        center = robot.body.position
        if obj.anchors:
            points = [obj.body.local_to_world(a) for a in obj.anchors]
            return min(points, key=lambda p: (p - center).length_squared)
        return obj.shape.point_query(center).point

    def try_grasp(self, index: int, obj_index: int) -> bool:
        """Latch robot `index`'s arm onto the object if its anchor is within the arm's reach."""
        robot, obj = self.robots[index], self.objects[obj_index]
        if obj.retired:
            return False
        anchor = self._anchor_world(robot, obj)
        gap_m = (anchor - robot.body.position).length - robot.radius_m
        if gap_m > robot.arm.rest_length_m:
            return False
        latch = robot.body.world_to_local(anchor)
        anchor_local = obj.body.world_to_local(anchor)
        arm = robot.arm
        spring = pymunk.DampedSpring(
            robot.body, obj.body, latch, anchor_local, 0.0, arm.stiffness_npm, arm.damping_nspm
        )
        self.space.add(spring)
        latch_xy, anchor_xy = (latch.x, latch.y), (anchor_local.x, anchor_local.y)
        limit_sq = arm.deflection_m_max**2
        grip = Grip(index, obj_index, spring, latch_xy, anchor_xy, limit_sq)
        grip.robot_c, grip.obj_c = robot.body_c, obj.body_c
        grip.latch_c, grip.anchor_c = _vector(latch_xy), _vector(anchor_xy)
        self.grips[index] = grip
        self._grip_cache = None
        return True

    def release(self, index: int) -> int | None:
        """Open robot `index`'s arm; the object index it held, if any."""
        grip = self.grips.pop(index, None)
        if grip is None:
            return None
        self._grip_cache = None
        self.space.remove(grip.spring)
        return grip.obj

    def _grip_table(self) -> tuple[list[Grip], np.ndarray, np.ndarray, np.ndarray]:
        """Grips in force, the state rows of their bodies (robots then objects), their local
        points (latches then anchors) and their squared deflection limits; cached."""
        if self._grip_cache is None:
            grips = list(self.grips.values())
            n = len(self.robots)
            rows = [g.robot for g in grips] + [n + g.obj for g in grips]
            points = [g.latch_local for g in grips] + [g.anchor_local for g in grips]
            limits = np.array([g.deflection_sq_max for g in grips], dtype=float)
            table = (grips, np.array(rows, dtype=np.intp), np.array(points, dtype=float), limits)
            self._grip_cache = table
        return self._grip_cache

    @staticmethod
    def _arm_ends(grip: Grip) -> tuple[CVec, CVec]:
        """World positions of the grip's latch point and anchor, as chipmunk computes them
        (`Body.local_to_world`)."""
        return _local_to_world(grip.robot_c, grip.latch_c), _local_to_world(
            grip.obj_c, grip.anchor_c
        )

    def _overloaded(self) -> list[Grip]:
        if len(self.grips) < VECTOR_GRIPS_MIN:  # a few: cheaper one by one
            broken = []
            for grip in self.grips.values():  # as _arm_ends, inlined: it runs every step
                latch = _local_to_world(grip.robot_c, grip.latch_c)
                anchor = _local_to_world(grip.obj_c, grip.anchor_c)
                dx, dy = anchor.x - latch.x, anchor.y - latch.y
                if dx**2 + dy**2 > grip.deflection_sq_max:  # as Vec2d.length_squared
                    broken.append(grip)
            return broken
        grips, rows, points, limits = self._grip_table()
        s = self.read_state()[rows]
        c, sn = np.cos(s[:, 2]), np.sin(s[:, 2])
        wx = s[:, 0] + c * points[:, 0] - sn * points[:, 1]
        wy = s[:, 1] + sn * points[:, 0] + c * points[:, 1]
        g = len(grips)
        d2 = (wx[g:] - wx[:g]) ** 2 + (wy[g:] - wy[:g]) ** 2
        return [grips[k] for k in np.flatnonzero(d2 > limits).tolist()]

    def break_overloaded(self) -> list[Grip]:
        """Remove and return every grip deflected beyond its arm's maximum."""
        broken = self._overloaded()
        for grip in broken:
            self.release(grip.robot)
        return broken

    def arm_state(self, index: int) -> tuple[float, float, float, float]:
        """Deflection (dx_m, dy_m) in the robot's frame and its rate; zeros when not grasping.

        Chipmunk's own calls for the points and their velocities, and in plain floats what
        pymunk's Vec2d does with them (``(anchor - latch).rotated(-robot.angle)``): the same
        operations in the same order, so the same bits, without a Vec2d per step of it."""
        grip = self.grips.get(index)
        if grip is None:
            return (0.0, 0.0, 0.0, 0.0)
        latch, anchor = self._arm_ends(grip)
        turn = -_get_angle(grip.robot_c)
        cos, sin = math.cos(turn), math.sin(turn)
        x, y = anchor.x - latch.x, anchor.y - latch.y
        dx, dy = x * cos - y * sin, x * sin + y * cos
        v_anchor = _velocity_at(grip.obj_c, anchor)
        v_latch = _velocity_at(grip.robot_c, latch)
        x, y = v_anchor.x - v_latch.x, v_anchor.y - v_latch.y
        rate_x, rate_y = x * cos - y * sin, x * sin + y * cos
        omega = _get_angular_velocity(grip.robot_c)  # d/dt of R(-theta) d_world adds -omega x d
        return (dx, dy, rate_x + omega * dy, rate_y - omega * dx)

    def arm_points(self, index: int) -> tuple[Vec, Vec]:
        """World positions of robot `index`'s latch point and the anchor it holds."""
        latch, anchor = self._arm_ends(self.grips[index])
        return (latch.x, latch.y), (anchor.x, anchor.y)

    def retire_robot(self, index: int) -> None:
        """Take a robot's body out of the collisions (it died): it lets go of what it holds and
        stays where it is, blocking nothing."""
        if index in self.grips:
            self.release(index)
        for shape in self.robots[index].body.shapes:
            shape.filter = pymunk.ShapeFilter(categories=0, mask=0)

    def retire_object(self, obj_index: int) -> list[int]:
        """Take an object out of play (no collisions, no grasps); robots whose grip it broke."""
        obj = self.objects[obj_index]
        obj.retired = True
        obj.shape.filter = pymunk.ShapeFilter(categories=0, mask=0)
        holders = [i for i, g in self.grips.items() if g.obj == obj_index]
        for index in holders:
            self.release(index)
        return holders
