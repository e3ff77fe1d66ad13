"""Generated cooperative-manipulation scenarios (paper §5): a team of 2–6 holonomic (XR4000),
unicycle (Labmate, with a drawn minimum turning radius) or mixed robots carries one box to a
goal past 0–3 disc obstacles, communicating explicitly or implicitly.

*Layout.* The box starts on the left, heading for the goal on the right; the robots grasp
anchors on its front and back edges (as in leadership-resign.toml), spaced so their bodies
clear each other. Teams start at the box (``start = "transport"``); holonomic teams may start
away from it and dock first.

*Feasibility* (what is checked, and nothing more): the carried formation fits in a disc of
radius R about the box centre (the robots' bodies and a margin included). Each obstacle is
kept at least r + R + margin from the box's start (with the undocked robots' start, their
radius) and from the goal centre, at least r + r' + 2R + margin from every other obstacle,
and leaves a gap of 2R + margin to the wall on at least one side. So the obstacles, grown by
R, are disjoint and none spans the arena from wall to wall: the formation's disc can always
get from the start to the goal. An obstacle that fails a check is left out.
"""

from __future__ import annotations

import math
from random import Random
from typing import Any

from rolecast.chaos.model import LABMATE, XR4000, Generated, Point, dist, r2, rotate, timing
from rolecast.seeds import child_seed

NAME = "manipulation"
TEAM_MIN, TEAM_MAX = 2, 6
ROBOT_R_M = 0.15  # the default robot body's radius
GAP_M = 0.03  # robot rim to box edge at the start
SPACING_M = 0.42  # centre to centre of robots side by side on one edge
MARGIN_M = 0.2
OBSTACLES_MAX = 3
# Beyond two unicycles in tandem the formation term jams the box in these layouts, fault-free
# (most such teams time out with the default gain 1.5): comm-failure.toml's setting.
UNICYCLE_PARAMS = {"unicycle_formation_gain": 0.0}


def generate(seed: int, robots: int | None = None) -> Generated:
    """The scenario of this seed (with `robots` robots instead of the drawn team size)."""
    rng = Random(child_seed(seed, "scenario", NAME))
    d: dict[str, Any] = {
        "team": rng.randint(TEAM_MIN, TEAM_MAX),
        "mix": rng.choice(("holonomic", "unicycle", "mixed")),
        "holo": [rng.random() < 0.5 for _ in range(TEAM_MAX)],
        "turn_m": rng.choice((0.0, r2(rng.uniform(0.3, 1.0)))),
        "size": (r2(rng.uniform(0.8, 1.2)), r2(rng.uniform(0.5, 1.2))),
        "mass_kg": r2(rng.uniform(8.0, 14.0)),
        "k": rng.randint(1, 3),
        "arena": (r2(rng.uniform(12.0, 16.0)), r2(rng.uniform(8.0, 10.0))),
        "box_u": rng.random(),
        "goal_u": rng.random(),
        "comm": rng.choice(("explicit", "implicit")),
        "dock": rng.random() < 0.4,
        "dock_order": rng.choice(("together", "turn")),
        "dock_m": rng.uniform(0.5, 1.0),
        "obstacles": rng.randint(0, OBSTACLES_MAX),
        "cands": [
            (rng.uniform(0.3, 0.8), rng.uniform(-1.0, 1.0), rng.uniform(0.2, 0.35))
            for _ in range(2 * OBSTACLES_MAX)
        ],
    }
    n = d["team"] if robots is None else robots
    if not TEAM_MIN <= n <= TEAM_MAX:
        raise ValueError(f"robots: the {NAME} family has {TEAM_MIN}..{TEAM_MAX} robots, not {n}")
    return _build(seed, n, d)


def _drives(n: int, d: dict[str, Any]) -> list[bool]:
    """Holonomic (True) or unicycle, per robot."""
    if d["mix"] == "mixed":
        return list(d["holo"][:n])
    return [d["mix"] == "holonomic"] * n


def _anchors(n: int, length: float, half_w: float) -> list[Point]:
    """Grasp points in the box frame: ceil(n/2) on the front edge, the rest on the back."""
    front = (n + 1) // 2
    rows = [(length / 2, front), (-length / 2, n - front)]
    out: list[Point] = []
    for x, m in rows:
        for j in range(m):
            y = 0.0 if m == 1 else -0.75 * half_w + j * 1.5 * half_w / (m - 1)
            out.append((x, y))
    return out


