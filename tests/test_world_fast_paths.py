"""The world's fast paths give exactly what the plain computations give.

Each fast path (chipmunk's calls for the arms, set points set only when new, one broadcast for
a small team's sensing, messages shared while nothing changes) is checked against the plain
computation it replaces, bit for bit, on real runs or random scenes.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from rolecast.perf.world import Wanderer
from rolecast.sim.world_run import RunOptions, setup
from scenarios.load import load_scenario
from scenarios.resolve import resolve_scenario
from tests.test_world_kit import make_scenario, robot
from world import WorldSim
from world.observe import ObjectInfo, SeenObjects
from world.physics import Physics
from world.sensing import Sensor

SCENARIOS = Path(__file__).resolve().parent.parent / "scenarios"


def _arm_by_pymunk(physics: Physics, index: int) -> tuple[tuple[float, ...], float]:
    """The arm's state and squared deflection through pymunk's own objects (Vec2d)."""
    grip = physics.grips[index]
    robot_body, obj = physics.robots[index].body, physics.objects[grip.obj].body
    latch = robot_body.local_to_world(grip.latch_local)
    anchor = obj.local_to_world(grip.anchor_local)
    d = (anchor - latch).rotated(-robot_body.angle)
    rate_world = obj.velocity_at_world_point(anchor) - robot_body.velocity_at_world_point(latch)
    rate = rate_world.rotated(-robot_body.angle)
    omega = robot_body.angular_velocity
    state = (d.x, d.y, rate.x + omega * d.y, rate.y - omega * d.x)
    return state, (anchor - latch).length_squared


def test_arm_state_and_overload_check_match_pymunk_bit_for_bit_in_a_real_run() -> None:
    sc = load_scenario(SCENARIOS / "manipulation" / "leadership-request.toml")
    world, binding, engines, bench = setup(sc, RunOptions(seed=1))
    physics = world._physics
    obs = world.observe()
    checked = 0
    while world.t_s < 25.0:
        results = bench.step(obs, now_s=world.t_s)
        binding.on_tick(world, engines, obs)
        obs = world.step({r.command.sender: r.command for r in results})
        while not obs:
            for i, grip in physics.grips.items():
                state, d2 = _arm_by_pymunk(physics, i)
                assert physics.arm_state(i) == state
                limit = grip.deflection_sq_max
                grip.deflection_sq_max = d2  # at the limit: not broken
                assert grip not in physics._overloaded()
                grip.deflection_sq_max = math.nextafter(d2, 0.0)  # one ulp below: broken
                assert grip in physics._overloaded()
                grip.deflection_sq_max = limit
                checked += 1
            obs = world.step()
    assert checked > 1000 and len(physics.grips) == 4  # all four robots docked and pulled


def test_control_bodies_carry_the_set_points_though_repeats_are_not_set_again() -> None:
    sc = resolve_scenario(load_scenario(SCENARIOS / "bench-world.toml"), 3)
    sim = WorldSim(sc, 3)
    driver = Wanderer(sim.robot_ids, 0.4, 3)
    obs = sim.observe()
    ramped = 0
    for _ in range(60):
        result = sim.step(driver.commands(obs, sim.t_s))
        obs = result or obs
        ramped += len(sim._ramping)
        for robot_body, sp in zip(sim._physics.robots, sim._current, strict=True):
            assert tuple(robot_body.control.velocity) == (sp[0], sp[1])
            assert robot_body.control.angular_velocity == sp[2]
    assert ramped > 100


def test_a_small_teams_one_broadcast_sees_what_the_grids_see() -> None:
    sc = resolve_scenario(load_scenario(SCENARIOS / "bench-world.toml"), 2)
    rng = np.random.default_rng(7)
    n, m = len(sc.robots), len(sc.objects)
    range_m, obj_r = rng.uniform(0.5, 6.0, n), rng.uniform(0.1, 0.6, m)
    one = Sensor(sc, range_m, obj_r, dense=True)
    grids = Sensor(sc, range_m, obj_r, dense=False)
    assert one._targets is not None and grids._targets is None
    for sensor in (one, grids):
        sensor.retire(4)
    side = sc.arena.width_m
    seen = {"robots": 0, "objects": 0, "obstacles": 0, "goal": 0}
    for k in range(200):
        bodies = rng.uniform(-1.0, side + 1.0, (n + m, 2))  # outside the arena too
        if k % 4 == 0:  # some right at the goal's edge and at the obstacles' corners
            bodies[:3] = [[13.0, 13.0], [17.0, 15.0], [4.0, 7.75]]
        got, want = one.sense(bodies), grids.sense(bodies)
        assert got == want
        (robots, objects, hits), goal_seen = got
        seen["robots"] += sum(map(len, robots))
        seen["objects"] += sum(map(len, objects))
        seen["obstacles"] += sum(map(len, hits))
        seen["goal"] += sum(goal_seen)
    assert min(seen.values()) > 50, seen


def test_an_objects_message_is_kept_only_while_it_lies_where_it_lay() -> None:
    seen = SeenObjects([ObjectInfo(7, 2, 3.0), ObjectInfo(8, 1, 1.0)], (0.0, 0.0, 1.0, 1.0))
    first = seen.seen([0, 1], [[0.5, 0.5], [2.0, 0.0]])
    again = seen.seen([0, 1], [[0.5, 0.5], [2.0, -0.0]])
    assert again[0] is first[0]  # unmoved: the same message
    assert again[1] is not first[1] and math.copysign(1.0, again[1].y) == -1.0  # 0.0 is not -0.0
    moved = seen.seen([0], [[1.5, 0.5]])[0]
    assert (moved.x, moved.y, moved.delivered) == (1.5, 0.5, False) and first[0].delivered


def test_the_state_is_read_once_per_step_and_anew_after_it() -> None:
    sim = WorldSim(make_scenario([robot(1, 2.0, 2.0), robot(2, 3.0, 2.0)]), 1)
    sim._physics.set_setpoint(0, (0.3, 0.0, 0.0))
    before = sim._state()
    assert sim._state() is before
    sim.step()
    after = sim._state()
    assert after is not before and after[0, 0] > before[0, 0]
    body = sim._physics.robots[0].body
    assert (after[0, 0], after[0, 1]) == tuple(body.position)


def test_a_few_bodies_state_read_one_by_one_is_the_batchs_to_the_bit() -> None:
    sc = load_scenario(SCENARIOS / "manipulation" / "leadership-resign.toml")
    world, binding, engines, bench = setup(sc, RunOptions(seed=1))
    assert world._physics.few_bodies
    obs = world.observe()
    for _ in range(300):
        results = bench.step(obs, now_s=world.t_s)
        binding.on_tick(world, engines, obs)
        obs = world.step_to_sense({r.command.sender: r.command for r in results})
        batch = world._physics.read_state()
        batch[:, 2] = (batch[:, 2] + np.pi) % (2 * np.pi) - np.pi
        few = world._few_state()
        assert few.tobytes() == batch.tobytes()  # every bit, signed zeros too
    assert np.abs(few[:, 2]).max() > 0.1 and np.abs(few[:, 3:]).max() > 0.01  # turned, moving


def test_a_few_pairs_in_plain_floats_are_the_broadcasts_hits() -> None:
    sc = resolve_scenario(load_scenario(SCENARIOS / "bench-world.toml"), 1)
    sc = sc.model_copy(update={"robots": sc.robots[:4], "objects": sc.objects[:2]})
    rng = np.random.default_rng(11)
    range_m, obj_r = rng.uniform(1.0, 8.0, 4), rng.uniform(0.1, 0.6, 2)
    few = Sensor(sc, range_m, obj_r, dense=True)
    broadcast = Sensor(sc, range_m, obj_r, dense=True)
    assert few._targets is not None and broadcast._targets is not None
    assert few._targets.few
    broadcast._targets.few = False
    for sensor in (few, broadcast):
        sensor.retire(1)
    found = 0
    for k in range(300):
        bodies = rng.uniform(-1.0, sc.arena.width_m + 1.0, (6, 2))
        if k % 3 == 0:  # on the goal's and the walls' edges
            bodies[:3] = [[13.0, 13.0], [0.0, 5.0], [17.0, 30.0]]
        got = few._targets.hits(bodies)
        assert got == broadcast._targets.hits(bodies)
        assert few.sense(bodies) == broadcast.sense(bodies)
        found += len(got)
    assert found > 300
