"""Checks a schema cannot express: references, unique ids, placement, convexity.

Each check returns one-line problems of the form ``path: what is wrong``.
"""

from __future__ import annotations

import math
from collections.abc import Iterator

from scenarios.footprints import FootprintGrid
from scenarios.geometry import (
    Circle,
    Footprint,
    bounding_radius,
    inside_rect,
    is_convex,
    object_footprint,
    obstacle_footprint,
    overlaps,
)
from scenarios.schema import PRESET_TYPES, Drive, PolygonObstacle, Scenario


def check_scenario(sc: Scenario) -> list[str]:
    """All problems found in a structurally valid scenario (empty when it is sound)."""
    problems: list[str] = []
    for check in (_types, _ids, _goal, _obstacles, _robots, _objects, _random):
        problems.extend(check(sc))
    return problems


def _known_types(sc: Scenario) -> str:
    return ", ".join(sorted(set(sc.robot_types) | set(PRESET_TYPES)))


def _types(sc: Scenario) -> Iterator[str]:
    for name, rtype in sc.robot_types.items():
        if rtype.drive is Drive.HOLONOMIC and rtype.turn_radius_m_min > 0:
            yield f"robot_types.{name}.turn_radius_m_min: only a unicycle has a turning radius"
    refs = [(f"robots[{i}].type", r.type) for i, r in enumerate(sc.robots)]
    if sc.random is not None:
        refs += [(f"random.robots[{i}].type", g.type) for i, g in enumerate(sc.random.robots)]
    for path, name in refs:
        if not sc.type_known(name):
            yield f"{path}: unknown robot type {name!r} (known: {_known_types(sc)})"


def _duplicates(kind: str, ids: list[int]) -> Iterator[str]:
    first: dict[int, int] = {}
    for i, ident in enumerate(ids):
        if ident in first:
            yield f"{kind}[{i}].id: duplicate id {ident} (also {kind}[{first[ident]}])"
        else:
            first[ident] = i


def _ids(sc: Scenario) -> Iterator[str]:
    yield from _duplicates("robots", [r.id for r in sc.robots])
    yield from _duplicates("objects", [o.id for o in sc.objects])


def _arena_rect(sc: Scenario) -> tuple[float, float, float, float]:
    return (0.0, 0.0, sc.arena.width_m, sc.arena.height_m)


def _goal(sc: Scenario) -> Iterator[str]:
    if sc.goal is None:
        return
    (x0, y0), (x1, y1) = sc.goal.min_m, sc.goal.max_m
    if not (x0 < x1 and y0 < y1):
        yield "goal: min_m must be below and left of max_m"
    elif not (x0 >= 0 and y0 >= 0 and x1 <= sc.arena.width_m and y1 <= sc.arena.height_m):
        yield "goal: lies (partly) outside the arena"


def _obstacles(sc: Scenario) -> Iterator[str]:
    for i, obstacle in enumerate(sc.obstacles):
        if isinstance(obstacle, PolygonObstacle) and not is_convex(obstacle.vertices_m):
            yield f"obstacles[{i}].vertices_m: polygon must be convex (split it into convex parts)"


def _placed(sc: Scenario) -> list[tuple[str, Footprint]]:
    """Obstacles, objects and robots with their paths, in that order."""
    placed: list[tuple[str, Footprint]] = [
        (f"obstacles[{i}]", obstacle_footprint(o))
        for i, o in enumerate(sc.obstacles)
        if not isinstance(o, PolygonObstacle) or is_convex(o.vertices_m)
    ]
    placed += [(f"objects[{i}]", object_footprint(o)) for i, o in enumerate(sc.objects)]
    for i, robot in enumerate(sc.robots):
        if sc.type_known(robot.type):
            radius = sc.robot_type(robot).diameter_m / 2
            placed.append((f"robots[{i}]", Circle(robot.pose[0], robot.pose[1], radius)))
    return placed


def _placement(sc: Scenario, kind: str) -> Iterator[str]:
    placed = _placed(sc)
    grid = FootprintGrid()
    for _, shape in placed:
        grid.add(shape)
    for j, (path, shape) in enumerate(placed):
        if not path.startswith(kind):
            continue
        if not inside_rect(shape, _arena_rect(sc)):
            yield f"{path}.pose: lies (partly) outside the arena or in its wall"
        for k in grid.near(shape):
            other_path, other = placed[k]
            if k < j and overlaps(shape, other):
                yield f"{path}.pose: overlaps {other_path}"


def _robots(sc: Scenario) -> Iterator[str]:
    yield from _placement(sc, "robots")


def _objects(sc: Scenario) -> Iterator[str]:
    yield from _placement(sc, "objects")
    for i, obj in enumerate(sc.objects):
        reach = bounding_radius(obj) + 1e-6
        for j, (ax, ay) in enumerate(obj.anchors_m):
            if math.hypot(ax, ay) > reach:
                yield f"objects[{i}].anchors_m[{j}]: lies outside the object"


def _region(sc: Scenario, path: str, region: tuple[float, float, float, float] | None) -> str:
    if region is None:
        return ""
    x0, y0, x1, y1 = region
    if not (x0 < x1 and y0 < y1):
        return f"{path}.region_m: must be [x_min, y_min, x_max, y_max] with min < max"
    if not (x0 >= 0 and y0 >= 0 and x1 <= sc.arena.width_m and y1 <= sc.arena.height_m):
        return f"{path}.region_m: lies (partly) outside the arena"
    return ""


def _random(sc: Scenario) -> Iterator[str]:
    if sc.random is None:
        return
    for i, group in enumerate(sc.random.robots):
        if problem := _region(sc, f"random.robots[{i}]", group.region_m):
            yield problem
    for i, objects in enumerate(sc.random.objects):
        path = f"random.objects[{i}]"
        if objects.k_min > objects.k_max:
            yield f"{path}.k_min: must be <= k_max ({objects.k_max})"
        if objects.v_min > objects.v_max:
            yield f"{path}.v_min: must be <= v_max ({objects.v_max})"
        if problem := _region(sc, path, objects.region_m):
            yield problem
