"""Resolve a scenario for one seed: presets written out, random placements drawn, defaults filled.

A resolved scenario has no ``[random]`` table, names only robot types it defines, and states
``physics.traction_n_ref``. Resolving is deterministic for (scenario, seed) and idempotent, so the
world process and every robot process can each resolve the same file and agree.
"""

from __future__ import annotations

import math

import numpy as np

from scenarios.checks import check_scenario
from scenarios.footprints import FootprintGrid
from scenarios.geometry import (
    Circle,
    Footprint,
    Polygon,
    inside_rect,
    object_footprint,
    obstacle_footprint,
    overlaps,
)
from scenarios.load import ScenarioError
from scenarios.schema import (
    PRESET_TYPES,
    BoxObject,
    CarriedObject,
    DiscObject,
    RandomObjects,
    RandomRobots,
    Robot,
    RobotType,
    Scenario,
)

PLACEMENT_STREAM = 0x504C  # child-seed tag of the placement generator
TRIES_MAX = 2000


def resolve_scenario(sc: Scenario, seed: int, source: str = "<scenario>") -> Scenario:
    """The scenario as the world will build it for `seed` (ScenarioError if it cannot be)."""
    sc = _write_out_types(sc)
    if sc.random is not None:
        sc = _place_random(sc, seed, source)
    sc = _write_out_types(sc)
    if sc.physics.traction_n_ref is None:
        tractions = [t.traction_n for t in sc.robot_types.values()] or [
            PRESET_TYPES["xr4000"].traction_n
        ]
        physics = sc.physics.model_copy(update={"traction_n_ref": min(tractions)})
        sc = sc.model_copy(update={"physics": physics})
    problems = check_scenario(sc)
    if problems:
        raise ScenarioError(source, problems)
    return sc


def _write_out_types(sc: Scenario) -> Scenario:
    used = [r.type for r in sc.robots]
    if sc.random is not None:
        used += [g.type for g in sc.random.robots]
    types: dict[str, RobotType] = dict(sc.robot_types)
    for name in used:
        if name not in types and name in PRESET_TYPES:
            types[name] = PRESET_TYPES[name]
    return sc.model_copy(update={"robot_types": types})


class _Placer:
    """Rejection sampling of footprints into free space."""

    def __init__(self, sc: Scenario, seed: int, source: str) -> None:
        self.sc, self.source = sc, source
        self.rng = np.random.default_rng(np.random.SeedSequence([seed, PLACEMENT_STREAM]))
        self.taken = FootprintGrid()
        for shape in [obstacle_footprint(o) for o in sc.obstacles]:
            self.taken.add(shape)
        for shape in [object_footprint(o) for o in sc.objects]:
            self.taken.add(shape)
        for r in sc.robots:
            self.taken.add(Circle(r.pose[0], r.pose[1], sc.robot_type(r).diameter_m / 2))
        self.clearance_m = sc.random.clearance_m if sc.random else 0.0
        goal = sc.goal
        self.goal: Footprint | None = None
        if goal is not None:
            (gx0, gy0), (gx1, gy1) = goal.min_m, goal.max_m
            self.goal = Polygon(((gx0, gy0), (gx1, gy0), (gx1, gy1), (gx0, gy1)))

    def region(self, given: tuple[float, float, float, float] | None) -> tuple[float, ...]:
        """The placement region: the given one, else the whole arena."""
        return given or (0.0, 0.0, self.sc.arena.width_m, self.sc.arena.height_m)

    def draw(
        self, radius_m: float, region: tuple[float, ...], path: str, avoid_goal: bool
    ) -> tuple[float, float, float]:
        """A free pose for a footprint of bounding radius `radius_m`."""
        x0, y0, x1, y1 = region
        for _ in range(TRIES_MAX):
            x, y = float(self.rng.uniform(x0, x1)), float(self.rng.uniform(y0, y1))
            theta = float(self.rng.uniform(-math.pi, math.pi))
            probe = Circle(x, y, radius_m + self.clearance_m)
            if not inside_rect(Circle(x, y, radius_m), (x0, y0, x1, y1)):
                continue
            if avoid_goal and self.goal is not None and overlaps(probe, self.goal):
                continue
            taken = self.taken.items
            if not any(overlaps(probe, taken[k]) for k in self.taken.near(probe)):
                return x, y, theta
        raise ScenarioError(self.source, [f"{path}: no free place found (arena too full?)"])


def _random_object(
    spec: RandomObjects, ident: int, pose: tuple[float, float, float], k: int, v: int
) -> CarriedObject:
    if spec.shape == "box":
        return BoxObject(
            shape="box",
            size_m=spec.size_m,
            id=ident,
            mass_kg=spec.mass_kg,
            k=k,
            v=float(v),
            pose=pose,
        )
    return DiscObject(
        shape="disc",
        radius_m=spec.radius_m,
        id=ident,
        mass_kg=spec.mass_kg,
        k=k,
        v=float(v),
        pose=pose,
    )


def _place_objects(placer: _Placer, sc: Scenario) -> list[CarriedObject]:
    assert sc.random is not None
    placed: list[CarriedObject] = []
    next_id = max((o.id + 1 for o in sc.objects), default=0)
    for i, spec in enumerate(sc.random.objects):
        ident = spec.id_start if spec.id_start is not None else next_id
        radius = spec.radius_m if spec.shape == "disc" else math.hypot(*spec.size_m) / 2
        for n in range(spec.count):
            path = f"random.objects[{i}] (object {n + 1} of {spec.count})"
            region = placer.region(spec.region_m)
            pose = placer.draw(radius, region, path, sc.random.objects_outside_goal)
            k = int(placer.rng.integers(spec.k_min, spec.k_max + 1))
            v = int(placer.rng.integers(spec.v_min, spec.v_max + 1))
            obj = _random_object(spec, ident + n, pose, k, v)
            placer.taken.add(object_footprint(obj))
            placed.append(obj)
        next_id = max(next_id, ident + spec.count)
    return placed


def _place_robots(placer: _Placer, sc: Scenario, groups: tuple[RandomRobots, ...]) -> list[Robot]:
    placed: list[Robot] = []
    next_id = max((r.id + 1 for r in sc.robots), default=1)
    for i, group in enumerate(groups):
        ident = group.id_start if group.id_start is not None else next_id
        radius = sc.robot_types[group.type].diameter_m / 2
        for n in range(group.count):
            path = f"random.robots[{i}] (robot {n + 1} of {group.count})"
            pose = placer.draw(radius, placer.region(group.region_m), path, False)
            placer.taken.add(Circle(pose[0], pose[1], radius))
            placed.append(Robot(id=ident + n, type=group.type, pose=pose))
        next_id = max(next_id, ident + group.count)
    return placed


def _place_random(sc: Scenario, seed: int, source: str) -> Scenario:
    assert sc.random is not None
    placer = _Placer(sc, seed, source)
    objects = _place_objects(placer, sc)
    robots = _place_robots(placer, sc, sc.random.robots)
    update = {
        "objects": sc.objects + tuple(objects),
        "robots": sc.robots + tuple(robots),
        "random": None,
    }
    return sc.model_copy(update=update)