def _build(seed: int, n: int, d: dict[str, Any]) -> Generated:
    holo = _drives(n, d)
    dock = d["dock"] and all(holo)  # unicycles start at the box: docking them is not tested
    length, width = d["size"]
    per_edge = (n + 1) // 2
    half_w = max(width / 2, (per_edge - 1) * SPACING_M / 1.5 + 0.05)
    anchors = _anchors(n, length, half_w)
    out_m = ROBOT_R_M + GAP_M + (d["dock_m"] if dock else 0.0)
    local = [(ax + math.copysign(out_m, ax), ay) for ax, ay in anchors]
    carried = [(ax + math.copysign(ROBOT_R_M + GAP_M, ax), ay) for ax, ay in anchors]
    reach = max(math.hypot(x, y) for x, y in carried) + ROBOT_R_M + 0.1
    reach0 = max(math.hypot(x, y) for x, y in local) + ROBOT_R_M + 0.1
    w, h = d["arena"]
    box = (3.0 if not dock else 3.0 + d["dock_m"], _within(d["box_u"], reach0, h))
    goal = (w - 2.0, _within(d["goal_u"], max(reach, 1.0), h))
    heading = math.atan2(goal[1] - box[1], goal[0] - box[0])
    robots = []
    for i, (p, is_holo) in enumerate(zip(local, holo, strict=True)):
        x, y = rotate(p, heading)
        kind = "xr4000" if is_holo else "labmate"
        robots.append(
            {"id": i + 1, "type": kind, "pose": [r2(box[0] + x), r2(box[1] + y), r2(heading)]}
        )
    obstacles = _obstacles(d, box, goal, reach, reach0, (w, h))
    est_s = dist(box, goal) / 0.3 + (30.0 if dock else 0.0) + 10.0 * len(obstacles)
    data = _data(d, robots, box, goal, heading, anchors, (length, 2 * half_w), obstacles, dock)
    data.update(timing(0.01, 2, 10, 60.0 + 3.0 * est_s))
    k = min(d["k"], n)
    notes = (
        f"{n} robots ({d['mix']}), k = {k}, comm {d['comm']}, "
        f"{'dock first' if dock else 'start at the box'}, {len(obstacles)} obstacles",
        f"feasibility: formation radius R = {reach:.2f} m; obstacles grown by R are disjoint, "
        "clear of start and goal, and none spans wall to wall",
    )
    team_min = max(TEAM_MIN, k)
    return Generated(NAME, seed, n, team_min, k, r2(est_s), data, notes)


def _within(u: float, reach: float, size: float) -> float:
    """A coordinate in [reach + margin, size - reach - margin] (the middle if none fits)."""
    lo, hi = reach + MARGIN_M + 0.1, size - reach - MARGIN_M - 0.1
    return r2(size / 2 if lo >= hi else lo + u * (hi - lo))


def _obstacles(
    d: dict[str, Any], box: Point, goal: Point, reach: float, reach0: float, arena: Point
) -> list[tuple[Point, float]]:
    """Up to d["obstacles"] discs near the straight path, each passing the feasibility checks."""
    placed: list[tuple[Point, float]] = []
    normal = rotate((0.0, 1.0), math.atan2(goal[1] - box[1], goal[0] - box[0]))
    for t, lateral, r in d["cands"]:
        if len(placed) >= d["obstacles"]:
            break
        c = (
            box[0] + t * (goal[0] - box[0]) + lateral * normal[0],
            box[1] + t * (goal[1] - box[1]) + lateral * normal[1],
        )
        if _feasible(c, r, placed, box, goal, reach, reach0, arena):
            placed.append(((r2(c[0]), r2(c[1])), r2(r)))
    return placed


def _feasible(
    c: Point,
    r: float,
    placed: list[tuple[Point, float]],
    box: Point,
    goal: Point,
    reach: float,
    reach0: float,
    arena: Point,
) -> bool:
    """The module docstring's checks for one more obstacle."""
    w, h = arena
    if not (r + MARGIN_M < c[0] < w - r - MARGIN_M and r + MARGIN_M < c[1] < h - r - MARGIN_M):
        return False
    if dist(c, box) < r + reach0 + MARGIN_M or dist(c, goal) < r + reach + MARGIN_M:
        return False
    if any(dist(c, o) < r + ro + 2 * reach + MARGIN_M for o, ro in placed):
        return False
    return max(c[1] - r, h - c[1] - r) >= 2 * reach + MARGIN_M


def _data(
    d: dict[str, Any],
    robots: list[dict[str, Any]],
    box: Point,
    goal: Point,
    heading: float,
    anchors: list[Point],
    size: Point,
    obstacles: list[tuple[Point, float]],
    dock: bool,
) -> dict[str, Any]:
    """The scenario as plain data (the project's TOML layout)."""
    w, h = d["arena"]
    kinds = {r["type"] for r in robots}
    types: dict[str, Any] = {}
    if "xr4000" in kinds:
        types["xr4000"] = dict(XR4000)
    if "labmate" in kinds:
        types["labmate"] = {**LABMATE, "turn_radius_m_min": d["turn_m"]}
    n = len(robots)
    return {
        "team": "chaos-manipulation",
        "arena": {"width_m": w, "height_m": h},
        "goal": {
            "min_m": [r2(goal[0] - 1.0), r2(goal[1] - 1.0)],
            "max_m": [r2(goal[0] + 1.0), r2(goal[1] + 1.0)],
        },
        "obstacles": [{"shape": "disc", "center_m": list(c), "radius_m": r} for c, r in obstacles],
        "robot_types": types,
        "robots": robots,
        "objects": [
            {
                "id": 0,
                "shape": "box",
                "size_m": [r2(size[0]), r2(size[1])],
                "mass_kg": d["mass_kg"],
                "k": min(d["k"], n),
                "v": 1.0,
                "pose": [r2(box[0]), r2(box[1]), r2(heading)],
                "anchors_m": [[r2(x), r2(y)] for x, y in anchors],
            }
        ],
        "task": {
            "kind": "manipulation",
            "params": {
                "comm": d["comm"],
                "dock_order": d["dock_order"],
                "start": "dock" if dock else "transport",
                **({} if all(r["type"] == "xr4000" for r in robots) else UNICYCLE_PARAMS),
            },
        },
    }
