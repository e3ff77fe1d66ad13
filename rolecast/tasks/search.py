"""The search-and-transport task's composition (paper §6): engines, end conditions, safety.

The binding builds every robot's search engine from the resolved scenario (τ from the command
line overriding the scenario's) and acts as the experiment's "loop functions":

* *delivery*: an object whose centre is in the goal is retired from the world, which releases
  its carriers; the run completes once every object has been delivered;
* *deadlock supervisor* (the paper's "supervisory process that monitors the global state"):
  every ``SAMPLE_S`` it compares every robot's role, object, leader and (for leaders) set of
  committed robots, and every robot's position to within ``DEADLOCK_MOVE_M``, with the last
  sample that differed; unchanged for ``deadlock_s`` (a task parameter) it ends the run as
  "deadlocked", and the summary says which robot waited on which object. The scenario's
  ``duration_s_max`` is the paper's timeout: a run that reaches it counts as deadlocked too,
  which is how the paper detects deadlocks. Either way the summary's ``deadlock_kind`` says,
  from the robots' final roles, whether it was the mechanism's deadlock or a team that could
  not move (`rolecast.tasks.search_deadlock`);
* *the task trace* (`SearchLog`): every change of a robot's (role, object, leader), every
  change of a leader's books (the robots it counts as committed) and every delivery, with
  sim times. A robot that was not stepped for longer than its lease gives up all it held on
  its first step since (`agent.tasks.search.lease`): that change is dated when its lease
  ended (``lapse_t``), since it did nothing in between and no peer could take over before.
  `check_safety` checks the task's safety properties on it.
"""

from __future__ import annotations

import bisect
import math
import weakref
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from agent.engine import RoleEngine
from agent.liveness import heartbeat_deadline_s, lease_s
from agent.spec import EngineSpec
from agent.tasks import search
from agent.tasks.search.claims import handshake_margin_m
from agent.tasks.search.flows import (
    COMMITMENTS,
    CONFIG_FIELDS,
    LEAD,
    OBJECT_ROLES,
    TRANSPORT,
    SearchConfig,
    current_utility,
    local_claims,
    make_config,
)
from rolecast.tasks.base import Binding, RunOptions
from rolecast.tasks.search_deadlock import deadlock_kind
from scenarios.geometry import bounding_radius
from scenarios.schema import Scenario
from wire.body import NO_OBJECT, Observation
from world.sim import TIMEOUT, WorldSim

SAMPLE_S = 1.0
DEADLOCK_MOVE_M = 0.05
DEADLOCK_S = 30.0
RELEASE_GRACE_S = 20.0  # a message survives loss by retransmission; allow it this long
HEARTBEAT_PERIOD_S = 0.25  # agent.process.HEARTBEAT_PERIOD_S: the shell's, the task has no States
DEADLOCKED = "deadlocked"
COMPLETED = "completed"

Role = tuple[str, int, int]  # (mode, object, leader)
Books = tuple[int, tuple[int, ...]]  # (object, robots counted as committed)


@dataclass
class SearchLog:
    """The task trace: commitment changes and deliveries, in sim-time order."""

    need: dict[int, int]  # object id -> robots it needs (k)
    value: dict[int, float]
    roles: list[tuple[float, int, Role]] = field(default_factory=list)
    books: list[tuple[float, int, Books]] = field(default_factory=list)
    deliveries: list[tuple[float, int]] = field(default_factory=list)
    end_s: float = 0.0


@dataclass
class _Run:
    """One run's bookkeeping: the log, the supervisor's reference sample, the end reason."""

    log: SearchLog
    deadlock_s: float
    reason: str | None = None
    role: dict[int, Role] = field(default_factory=dict)
    books: dict[int, Books] = field(default_factory=dict)
    ref_state: tuple[Any, ...] = ()
    ref_xy: list[tuple[float, float]] = field(default_factory=list)
    changed_s: float = 0.0
    next_sample_s: float = 0.0
    delivered: set[int] = field(default_factory=set)
    waiting: dict[str, Any] = field(default_factory=dict)
    logged_s: dict[int, float] = field(default_factory=dict)  # each robot's latest change
    lapses: dict[int, float] = field(default_factory=dict)  # each robot's latest lapse dated


