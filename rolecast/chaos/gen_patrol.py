"""Generated patrol scenarios (docs/writing-a-task.md), after scenarios/patrol/loop.toml: 2–5
holonomic robots walk a rectangular loop of 4 or 6 waypoints round a block, 1–2 laps.

*Feasibility* (what is checked): the loop keeps ``margin`` (≥ 1.6 m) from the walls and 1.5 m
from the block, more than the escorts' V reaches sideways (1.2 m with five robots); the robots
are placed by the project's rejection sampling in the corner by waypoint 0, clear of the block.
"""

from __future__ import annotations

from random import Random
from typing import Any

from rolecast.chaos.model import XR4000, Generated, r2, timing
from rolecast.seeds import child_seed

NAME = "patrol"
TEAM_MIN, TEAM_MAX = 2, 5
LOOP_TO_BLOCK_M = 1.5
SPEED_MPS = 0.4  # agent.tasks.patrol.DEFAULTS["speed_mps"]


def generate(seed: int, robots: int | None = None) -> Generated:
    """The scenario of this seed (with `robots` robots instead of the drawn team size)."""
    rng = Random(child_seed(seed, "scenario", NAME))
    d: dict[str, Any] = {
        "team": rng.randint(TEAM_MIN, TEAM_MAX),
        "arena": (r2(rng.uniform(10.0, 14.0)), r2(rng.uniform(8.0, 12.0))),
        "margin": rng.uniform(1.6, 2.2),
        "six": rng.random() < 0.5,
        "laps": rng.randint(1, 2),
        "tau": r2(rng.uniform(0.05, 0.2)),
        "hold_min_s": r2(rng.uniform(5.0, 10.0)),
    }
    n = d["team"] if robots is None else robots
    if not TEAM_MIN <= n <= TEAM_MAX:
        raise ValueError(f"robots: the {NAME} family has {TEAM_MIN}..{TEAM_MAX} robots, not {n}")
    return _build(seed, n, d)


def _build(seed: int, n: int, d: dict[str, Any]) -> Generated:
    w, h = d["arena"]
    m = d["margin"]
    loop = [(m, m), (w - m, m), (w - m, h - m), (m, h - m)]
    if d["six"]:
        loop = [loop[0], (w / 2, m), loop[1], loop[2], (w / 2, h - m), loop[3]]
    block = (w - 2 * m - 2 * LOOP_TO_BLOCK_M, h - 2 * m - 2 * LOOP_TO_BLOCK_M)
    obstacles = []
    if min(block) >= 1.0:
        obstacles.append(
            {
                "shape": "box",
                "center_m": [r2(w / 2), r2(h / 2)],
                "size_m": [r2(block[0]), r2(block[1])],
            }
        )
    perimeter = 2 * (w - 2 * m) + 2 * (h - 2 * m)
    estimate_s = d["laps"] * perimeter / SPEED_MPS + 20.0
    corner = r2(m + 1.0)
    data: dict[str, Any] = {
        "team": "chaos-patrol",
        **timing(0.05, 2, 2, 60.0 + 2.0 * estimate_s),
        "arena": {"width_m": w, "height_m": h},
        "obstacles": obstacles,
        "robot_types": {"xr4000": {**XR4000, "sensing_radius_m": 2.0}},
        "random": {
            "clearance_m": 0.3,
            "robots": [{"type": "xr4000", "count": n, "region_m": [0.6, 0.6, corner, corner]}],
        },
        "task": {
            "kind": "patrol",
            "params": {
                "waypoints_m": [[r2(x), r2(y)] for x, y in loop],
                "laps": d["laps"],
                "tau": d["tau"],
                "hold_min_s": d["hold_min_s"],
            },
        },
    }
    notes = (
        f"{n} robots, {len(loop)} waypoints, {d['laps']} laps, tau {d['tau']}",
        "feasibility: the loop keeps >= 1.6 m from the walls and 1.5 m from the block",
    )
    return Generated(NAME, seed, n, TEAM_MIN, TEAM_MIN, r2(estimate_s), data, notes)
