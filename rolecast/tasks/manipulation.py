"""The manipulation task's binding (paper §5): per-robot parameters from a scenario, the end
condition (the box's centre in the goal), the exchange-message figures and the leader's plan
for recordings."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from agent.engine import RoleEngine
from agent.liveness import heartbeat_deadline_s
from agent.spec import EngineSpec
from agent.tasks import manipulation
from agent.tasks.manipulation import flows
from rolecast.tasks.base import Binding, Point, RunOptions
from scenarios.schema import BoxObject, CarriedObject, Drive, Robot, Scenario
from wire.body import Observation
from world.sim import WorldSim


def _box(sc: Scenario, params: dict[str, Any]) -> CarriedObject:
    want = params.get("object")
    for obj in sc.objects:
        if want is None or obj.id == want:
            return obj
    raise ValueError(f"task.params.object: no object with id {want}")


def _anchors_world(obj: CarriedObject, robots: int) -> list[Point]:
    x, y, th = obj.pose
    c, s = math.cos(th), math.sin(th)
    local = list(obj.anchors_m)
    if not local:
        half = obj.size_m[0] / 2 if isinstance(obj, BoxObject) else obj.radius_m
        local = [
            (half * math.cos(a), half * math.sin(a))
            for a in (2 * math.pi * i / robots for i in range(robots))
        ]
    return [(x + c * ax - s * ay, y + s * ax + c * ay) for ax, ay in local]


def _reach(sc: Scenario, robot: Robot) -> float:
    """How far outside its anchor a robot docks: its radius and half its arm's reach."""
    return sc.robot_type(robot).diameter_m / 2 + sc.arm_of(robot).rest_length_m * 0.5


def dock_points(sc: Scenario, obj: CarriedObject) -> dict[int, Point]:
    """Each robot's docking position: outside its anchor (nearest free one, in id order)."""
    anchors = _anchors_world(obj, len(sc.robots))
    free = list(range(len(anchors)))
    out: dict[int, Point] = {}
    for robot in sorted(sc.robots, key=lambda r: r.id):
        if not free:
            raise ValueError(f"objects[{obj.id}].anchors_m: fewer anchors than robots")
        rx, ry = robot.pose[0], robot.pose[1]
        j = min(free, key=lambda k: (math.hypot(anchors[k][0] - rx, anchors[k][1] - ry), k))
        free.remove(j)
        ax, ay = anchors[j]
        dx, dy = ax - obj.pose[0], ay - obj.pose[1]
        norm = math.hypot(dx, dy) or 1.0
        reach = _reach(sc, robot)
        out[robot.id] = (ax + dx / norm * reach, ay + dy / norm * reach)
    return out


# Explicit hand-overs: "confirm" (offer, accept, confirm; a request before the offer), the
# default, or "pass" (one message passes the lead: the paper's §5.1; see the README).
HANDOVERS = ("confirm", "pass")

# The task's parameters a scenario may set: the named choices, the object, the tunables.
CHOICES: Mapping[str, tuple[str, ...]] = {
    "comm": ("explicit", "implicit"),
    "dock_order": ("together", "turn"),
    "handover": HANDOVERS,
    "start": ("dock", "transport"),
    "carry": ("as_docked", "lengthwise"),
}


def check_params(params: Mapping[str, Any]) -> None:
    """ValueError naming the first ``task.params`` entry the task does not know or take."""
    for name, value in params.items():
        where = f"task.params.{name}"
        if name in CHOICES:
            if value not in CHOICES[name]:
                raise ValueError(
                    f"{where}: must be one of {', '.join(CHOICES[name])}, not {value!r}"
                )
        elif name == "object":
            if type(value) is not int:
                raise ValueError(f"{where}: must be an object id, not {value!r}")
        elif name not in flows.DEFAULTS:
            raise ValueError(f"{where}: unknown parameter of the manipulation task")
        elif type(value) not in (int, float) or not math.isfinite(value) or value < 0:
            raise ValueError(f"{where}: must be a finite number >= 0, not {value!r}")