def engine_params(sc: Scenario, opts: RunOptions) -> dict[str, Any]:
    """The parameters every robot's search engine gets: {"cfg": SearchConfig, "deadlock_s"}.

    ValueError names a task parameter the task does not know.
    """
    given: dict[str, Any] = dict(sc.task.params) if sc.task is not None else {}
    given.update(opts.params)
    if opts.tau is not None:
        given["tau"] = opts.tau
    deadlock_s = float(given.pop("deadlock_s", DEADLOCK_S))
    unknown = sorted(set(given) - CONFIG_FIELDS)
    if unknown:
        raise ValueError(f"task.params.{unknown[0]}: unknown parameter of the search task")
    if sc.goal is None or not sc.robots:
        raise ValueError("the search task needs a goal and robots")
    robot = sc.robots[0]
    rtype = sc.robot_type(robot)
    facts = {
        "team": tuple(sorted(r.id for r in sc.robots)),
        "goal": (*sc.goal.min_m, *sc.goal.max_m),
        "arena": (sc.arena.width_m, sc.arena.height_m),
        "obj_radius_m": {o.id: bounding_radius(o) for o in sc.objects},
        "robot_radius_m": rtype.diameter_m / 2,
        "reach_m": sc.arm_of(robot).rest_length_m,
        "sensing_m": rtype.sensing_radius_m,
        "lease_s": _lease_s(opts.state_loss_p),
        "comm_range_m": _comm_range_m(sc),
    }
    config = make_config({"v_max": max([o.v for o in sc.objects], default=1.0), **given, **facts})
    _check_range(config)
    return {"cfg": config, "deadlock_s": deadlock_s}


def _comm_range_m(sc: Scenario) -> float:
    """The team's shortest radio range (inf: unlimited)."""
    finite = [v for r in sc.robots if (v := sc.robot_type(r).comm_range_m) is not None]
    return min(finite, default=math.inf)


def _check_range(c: SearchConfig) -> None:
    """With a limited radio, claims are settled among the robots near an object
    (`agent.tasks.search.claims.local_free`), which needs every robot that can see or lead an
    object to hear every other that can, with a margin for moving during a recruit: ValueError
    unless the radio reaches 2 x (sensing radius + largest object radius) + that margin."""
    if not local_claims(c):
        return
    reach_m = c.sensing_m + max(c.obj_radius_m.values(), default=0.0)
    need_m = 2 * reach_m + handshake_margin_m(c)
    if c.comm_range_m < need_m:
        raise ValueError(
            f"robot_types.*.comm_range_m: the search task needs a radio range of at least "
            f"{need_m:g} m (2 x (sensing radius + object radius) + the recruit's margin), "
            f"got {c.comm_range_m:g} m"
        )


def _lease_s(loss_p: float) -> float:
    """The lease on a robot's claims (`agent.tasks.search.lease`) for the heartbeat deadline
    team mode's failure detector (and bench runs with pauses) use at the heartbeats' loss rate."""
    return lease_s(heartbeat_deadline_s(HEARTBEAT_PERIOD_S, loss_p), HEARTBEAT_PERIOD_S)


class SearchBinding(Binding):
    """Paper §6: a team finds objects and carries each, k robots at a time, to the goal."""

    automaton = search
    mirrored = ("obj", "leader", "committed", "lapse_t")  # what the hooks below read

    def __init__(self) -> None:
        self._runs: weakref.WeakKeyDictionary[WorldSim, _Run] = weakref.WeakKeyDictionary()

    def specs(self, sc: Scenario, opts: RunOptions) -> dict[int, EngineSpec]:
        """Every robot's search engine, as data; no periodic state broadcasts (the task needs
        none)."""
        params = engine_params(sc, opts)
        team = list(params["cfg"].team)
        init = search.initial_mode
        return {r: self.spec(r, team, params, opts.seed, init, None) for r in team}

    def attach(self, world: WorldSim, engines: Mapping[int, RoleEngine]) -> None:
        """End the run when everything is delivered or the supervisor sees a deadlock."""
        objects = world.scenario.objects
        log = SearchLog({o.id: o.k for o in objects}, {o.id: o.v for o in objects})
        params = next(iter(engines.values())).params
        run = _Run(log, float(params["deadlock_s"]))
        self._runs[world] = run
        world.add_monitor(lambda view: run.reason)

    def on_tick(
        self, world: WorldSim, engines: Mapping[int, RoleEngine], obs: Mapping[int, Observation]
    ) -> None:
        """Retire delivered objects, log commitment changes, sample the global state."""
        run = self._runs[world]
        t_s = world.t_s
        _retire_delivered(world, run, obs, t_s)
        _log_changes(run, engines, t_s)
        if t_s >= run.next_sample_s:
            run.next_sample_s = t_s + SAMPLE_S
            _supervise(run, engines, obs, t_s)
        run.log.end_s = t_s

    def summary(self, world: WorldSim, engines: Mapping[int, RoleEngine]) -> dict[str, Any]:
        """Deliveries, deadlock (and who waited on what), safety of the commitments."""
        run = self._runs[world]
        log = run.log
        log.end_s = world.t_s
        reason = world.end_reason
        by = {DEADLOCKED: "supervisor", TIMEOUT: "timeout"}.get(reason or "")
        waiting = run.waiting or (_waits(engines, log.need) if by == "timeout" else {})
        config: SearchConfig = next(iter(engines.values())).params["cfg"]
        final = {r: e.mode for r, e in sorted(engines.items())}
        return {
            "tau": config.tau,
            "deadlocked": by is not None,
            "deadlock_by": by,
            "deadlock_kind": deadlock_kind(final) if by is not None else None,
            "waiting": waiting,
            "objects": len(log.need),
            "objects_delivered": len(log.deliveries),
            "value_delivered": sum(log.value[j] for _, j in log.deliveries),
            "safety_violations": check_safety(log),
        }

    def utility(self, engine: RoleEngine, obs: Observation | None) -> float | None:
        """μ of the role the robot performs now (paper §6.1)."""
        return None if obs is None else current_utility(self.view_of(engine, obs))

    def log_of(self, world: WorldSim) -> SearchLog:
        """The task trace of the run on `world`."""
        return self._runs[world].log


