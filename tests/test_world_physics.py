"""Physics of the world: objects that need k robots, drive models, collisions."""

from __future__ import annotations

import math
from typing import Any

import pytest

from tests.test_world_kit import XR4000, cmd, make_scenario, object_state, robot, robot_state
from world import RobotState, WorldSim

OBJ_RADIUS_M = 0.6
GAP_M = 0.02


def _pullers(k_robots: int) -> list[dict[str, Any]]:
    """Robots on an arc on the +x side of the object at (5, 5), facing +x."""
    ring = OBJ_RADIUS_M + XR4000.diameter_m / 2 + GAP_M
    angles = [(i - (k_robots - 1) / 2) * 0.5 for i in range(k_robots)]
    return [
        robot(i + 1, 5 + ring * math.cos(a), 5 + ring * math.sin(a)) for i, a in enumerate(angles)
    ]


def _pull(k_needed: int, k_pulling: int, seconds: float = 10.0) -> float:
    """Distance the object moved while `k_pulling` robots pulled it at full traction."""
    obj = {"id": 7, "shape": "disc", "radius_m": OBJ_RADIUS_M, "mass_kg": 10.0, "k": k_needed}
    obj["pose"] = [5.0, 5.0, 0.0]
    sc = make_scenario(_pullers(k_pulling), objects=[obj], arena_m=(20.0, 10.0))
    sim = WorldSim(sc, seed=1)
    ids = sim.robot_ids
    sim.step({rid: cmd(rid, grasp=7) for rid in ids})
    assert sim.grasps() == {rid: 7 for rid in ids}
    full = (XR4000.speed_mps_max, 0.0, 0.0)
    sim.step({rid: cmd(rid, u=full, grasp=7) for rid in ids})
    for _ in range(round(seconds / sc.dt_s) - 1):
        sim.step()
    assert sim.grasps() == {rid: 7 for rid in ids}, "an arm broke while pulling"
    x, y, _ = object_state(sim, 7).pose
    return math.hypot(x - 5.0, y - 5.0)


@pytest.mark.parametrize("k", [2, 3, 4, 5])
def test_object_needing_k_robots_holds_against_k_minus_one(k: int) -> None:
    assert _pull(k, k - 1) <= 0.01


@pytest.mark.parametrize("k", [2, 3, 4, 5])
def test_object_needing_k_robots_moves_with_k(k: int) -> None:
    assert _pull(k, k) > 0.5


def _lateral_speed(state: RobotState) -> float:
    vx, vy, _ = state.vel
    theta = state.pose[2]
    return abs(-math.sin(theta) * vx + math.cos(theta) * vy)


@pytest.mark.parametrize("substeps", [1, 2, 4])
def test_unicycle_does_not_slip_sideways_in_a_full_speed_turn(substeps: int) -> None:
    types = {"labmate": {"drive": "unicycle", "speed_mps_max": 0.5, "omega_radps_max": 1.5}}
    sc = make_scenario([robot(1, 10.0, 5.0, kind="labmate")], types=types, substeps=substeps)
    sim = WorldSim(sc, seed=1)
    sim.step({1: cmd(1, u=(0.5, 0.0, 1.0))})
    worst = 0.0
    for _ in range(500):
        sim.step()
        worst = max(worst, _lateral_speed(robot_state(sim, 1)))
    state = robot_state(sim, 1)
    assert math.hypot(*state.vel[:2]) == pytest.approx(0.5, rel=1e-3)  # it is at full speed
    assert state.vel[2] == pytest.approx(1.0, rel=1e-3)  # and turning
    assert worst < 0.001


def test_unicycle_turning_radius_is_respected() -> None:
    types = {"lm": {"drive": "unicycle", "turn_radius_m_min": 1.0, "omega_radps_max": 2.0}}
    sc = make_scenario([robot(1, 10.0, 5.0, kind="lm"), robot(2, 3.0, 5.0, kind="lm")], types=types)
    sim = WorldSim(sc, seed=1)
    sim.step({1: cmd(1, u=(0.5, 0.0, 2.0)), 2: cmd(2, u=(0.0, 0.0, 1.0))})
    for _ in range(300):
        sim.step()
    turner, spinner = robot_state(sim, 1), robot_state(sim, 2)
    speed = math.hypot(*turner.vel[:2])
    assert speed / abs(turner.vel[2]) >= 1.0 * 0.99  # radius of curvature v / omega
    assert spinner.pose == pytest.approx((3.0, 5.0, 0.0), abs=1e-9)  # cannot turn on the spot