def engine_params(sc: Scenario, overrides: dict[str, Any]) -> dict[str, Any]:
    """The parameters every robot's manipulation engine gets (the same for all)."""
    given = dict(sc.task.params) if sc.task is not None else {}
    check_params(given)
    given.update({k: v for k, v in overrides.items() if v is not None})
    obj = _box(sc, given)
    docks = dock_points(sc, obj)
    if sc.goal is None:
        raise ValueError("goal: the manipulation task needs a goal")
    types = {r.id: sc.robot_type(r) for r in sc.robots}
    params: dict[str, Any] = {
        "comm": "explicit",
        "dock_order": "together",
        **given,
        "team": sorted(types),
        "box": obj.id,
        "goal": (*sc.goal.min_m, *sc.goal.max_m),
        "dock_xy": docks,
        "offsets": {r: (x - obj.pose[0], y - obj.pose[1]) for r, (x, y) in docks.items()},
        "holonomic": {r: t.drive is Drive.HOLONOMIC for r, t in types.items()},
        "sensing_m": {r: t.sensing_radius_m for r, t in types.items()},
        "turn_radius_m": {r: t.turn_radius_m_min for r, t in types.items()},
        "heading0_rad": obj.pose[2],
        "arm_max_m": {r.id: sc.arm_of(r).deflection_m_max for r in sc.robots},
        "reach_m": {r.id: _reach(sc, r) for r in sc.robots},
        "arena": (0.0, 0.0, sc.arena.width_m, sc.arena.height_m),  # the map's extent
    }
    params.pop("object", None)
    return params


BACKUP_DRAWN_M = 1.0  # how much of a backing-up leader's way back recordings draw
STATE_PERIOD_S = 0.1  # the engines' state broadcast period (EngineSpec's default)


class ManipulationBinding(Binding):
    """Paper §5: a team carries one box to the goal."""

    automaton = manipulation
    exclusive = ("Lead",)
    mirrored = ()  # its hooks read params and counters only

    def specs(self, sc: Scenario, opts: RunOptions) -> dict[int, EngineSpec]:
        """Every robot's manipulation engine, as data."""
        # News of the leader is stale once a failure detector would call the silence a
        # loss of the leader rather than of messages (the heartbeat deadline at the states' loss).
        stale_s = heartbeat_deadline_s(STATE_PERIOD_S, opts.state_loss_p)
        given = {"comm": opts.comm, "estimate_stale_s": stale_s, **opts.params}
        params = engine_params(sc, given)
        team = params["team"]
        return {r: self.spec(r, team, params, opts.seed, manipulation.initial_mode) for r in team}

    def attach(self, world: WorldSim, engines: Mapping[int, RoleEngine]) -> None:
        """End the run once the box's centre is in the goal."""
        box = int(next(iter(engines.values())).params["box"])
        world.add_monitor(lambda view: "completed" if box in view.objects_in_goal() else None)

    def summary(self, world: WorldSim, engines: Mapping[int, RoleEngine]) -> dict[str, Any]:
        """Which communication mode ran, and how many role-exchange messages it sent."""
        sent = self.messages_sent(engines)
        return {
            "comm": next(iter(engines.values())).params.get("comm"),
            "exchange_messages": sum(sent.get(n, 0) for n in manipulation.EXCHANGE_MESSAGES),
            "messages_by_name": sent,
        }

    def planned_path(self, engine: RoleEngine, obs: Observation | None) -> list[Point] | None:
        """The leader's plan for the box centre (from the box), as its Lead flow plans it."""
        if obs is None or engine.mode != "Lead":
            return None
        view = self.view_of(engine, obs)
        box = flows.box_seen(view)
        start = (box.x, box.y) if box is not None else (obs.pose[0], obs.pose[1])
        if engine.vars.get("reason") == "backup":  # it reverses along its heading, not the plan
            th = obs.pose[2]
            back = (
                start[0] - BACKUP_DRAWN_M * math.cos(th),
                start[1] - BACKUP_DRAWN_M * math.sin(th),
            )
            return [start, back]
        return [start, *flows.box_path(view)]


BINDING = ManipulationBinding()
