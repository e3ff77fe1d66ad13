"""What a scenario generator gives back: the scenario as plain data, and what the harness needs
to know of it (the team's size and smallest size, the robots the task needs, a completion
estimate for the liveness bound)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

Point = tuple[float, float]

XR4000: dict[str, Any] = {  # scenarios/manipulation/leadership-request.toml's holonomic robot
    "drive": "holonomic",
    "speed_mps_max": 0.5,
    "sensing_radius_m": 1.0,
    "traction_n": 20.0,
}
LABMATE: dict[str, Any] = {  # scenarios/manipulation/comm-failure.toml's unicycle robot
    "drive": "unicycle",
    "speed_mps_max": 0.5,
    "omega_radps_max": 1.0,
    "turn_radius_m_min": 1.0,
    "sensing_radius_m": 1.3,
    "traction_n": 20.0,
}


@dataclass(frozen=True)
class Generated:
    """One generated scenario of a family, for one seed and team size."""

    family: str
    seed: int
    team: int  # robots in the scenario
    team_min: int  # the smallest team this scenario can be shrunk to
    needs: int  # robots the task needs to complete (fewer survivors: exempt from liveness)
    estimate_s: float  # a fault-free completion estimate, sim seconds
    data: dict[str, Any] = field(repr=False)
    notes: tuple[str, ...] = ()


def r2(x: float) -> float:
    """Rounded to the centimetre (generated files stay readable)."""
    return round(x, 2)


def dist(a: Point, b: Point) -> float:
    """Euclidean distance."""
    return math.hypot(a[0] - b[0], a[1] - b[1])


def rotate(p: Point, theta: float) -> Point:
    """p rotated by theta about the origin."""
    c, s = math.cos(theta), math.sin(theta)
    return c * p[0] - s * p[1], s * p[0] + c * p[1]


def timing(dt_s: float, substeps: int, sense_every_steps: int, duration_s: float) -> dict[str, Any]:
    """The top-level timing keys of a scenario."""
    return {
        "dt_s": dt_s,
        "substeps": substeps,
        "sense_every_steps": sense_every_steps,
        "duration_s_max": r2(duration_s),
    }