def test_holonomic_robot_follows_sideways_velocity() -> None:
    sim = WorldSim(make_scenario([robot(1, 10.0, 3.0)]), seed=1)
    sim.step({1: cmd(1, u=(0.0, 0.3, 0.0))})
    for _ in range(200):
        sim.step()
    state = robot_state(sim, 1)
    assert state.vel[1] == pytest.approx(0.3, rel=0.05)
    assert abs(state.vel[0]) < 0.3 * 0.05
    assert state.pose[2] == pytest.approx(0.0, abs=1e-6)  # still facing +x


def test_acceleration_limit_shapes_the_start() -> None:
    sim = WorldSim(make_scenario([robot(1, 5.0, 5.0)]), seed=1)
    sim.step({1: cmd(1, u=(0.5, 0.0, 0.0))})
    for _ in range(9):
        sim.step()
    assert robot_state(sim, 1).vel[0] == pytest.approx(XR4000.accel_mps2_max * 0.1, rel=0.05)


OBSTACLES: list[dict[str, Any]] = [
    {"shape": "box", "center_m": [5.0, 2.0], "size_m": [0.2, 1.5]},
    {"shape": "disc", "center_m": [5.0, 5.0], "radius_m": 0.3},
    {"shape": "polygon", "vertices_m": [[5.0, 7.5], [5.1, 7.0], [5.2, 7.5], [5.1, 8.0]]},
]


def _clearance_m(x: float, y: float, i: int) -> float:
    """Distance from a point to obstacle i's boundary (negative inside) - rough but enough."""
    if i == 1:
        return math.hypot(x - 5.0, y - 5.0) - 0.3
    half_width = 0.1 if i == 0 else 0.1 * (1 - abs(y - 7.5) / 0.5)
    return abs(x - 5.1 if i == 2 else x - 5.0) - half_width


def test_no_robot_passes_through_obstacles_walls_robots_or_objects() -> None:
    robots = [robot(1, 4.0, 2.0), robot(2, 4.0, 5.0), robot(3, 4.0, 7.5)]
    robots += [robot(4, 18.0, 5.0), robot(5, 12.0, 9.0), robot(6, 13.0, 9.0), robot(7, 12.0, 1.0)]
    heavy = {"id": 1, "shape": "box", "size_m": [0.4, 0.4], "mass_kg": 30.0, "k": 4}
    heavy["pose"] = [14.0, 1.0, 0.0]
    sim = WorldSim(make_scenario(robots, obstacles=OBSTACLES, objects=[heavy]), seed=1)
    full = XR4000.speed_mps_max
    commands = {i: cmd(i, u=(full, 0.0, 0.0)) for i in (1, 2, 3, 4, 5, 7)}
    commands[6] = cmd(6, u=(-full, 0.0, 0.0))
    sim.step(commands)
    r = XR4000.diameter_m / 2
    for _ in range(1000):  # 10 s at full speed
        sim.step()
        snap = sim.snapshot()
        states = {s.id: s for s in snap.robots}
        for rid in (1, 2, 3):
            x, y, _ = states[rid].pose
            assert _clearance_m(x, y, rid - 1) >= r - 0.005
            assert x < 5.0
        assert states[4].pose[0] <= 20.0 - r + 0.005
        (x5, y5, _), (x6, y6, _) = states[5].pose, states[6].pose
        assert math.hypot(x5 - x6, y5 - y6) >= 2 * r - 0.005 and x5 < x6
        assert states[7].pose[0] <= snap.objects[0].pose[0] - 0.2 - r + 0.005
    # k = 4: one robot cannot push it along; the impact at full speed jolts it a few mm.
    assert snap.objects[0].pose[:2] == pytest.approx((14.0, 1.0), abs=0.01)


def test_body_state_is_read_by_name_whatever_the_batch_order() -> None:
    """read_state (pymunk.batch) gives each body's own position, angle and velocities."""
    from world.physics import batch_columns

    assert sorted(batch_columns()) == list(range(6))
    sc = make_scenario(_pullers(3), arena_m=(20.0, 10.0))
    sim = WorldSim(sc, seed=1)
    turn = (0.3, 0.2, 0.8)
    for _ in range(50):
        sim.step({rid: cmd(rid, u=turn) for rid in sim.robot_ids})
    physics = sim._physics
    rows = physics.read_state()
    for row, body in zip(rows, physics.robots, strict=False):
        b = body.body
        own = (*b.position, b.angle, *b.velocity, b.angular_velocity)
        assert row.tolist() == pytest.approx(own, abs=1e-12)
    assert any(abs(b.body.angle) > 0.1 for b in physics.robots), "the robots turned"
