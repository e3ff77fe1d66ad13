"""Generated search-and-transport scenarios (paper §6), after scenarios/search/small.toml: 2–8
holonomic robots and 1–4 disc objects (k in 1..3, never above the team) placed by the run's
seed in a square-ish arena with a 3 × 3 m goal in the middle, and 0–3 obstacles.

*Feasibility* (what is checked): each obstacle (a disc or a box, bounding radius r) lies at
least r + 1.5 m from the walls and r + 2 m from the goal's edge, and at least r + r' + 2.5 m
from every other obstacle, so a carrying team (an object of 0.4 m and its robots round it)
passes between any two and between any one and a wall; placement of robots and objects is the
project's own rejection sampling (``[random]``), which keeps them off the obstacles.
"""

from __future__ import annotations

import math
from random import Random
from typing import Any

from rolecast.chaos.model import XR4000, Generated, Point, dist, r2, timing
from rolecast.seeds import child_seed

NAME = "search"
TEAM_MIN, TEAM_MAX = 2, 8
GOAL_HALF_M = 1.5
WALL_GAP_M, GOAL_GAP_M, PAIR_GAP_M = 1.5, 2.0, 2.5
OBSTACLES_MAX = 3


def generate(seed: int, robots: int | None = None) -> Generated:
    """The scenario of this seed (with `robots` robots instead of the drawn team size)."""
    rng = Random(child_seed(seed, "scenario", NAME))
    size = rng.uniform(10.0, 16.0)
    d: dict[str, Any] = {
        "team": rng.randint(3, TEAM_MAX),
        "arena": (r2(size), r2(size * rng.uniform(0.85, 1.0))),
        "objects": rng.randint(1, 4),
        "k_min": rng.randint(1, 2),
        "k_span": rng.randint(0, 1),
        "v_max": rng.randint(1, 5),
        "tau": rng.choice((0.0, 0.1, 0.2)),
        "obstacles": rng.randint(0, OBSTACLES_MAX),
        "cands": [
            (rng.random() < 0.5, rng.random(), rng.random(), rng.uniform(0.3, 0.6), rng.random())
            for _ in range(2 * OBSTACLES_MAX)
        ],
    }
    n = d["team"] if robots is None else robots
    if not TEAM_MIN <= n <= TEAM_MAX:
        raise ValueError(f"robots: the {NAME} family has {TEAM_MIN}..{TEAM_MAX} robots, not {n}")
    return _build(seed, n, d)


def _build(seed: int, n: int, d: dict[str, Any]) -> Generated:
    w, h = d["arena"]
    k_max = min(d["k_min"] + d["k_span"], n, 3)
    k_min = min(d["k_min"], k_max)
    obstacles = _obstacles(d, (w, h))
    data: dict[str, Any] = {
        "team": "chaos-search",
        **timing(0.05, 2, 4, 900.0),
        "physics": {"solver_iterations": 10},
        "arena": {"width_m": w, "height_m": h},
        "goal": {
            "min_m": [r2(w / 2 - GOAL_HALF_M), r2(h / 2 - GOAL_HALF_M)],
            "max_m": [r2(w / 2 + GOAL_HALF_M), r2(h / 2 + GOAL_HALF_M)],
        },
        "obstacles": obstacles,
        "robot_types": {"xr4000": {**XR4000, "diameter_m": 0.3, "sensing_radius_m": 3.0}},
        "random": {
            "clearance_m": 0.5,
            "robots": [{"type": "xr4000", "count": n}],
            "objects": [
                {
                    "count": d["objects"],
                    "shape": "disc",
                    "radius_m": 0.4,
                    "mass_kg": 10.0,
                    "k_min": k_min,
                    "k_max": k_max,
                    "v_min": 1,
                    "v_max": d["v_max"],
                    "region_m": [1.0, 1.0, r2(w - 1.0), r2(h - 1.0)],
                }
            ],
        },
        "task": {"kind": "search", "params": {"tau": d["tau"], "v_max": float(d["v_max"])}},
    }
    notes = (
        f"{n} robots, {d['objects']} objects (k {k_min}..{k_max}), tau {d['tau']}, "
        f"{len(obstacles)} obstacles",
        "feasibility: obstacles >= 1.5 m (plus radius) from walls, >= 2 m from the goal, "
        ">= 2.5 m apart",
    )
    estimate_s = 20.0 * d["objects"] + 20.0
    return Generated(NAME, seed, n, max(TEAM_MIN, k_max), k_max, r2(estimate_s), data, notes)


def _obstacles(d: dict[str, Any], arena: Point) -> list[dict[str, Any]]:
    w, h = arena
    placed: list[tuple[Point, float]] = []
    out: list[dict[str, Any]] = []
    for is_box, u, v, r, angle_u in d["cands"]:
        if len(out) >= d["obstacles"]:
            break
        lo = r + WALL_GAP_M
        c = (lo + u * (w - 2 * lo), lo + v * (h - 2 * lo))
        goal_gap = max(abs(c[0] - w / 2), abs(c[1] - h / 2)) - GOAL_HALF_M
        if goal_gap < r + GOAL_GAP_M:
            continue
        if any(dist(c, o) < r + ro + PAIR_GAP_M for o, ro in placed):
            continue
        placed.append((c, r))
        center = [r2(c[0]), r2(c[1])]
        if is_box:
            side = r2(r * math.sqrt(2.0))  # a square of bounding radius r
            angle = r2(angle_u * math.pi)
            out.append({"shape": "box", "center_m": center, "size_m": [side, side],
                        "angle_rad": angle})  # fmt: skip
        else:
            out.append({"shape": "disc", "center_m": center, "radius_m": r2(r)})
    return out