def _retire_delivered(
    world: WorldSim, run: _Run, obs: Mapping[int, Observation], t_s: float
) -> None:
    """Only carried objects move, and their carriers see them: the observations suffice."""
    for o in obs.values():
        for seen in o.objects:
            if seen.delivered and seen.id not in run.delivered:
                run.delivered.add(seen.id)
                run.log.deliveries.append((t_s, seen.id))
                world.retire_object(seen.id)
    if run.reason is None and len(run.delivered) == len(run.log.need):
        run.reason = COMPLETED


def _log_changes(run: _Run, engines: Mapping[int, RoleEngine], t_s: float) -> None:
    log = run.log
    for r, engine in engines.items():
        v = engine.vars
        obj, leader = v["obj"], v["leader"]
        assert isinstance(obj, int) and isinstance(leader, int)
        at_s = _change_time(run, r, v.get("lapse_t"), t_s)
        role = (engine.mode, obj, leader)
        if run.role.get(r) != role:
            run.role[r] = role
            run.logged_s[r] = at_s
            bisect.insort(log.roles, (at_s, r, role), key=_time)
        committed = v["committed"]
        assert isinstance(committed, tuple)
        if committed or r in run.books:
            books = (obj, tuple(int(x) for x in committed))
            if run.books.get(r) != books:
                run.books[r] = books
                run.logged_s[r] = at_s
                bisect.insort(log.books, (at_s, r, books), key=_time)


def _change_time(run: _Run, robot: int, lapse_t: object, t_s: float) -> float:
    """When this tick's changes of a robot took effect: now, or, if the robot's claims lapsed
    since the last tick (`agent.tasks.search.lease`: it was not stepped for longer than its
    lease, and gave up all it held on its first step since), when its lease ended. It did
    nothing in between, and no peer could take over what it held before then."""
    if not isinstance(lapse_t, float) or lapse_t <= run.lapses.get(robot, 0.0):
        return t_s  # no lapse (the variable starts negative), or one dated already
    run.lapses[robot] = lapse_t
    return min(t_s, max(lapse_t, run.logged_s.get(robot, -math.inf)))


def _time(entry: tuple[float, int, Any]) -> float:
    """A task-trace entry's sim time (the log is kept in time order)."""
    return entry[0]


def _supervise(
    run: _Run, engines: Mapping[int, RoleEngine], obs: Mapping[int, Observation], t_s: float
) -> None:
    """Has the global state changed since the reference sample? If not for long: deadlock."""
    state = (tuple(run.role.values()), tuple(run.books.values()))
    xy = [(o.pose[0], o.pose[1]) for o in obs.values()]
    moved = len(xy) != len(run.ref_xy) or any(
        math.hypot(x - rx, y - ry) > DEADLOCK_MOVE_M
        for (x, y), (rx, ry) in zip(xy, run.ref_xy, strict=True)
    )
    if moved or state != run.ref_state:
        run.ref_state, run.ref_xy, run.changed_s = state, xy, t_s
    elif t_s - run.changed_s >= run.deadlock_s and run.reason is None:
        run.reason = DEADLOCKED
        run.waiting = _waits(engines, run.log.need)


def _waits(engines: Mapping[int, RoleEngine], need: Mapping[int, int]) -> dict[str, Any]:
    """Per object held: the robots it needs and the robots on it, with their roles."""
    out: dict[int, dict[str, Any]] = {}
    for r, e in sorted(engines.items()):
        obj = e.vars["obj"]
        if isinstance(obj, int) and obj != NO_OBJECT and e.mode in OBJECT_ROLES:
            entry = out.setdefault(obj, {"k": need.get(obj, 0), "robots": {}})
            entry["robots"][str(r)] = e.mode
    return {str(obj): entry for obj, entry in sorted(out.items())}


# -- safety, from the task trace ------------------------------------------------------------------


