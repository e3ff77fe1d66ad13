"""WorldSim: the robots' bodies and their environment, as a sans-IO object.

Theory of operation
-------------------
``WorldSim(scenario, seed)`` resolves the scenario for the seed (random placements) and builds
the physics (`world.physics`). It owns sim time: ``t_s = steps x dt_s``. Nothing here reads a
clock, sleeps or does I/O; randomness (odometry drift) comes from a generator seeded from
`seed`.

Each ``step(commands)`` follows a fixed order (as ARGoS does): act, physics, sense, monitor.

1. *Act.* Each command replaces that robot's held command (zero-order hold; robots without a
   command keep theirs; commands for unknown robots are counted in ``commands_rejected``). Its
   velocity is clipped to the robot's limits (`world.drive`) and the set point ramps towards
   it under the acceleration limits, one ramp step per world step. Its ``grasp`` field is acted
   on when it differs from what the robot holds: ``NO_OBJECT`` releases; an object id latches
   the arm if the object's anchor (the scenario anchor nearest the robot, else the point of
   the object's boundary nearest the robot's centre) lies within ``arm.rest_length_m`` of the
   robot's rim. Otherwise nothing happens and ``grasping`` in the next observation says so;
   an agent simply asks again in a later command. A new grasp has zero deflection.
2. *Physics.* ``substeps`` pymunk steps of ``dt_s / substeps``. Then every arm is checked; one
   deflected beyond ``deflection_m_max`` breaks: the grasp is removed and the robot receives a
   ``grasp_broken:<object>`` event. A broken grasp stays broken: commands asking for the same
   object are ignored until the robot asks for something else (another object or release).
3. *Sense.* On every ``sense_every_steps``-th step, every robot gets an `Observation` (see
   `world.sensing` for ranges; at most ``SEEN_MAX`` of each kind, nearest first) stamped with
   the new sim time; on other steps ``step`` returns an empty dict. Events (``grasped:<id>``,
   ``released:<id>``, ``grasp_broken:<id>``) wait for the robot's next observation, and all of
   them are kept in ``event_log``. ``observe()`` senses at any time, e.g. at t = 0.
4. *Monitor.* End conditions are hooks, as ARGoS loop functions are: ``add_monitor(fn)`` with
   ``fn(view) -> reason | None`` is called on sensing steps; the first reason returned ends the
   run (``end_reason``). The world imports no task. ``duration_s_max`` ends it with "timeout".
   Stepping an ended world is allowed; runners stop when ``done`` is true.

Tasks may also ``retire_object(id)`` (e.g. once delivered): it stops colliding, being sensed
and being graspable, and its holders are released.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from types import MappingProxyType
from typing import Protocol

import numpy as np

from scenarios.resolve import resolve_scenario
from scenarios.schema import RobotType, Scenario
from wire.body import (
    EVENT_GRASP_BROKEN,
    EVENT_GRASPED,
    EVENT_RELEASED,
    NO_OBJECT,
    SEEN_MAX,
    Command,
    Observation,
    body_event,
)
from world.drive import STOP, DriveLimits, SetPoint, limit_command, ramp_by
from world.observe import Frame, ObjectInfo, Odometry, SeenObjects, observations
from world.physics import Physics, Space
from world.sensing import Sensor, in_rect
from world.snapshot import Snapshot, WorldEvent
from world.snapshot_build import SnapshotBuilder

NO_COMMANDS: Mapping[int, Command] = MappingProxyType({})
ArmTuple = tuple[float, float, float, float]
NO_ARM: ArmTuple = (0.0, 0.0, 0.0, 0.0)
ODOMETRY_STREAM = 0x4F44  # child-seed tag of the odometry noise generator
TIMEOUT = "timeout"
TWO_PI = 2 * np.pi


class WorldError(RuntimeError):
    """The simulation cannot go on (e.g. the physics diverged)."""


class WorldView(Protocol):
    """What a monitor may look at."""

    @property
    def t_s(self) -> float: ...

    @property
    def step_count(self) -> int: ...

    def snapshot(self) -> Snapshot: ...

    def objects_in_goal(self) -> tuple[int, ...]: ...

    @property
    def event_log(self) -> tuple[WorldEvent, ...]: ...

    def grasps(self) -> dict[int, int]: ...


Monitor = Callable[[WorldView], str | None]


class WorldSim:
    """The world of one scenario and seed; see the module docstring."""

    def __init__(self, scenario: Scenario, seed: int, *, check_observations: bool = False) -> None:
        sc = resolve_scenario(scenario, seed)
        self.scenario, self.seed, self.check_observations = sc, seed, check_observations
        self._physics = Physics(sc)
        self.robot_ids = [r.id for r in sc.robots]
        self.object_ids = [o.id for o in sc.objects]
        self._robot_index = {rid: i for i, rid in enumerate(self.robot_ids)}
        self._object_index = {oid: j for j, oid in enumerate(self.object_ids)}
        self._goal = None if sc.goal is None else (*sc.goal.min_m, *sc.goal.max_m)
        types = [sc.robot_type(r) for r in sc.robots]
        self._limits = [DriveLimits.of(t) for t in types]
        dt_s = sc.dt_s  # each robot's ramp step: the most its set point moves in one step
        self._ramp_by = [
            (lim, lim.accel_mps2_max * dt_s, lim.alpha_radps2_max * dt_s) for lim in self._limits
        ]
        self._dt_s, self._substeps, self._sense_every = dt_s, sc.substeps, sc.sense_every_steps
        self._timeout_s = sc.duration_s_max - 1e-9  # a run ends once t_s reaches it
        range_m = np.array([t.sensing_radius_m for t in types], dtype=float)
        obj_r = np.array([o.radius_m for o in self._physics.objects], dtype=float)
        self._sensor = Sensor(sc, range_m, obj_r)
        obj_info = [ObjectInfo(o.id, o.k, o.v) for o in sc.objects]
        self._objects_seen = SeenObjects(obj_info, self._goal)
        self._odometry = _odometry(types, seed)
        self._snapshots = SnapshotBuilder(sc, self._physics)
        self._reset_state(len(self.robot_ids))
        self._sensed_xy = np.array([r.pose[:2] for r in sc.robots], dtype=float).reshape(-1, 2)

    def _reset_state(self, n: int) -> None:
        self._target: list[SetPoint] = [STOP] * n
        self._current: list[SetPoint] = [STOP] * n
        self._ramping: dict[int, None] = {}  # robots whose set point is still ramping
        self._dropped = [NO_OBJECT] * n  # object whose grasp broke, until re-armed
        self._retired: set[int] = set()  # dead robots: they take no command
        self._pending: list[list[str]] = [[] for _ in range(n)]
        self._pending_any = False
        self._obs_seq = 0
        self._steps = 0
        self._state_step, self._state_now = -1, np.zeros((0, 6))  # `_state`'s read, its step
        self._events_step: list[WorldEvent] = []
        self._event_log: list[WorldEvent] = []
        self._monitors: list[Monitor] = []
        self.end_reason: str | None = None
        self.commands_rejected = 0

    # -- time and status --------------------------------------------------------------------

    @property
    def t_s(self) -> float:
        """Sim time, seconds."""
        return self._steps * self.scenario.dt_s

    @property
    def step_count(self) -> int:
        """Steps taken so far."""
        return self._steps

    @property
    def done(self) -> bool:
        """True once a monitor or the time limit has ended the run."""
        return self.end_reason is not None

    @property
    def sense_every_steps(self) -> int:
        """Observations are produced on every this-many-th step."""
        return self.scenario.sense_every_steps

    def add_monitor(self, monitor: Monitor) -> None:
        """Call `monitor(view)` on every sensing step; a returned reason ends the run."""
        self._monitors.append(monitor)

    # -- stepping ---------------------------------------------------------------------------

    def step(self, commands: Mapping[int, Command] = NO_COMMANDS) -> dict[int, Observation]:
        """Advance one dt_s; the observations of this step (empty unless a sensing step)."""
        if self._events_step:
            self._events_step = []
        for rid, command in commands.items():
            self._apply(rid, command)
        if self._ramping:
            self._ramp()
        physics = self._physics
        physics.step(self._dt_s, self._substeps)
        self._steps += 1
        if physics.grips:
            for grip in physics.break_overloaded():
                self._dropped[grip.robot] = self.object_ids[grip.obj]
                self._event(grip.robot, EVENT_GRASP_BROKEN, grip.obj)
        if self.end_reason is None and self._steps * self._dt_s >= self._timeout_s:
            self.end_reason = TIMEOUT
        if self._steps % self._sense_every:
            return {}
        result = self.observe()
        self._run_monitors()
        return result

    def step_to_sense(
        self, commands: Mapping[int, Command] = NO_COMMANDS
    ) -> dict[int, Observation]:
        """Apply `commands`, then step until the next sensing step; its observations."""
        result = self.step(commands)
        while not result:
            result = self.step()
        return result

    @property
    def space(self) -> Space:
        """The pymunk space (for benchmarks, which time its step)."""
        return self._physics.space

    def advance_physics_only(self, steps: int) -> None:
        """For benchmarks: advance the physics alone (no acting, sensing, arms or monitors)."""
        for _ in range(steps):
            self._physics.step(self.scenario.dt_s, self.scenario.substeps)
        self._steps += steps

    def _apply(self, rid: int, command: Command) -> None:
        i = self._robot_index.get(rid)
        if i is None:
            self.commands_rejected += 1
            return
        if i in self._retired:  # a command still in flight from a dead robot moves nothing
            return
        target = limit_command(command.u, self._limits[i])
        if target != self._target[i]:
            self._target[i] = target
            self._ramping[i] = None
        self._grasp_request(i, command.grasp)

    def _ramp(self) -> None:
        """One ramp step of every robot whose set point is not yet at its target."""
        set_setpoint, current_of, target_of = (
            self._physics.set_setpoint,
            self._current,
            self._target,
        )
        ramp_of, ramping = self._ramp_by, self._ramping
        for i in list(ramping):
            target = target_of[i]
            lim, dv_max, domega_max = ramp_of[i]
            current = current_of[i] = ramp_by(current_of[i], target, lim, dv_max, domega_max)
            set_setpoint(i, current)
            if current == target:
                del ramping[i]

    def _holding(self, i: int) -> int:
        grip = self._physics.grips.get(i)
        return NO_OBJECT if grip is None else self.object_ids[grip.obj]

    def _grasp_request(self, i: int, obj_id: int) -> None:
        if obj_id != self._dropped[i]:
            self._dropped[i] = NO_OBJECT  # asking for something else re-arms the arm
        held = self._holding(i)
        if obj_id == held:
            return
        if held != NO_OBJECT:
            self._physics.release(i)
            self._event(i, EVENT_RELEASED, self._object_index[held])
        j = self._object_index.get(obj_id)
        if j is None or obj_id == self._dropped[i]:
            return
        if self._physics.try_grasp(i, j):
            self._event(i, EVENT_GRASPED, j)

    def _event(self, i: int, name: str, obj_index: int) -> None:
        obj_id = self.object_ids[obj_index]
        pending = self._pending[i]
        pending.append(body_event(name, obj_id))
        if len(pending) > SEEN_MAX:  # an observation carries at most this many
            del pending[0]
        self._pending_any = True
        event = WorldEvent(self.t_s, self.robot_ids[i], name, obj_id)
        self._events_step.append(event)
        self._event_log.append(event)

    def _run_monitors(self) -> None:
        for monitor in self._monitors:
            if self.end_reason is not None:
                return
            self.end_reason = monitor(self)

    # -- sensing ----------------------------------------------------------------------------

    def _state(self) -> np.ndarray:
        """Every body's state (rows: robots then objects), checked finite, angles wrapped.

        Read once per step and kept until the next: only a step moves the bodies, so what the
        observations, the monitors and a snapshot ask in one step is one read. Nobody writes
        into it."""
        if self._state_step == self._steps:
            return self._state_now
        if self._physics.few_bodies:
            state = self._few_state()
            self._state_step, self._state_now = self._steps, state
            return state
        state = self._physics.read_state()
        if not np.isfinite(state).all():
            raise self._diverged()
        theta = state[:, 2]  # wrapped to [-pi, pi): (theta + pi) % 2 pi - pi, in place
        np.subtract(
            np.remainder(np.add(theta, np.pi, out=theta), TWO_PI, out=theta), np.pi, out=theta
        )
        self._state_step, self._state_now = self._steps, state
        return state

    def _few_state(self) -> np.ndarray:
        """`_state` of a few bodies, checked and wrapped in plain floats: Python's float % is
        numpy's remainder (fmod, then the divisor's sign), so the same bits, in fewer calls."""
        rows = self._physics.read_rows()
        for row in rows:
            if not all(map(math.isfinite, row)):
                raise self._diverged()
            row[2] = (row[2] + math.pi) % TWO_PI - math.pi
        return np.array(rows, dtype=float).reshape(-1, 6)

    def _diverged(self) -> WorldError:
        return WorldError(f"physics diverged at t={self.t_s:.3f} s (seed {self.seed})")

    def _in_goal(self, obj_xy: list[list[float]]) -> list[bool]:
        return [in_rect((x, y), self._goal) for x, y in obj_xy]

    def observe(self) -> dict[int, Observation]:
        """Sense now: every robot's observation at the current sim time."""
        n = len(self.robot_ids)
        state = self._state()
        xy, obj_xy = state[:n, :2], state[n:, :2]
        self._sensed_xy = xy
        scan, goal_seen = self._sensor.sense(state[:, :2])
        true_poses = list(map(tuple, state[:n, :3].tolist()))
        reported = self._odometry.reported(state[:n, :3])
        arms, grasping, events = self._body_lists(n)
        self._obs_seq += 1
        frame = Frame(
            t_s=self.t_s,
            robot_ids=self.robot_ids,
            poses=None if reported is None else reported.tolist(),
            true_poses=true_poses,
            vels=list(map(tuple, state[:n, 3:].tolist())),
            arms=arms,
            grasping=grasping,
            events=events,
            seq=self._obs_seq,
            scan=scan,
            goal_seen=goal_seen,
            goal=self._goal,
            objects=self._objects_seen,
            obj_xy=obj_xy.tolist(),
        )
        result = observations(frame)
        if self.check_observations:
            for obs in result.values():
                obs.__post_init__()
        return result

    def robot_xy(self) -> np.ndarray:
        """The robots' true positions (rows in the order of robot_ids) at the latest sensing."""
        return self._sensed_xy

    def _body_lists(self, n: int) -> tuple[list[ArmTuple], list[int], list[tuple[str, ...]]]:
        """Arm states, grasped objects and pending events per robot (events are consumed)."""
        arms, grasping = [NO_ARM] * n, [NO_OBJECT] * n
        for i, grip in self._physics.grips.items():
            arms[i] = self._physics.arm_state(i)
            grasping[i] = self.object_ids[grip.obj]
        events: list[tuple[str, ...]] = [()] * n
        if self._pending_any:
            events = [tuple(p) for p in self._pending]
            self._pending = [[] for _ in range(n)]
            self._pending_any = False
        return arms, grasping, events

    # -- views for monitors, recorders and tasks --------------------------------------------

    def snapshot(self) -> Snapshot:
        """Every body, arm, obstacle and the goal, now."""
        state = self._state()
        in_goal = self._in_goal(state[len(self.robot_ids) :, :2].tolist())
        events = tuple(self._events_step)
        return self._snapshots.build(self.t_s, self._steps, state, self._current, in_goal, events)

    def objects_in_goal(self) -> tuple[int, ...]:
        """Ids of the objects (not retired) whose centre lies inside the goal."""
        state = self._state()
        inside = self._in_goal(state[len(self.robot_ids) :, :2].tolist())
        objs = self._physics.objects
        return tuple(o.id for o, ok in zip(objs, inside, strict=True) if ok and not o.retired)

    @property
    def event_log(self) -> tuple[WorldEvent, ...]:
        """Every body event since the start (grasped, released, grasp_broken), in order."""
        return tuple(self._event_log)

    def grasps(self) -> dict[int, int]:
        """Robot id to the id of the object it holds, for every grasp in force."""
        return {self.robot_ids[i]: self.object_ids[g.obj] for i, g in self._physics.grips.items()}

    def retire_robot(self, robot_id: int) -> None:
        """Take a dead robot's body out of play: it lets go of what it holds, stops, and no longer
        collides (a body left in front of an object would pin it for good); it stays where it
        stopped, still on the others' sensors. Commands for it are ignored from then on: one
        still in flight, or the world's own stop command, would grasp the object again."""
        i = self._robot_index[robot_id]
        held = self._physics.grips.get(i)
        self._physics.retire_robot(i)
        self._retired.add(i)  # its motors ramp down to a stop, as on a zero command
        if self._target[i] != STOP:
            self._target[i] = STOP
            self._ramping[i] = None
        if held is not None:
            self._event(i, EVENT_RELEASED, held.obj)

    def retire_object(self, obj_id: int) -> None:
        """Take an object out of play (e.g. once delivered): it no longer collides, is sensed
        or can be grasped; robots holding it are released."""
        j = self._object_index[obj_id]
        self._sensor.retire(j)
        for i in self._physics.retire_object(j):
            self._event(i, EVENT_RELEASED, j)


def _odometry(types: list[RobotType], seed: int) -> Odometry:
    rng = np.random.default_rng(np.random.SeedSequence([seed, ODOMETRY_STREAM]))
    sd_xy = np.array([t.odometry_noise.position_sd_m_per_m for t in types], dtype=float)
    sd_theta = np.array([t.odometry_noise.heading_sd_rad_per_m for t in types], dtype=float)
    return Odometry(sd_xy, sd_theta, rng)


def monitor_all_objects_in_goal(view: WorldView) -> str | None:
    """A monitor that ends the run once every object not retired is in the goal."""
    snap = view.snapshot()
    live = [o for o in snap.objects if not o.retired]
    return "all_objects_in_goal" if live and all(o.in_goal for o in live) else None


def monitor_object_in_goal(obj_id: int) -> Monitor:
    """A monitor that ends the run once object `obj_id` is in the goal."""

    def check(view: WorldView) -> str | None:
        return "goal_reached" if obj_id in view.objects_in_goal() else None

    return check
