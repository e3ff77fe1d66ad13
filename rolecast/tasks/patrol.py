"""The patrol task's binding: engine parameters from a scenario, the end condition (the laps
patrolled), the handover figures, and each robot's utility and the scout's route for
recordings."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from agent.engine import RoleEngine
from agent.spec import EngineSpec
from agent.tasks import patrol
from rolecast.tasks.base import Binding, Point, RunOptions
from scenarios.schema import Scenario
from wire.body import Observation
from world.sim import WorldSim


def _finite_at_least_0(value: Any) -> bool:
    return type(value) in (int, float) and 0 <= value < float("inf")  # nan compares false


def engine_params(sc: Scenario, opts: RunOptions) -> dict[str, Any]:
    """The parameters every robot's patrol engine gets: the defaults, the scenario's
    ``task.params``, the command line's; ValueError names a bad one."""
    given = dict(sc.task.params) if sc.task is not None else {}
    given.update(opts.params)
    if opts.tau is not None:
        given["tau"] = opts.tau
    for name, value in given.items():
        if name not in patrol.DEFAULTS and name != "waypoints_m":
            raise ValueError(f"task.params.{name}: unknown parameter of the patrol task")
        if name != "waypoints_m" and not _finite_at_least_0(value):
            raise ValueError(f"task.params.{name}: must be a finite number >= 0, not {value!r}")
    loop = _loop(given.get("waypoints_m"), sc.arena.width_m, sc.arena.height_m)
    if len(sc.robots) < 2:
        raise ValueError("robots: the patrol task needs at least two robots")
    team = sorted(r.id for r in sc.robots)
    return {**patrol.DEFAULTS, **given, "waypoints_m": loop, "team": team}


def _loop(given: Any, width_m: float, height_m: float) -> list[Point]:
    """The waypoints as (x_m, y_m) points, checked: at least two, all inside the arena."""
    where = "task.params.waypoints_m"
    try:
        loop = [(float(x), float(y)) for x, y in given]
    except (TypeError, ValueError):
        raise ValueError(f"{where}: must be a list of [x_m, y_m] points") from None
    if len(loop) < 2:
        raise ValueError(f"{where}: needs at least two points")
    for i, (x, y) in enumerate(loop):
        if not (0.0 < x < width_m and 0.0 < y < height_m):
            raise ValueError(f"{where}[{i}]: ({x}, {y}) is outside the arena")
    return loop


class PatrolBinding(Binding):
    """A team patrols a loop of waypoints behind one Scout."""

    automaton = patrol
    exclusive = (patrol.SCOUT,)
    mirrored = ("laps",)  # the end condition reads it

    def specs(self, sc: Scenario, opts: RunOptions) -> dict[int, EngineSpec]:
        """Every robot's patrol engine, as data."""
        params = engine_params(sc, opts)
        team = params["team"]
        return {r: self.spec(r, team, params, opts.seed, patrol.initial_mode) for r in team}

    def attach(self, world: WorldSim, engines: Mapping[int, RoleEngine]) -> None:
        """End the run once the scout has patrolled the loop ``laps`` times."""
        laps = int(next(iter(engines.values())).params["laps"])
        world.add_monitor(lambda view: "completed" if _laps(engines) >= laps else None)

    def summary(self, world: WorldSim, engines: Mapping[int, RoleEngine]) -> dict[str, Any]:
        """Laps patrolled, τ, and how often the role was asked for and handed over."""
        sent = self.messages_sent(engines)
        return {
            "laps": _laps(engines),
            "tau": float(next(iter(engines.values())).params["tau"]),
            "volunteers": sent.get("volunteer", 0),
            "handovers": sent.get("confirm", 0),
        }

    def utility(self, engine: RoleEngine, obs: Observation | None) -> float | None:
        """μ of the robot as the scout, heading for the next waypoint as it knows it: its own
        while it holds the role, else the scout's (from the scout's latest State)."""
        if obs is None:
            return None
        view = self.view_of(engine, obs)
        view.peers = engine.peer_states
        scout, wp = patrol.holder(view), view.int_var("wp")
        if scout is not None and engine.mode not in (patrol.SCOUT, patrol.WAIT):
            wp = int(scout.data["wp"])
        return patrol.utility(view, wp)

    def planned_path(self, engine: RoleEngine, obs: Observation | None) -> list[Point] | None:
        """The scout's route: from where it is, once round the loop."""
        if obs is None or engine.mode != patrol.SCOUT:
            return None
        loop = engine.params["waypoints_m"]
        wp = self.view_of(engine, obs).int_var("wp")
        return [
            (obs.pose[0], obs.pose[1]),
            *(loop[(wp + i) % len(loop)] for i in range(len(loop) + 1)),
        ]


def _laps(engines: Mapping[int, RoleEngine]) -> int:
    """The laps the scout has patrolled (no robot knows of more than the scout does)."""
    done = [e.vars["laps"] for e in engines.values()]
    return max(n for n in done if isinstance(n, int))


BINDING = PatrolBinding()