def check_safety(log: SearchLog) -> list[str]:
    """Every violation of the task's safety properties (empty when the run was safe).

    * never more robots on an object (AttachLead, Approach, Attach, Transport) than it needs
      once the changes of each sim time are in, and never more slots filled in its leader's
      books;
    * every commitment released when its holder leaves: a robot a leader counts is committed
      to that leader (Approach or Attach with it, or carrying with it), and a robot committed
      to a leader is counted by it, each mismatch lasting at most RELEASE_GRACE_S (messages
      in flight, retransmitted under loss);
    * each object delivered at most once, and nobody on it after its delivery.
    """
    return (_overcommit(log) + _mismatched_books(log) + _deliveries(log))[:20]


def _overcommit(log: SearchLog) -> list[str]:
    """Robots on each object once each sim time's changes are in (the changes logged at one
    time are simultaneous: a robot that died or let go of an object at the tick another took
    it up was not on it with the other), and the slots in each leader's books."""
    problems: list[str] = []
    on: dict[int, int] = {}  # robot -> object it holds
    count: dict[int, int] = {}
    touched: set[int] = set()
    roles = log.roles
    for i, (t_s, r, (mode, obj, _)) in enumerate(roles):
        old = on.pop(r, NO_OBJECT)
        if old != NO_OBJECT:
            count[old] -= 1
        if mode in OBJECT_ROLES and obj != NO_OBJECT:
            on[r] = obj
            count[obj] = count.get(obj, 0) + 1
            touched.add(obj)
        if i + 1 < len(roles) and roles[i + 1][0] == t_s:
            continue  # more changes at this time
        for j in sorted(touched):
            if count[j] > log.need.get(j, 0):
                problems.append(f"t={t_s:.1f} s: {count[j]} robots on object {j}")
        touched.clear()
    for t_s, leader, (obj, team) in log.books:
        if team and len(team) + 1 > log.need.get(obj, 0):
            problems.append(f"t={t_s:.1f} s: leader {leader} counts {len(team)} on object {obj}")
    return problems


def _mismatched_books(log: SearchLog) -> list[str]:
    """Replay roles and books in time order; report mismatches that outlive the grace."""
    changes = sorted(
        [(t, 0, r, role) for t, r, role in log.roles] + [(t, 1, r, b) for t, r, b in log.books],
        key=lambda c: (c[0], c[1], c[2]),
    )
    roles: dict[int, Role] = {}
    books: dict[int, Books] = {}
    since: dict[tuple[int, int], float] = {}
    problems: set[str] = set()
    for t_s, kind, r, data in changes:
        if kind == 0:
            roles[r] = data  # type: ignore[assignment]
        else:
            books[r] = data  # type: ignore[assignment]
        problems |= _mismatches(roles, books, since, t_s)
    problems |= _mismatches(roles, books, since, log.end_s)
    return sorted(problems)


def _mismatches(
    roles: Mapping[int, Role],
    books: Mapping[int, Books],
    since: dict[tuple[int, int], float],
    t_s: float,
) -> set[str]:
    now: set[tuple[int, int]] = set()
    for leader, (obj, team) in books.items():
        mode, lead_obj, _ = roles.get(leader, ("", NO_OBJECT, NO_OBJECT))
        if mode in (LEAD, TRANSPORT) and lead_obj == obj:
            now |= {(leader, r) for r in team if not _committed_to(roles.get(r), leader, obj)}
    for r, (mode, obj, leader) in roles.items():
        if mode in COMMITMENTS or (mode == TRANSPORT and leader != r):
            lead_books = books.get(leader, (NO_OBJECT, ()))
            if lead_books[0] != obj or r not in lead_books[1]:
                now.add((leader, r))
    for key in list(since):
        if key not in now:
            del since[key]
    problems = set()
    for leader, r in now:
        start = since.setdefault((leader, r), t_s)
        if t_s - start > RELEASE_GRACE_S:
            problems.add(f"robot {r} and leader {leader} disagree since {start:.1f} s")
    return problems


def _committed_to(role: Role | None, leader: int, obj: int) -> bool:
    if role is None:
        return False
    mode, r_obj, r_leader = role
    return r_leader == leader and r_obj == obj and (mode in COMMITMENTS or mode == TRANSPORT)


def _deliveries(log: SearchLog) -> list[str]:
    problems: list[str] = []
    when: dict[int, float] = {}
    for t_s, obj in log.deliveries:
        if obj in when:
            problems.append(f"object {obj} delivered twice ({when[obj]:.1f} s, {t_s:.1f} s)")
        when[obj] = t_s
    for t_s, r, (mode, obj, _) in log.roles:
        if obj in when and t_s > when[obj] and mode in OBJECT_ROLES and mode != TRANSPORT:
            problems.append(f"robot {r} took object {obj} at {t_s:.1f} s, after its delivery")
    return problems


BINDING = SearchBinding()
