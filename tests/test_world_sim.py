"""WorldSim: determinism, when observations come, what they hold, monitors, odometry."""

from __future__ import annotations

import math
import random
from pathlib import Path
from typing import Any

import pytest

from scenarios import load_scenario
from tests.test_world_kit import cmd, make_scenario, object_state, robot, robot_state
from wire.body import NO_OBJECT, Command, Observation
from world import (
    WALL_ID_BASE,
    WorldSim,
    WorldView,
    monitor_all_objects_in_goal,
    monitor_object_in_goal,
)

SCENARIOS = Path(__file__).resolve().parent.parent / "scenarios"


def _busy_scenario() -> Any:
    types: dict[str, Any] = {
        "xr": {"drive": "holonomic", "odometry_noise": {"position_sd_m_per_m": 0.02}}
    }
    types["lm"] = {"drive": "unicycle", "turn_radius_m_min": 0.2}
    random_part = {
        "robots": [{"type": "xr", "count": 6}, {"type": "lm", "count": 4}],
        "objects": [{"count": 10, "radius_m": 0.3, "k_min": 1, "k_max": 3}],
    }
    obstacles = [{"shape": "box", "center_m": [6.0, 4.0], "size_m": [1.0, 3.0], "angle_rad": 0.3}]
    box = {"id": 100, "shape": "box", "size_m": [0.8, 0.8], "mass_kg": 8.0, "k": 2}
    box["pose"] = [2.0, 2.0, 0.0]
    dockers = [
        robot(i + 1, 2 + 0.6 * math.cos(a), 2 + 0.6 * math.sin(a), a)
        for i, a in enumerate((0.0, math.pi / 2, math.pi))
    ]
    return make_scenario(
        dockers,
        objects=[box],
        obstacles=obstacles,
        types=types,
        arena_m=(12.0, 8.0),
        random=random_part,
    )


def _random_commands(rng: random.Random, sim: WorldSim) -> dict[int, Command]:
    out = {}
    for rid in sim.robot_ids:
        if rng.random() < 0.3:
            u = (rng.uniform(-0.6, 0.6), rng.uniform(-0.6, 0.6), rng.uniform(-2, 2))
            grasp = rng.choice([NO_OBJECT, 100, 100, *sim.object_ids[:3]])
            out[rid] = cmd(rid, u=u, grasp=grasp)
    return out


def _trajectory(seed: int, steps: int = 1000) -> tuple[Any, list[dict[int, Observation]]]:
    sim = WorldSim(_busy_scenario(), seed, check_observations=True)
    rng = random.Random(seed)
    seen = []
    for k in range(steps):
        obs = sim.step(_random_commands(rng, sim) if k % 10 == 0 else {})
        if obs:
            seen.append(obs)
    return sim.snapshot(), seen


def test_same_seed_gives_bit_identical_snapshots() -> None:
    snap_a, obs_a = _trajectory(7)
    snap_b, obs_b = _trajectory(7)
    assert snap_a == snap_b
    assert obs_a == obs_b
    assert snap_a.step == 1000 and len(obs_a) == 100
    events = {e.split(":")[0] for tick in obs_a for o in tick.values() for e in o.events}
    assert {"grasped", "released"} <= events  # the run exercised the arms


def test_different_seed_gives_a_different_world() -> None:
    assert _trajectory(7, steps=10)[0] != _trajectory(8, steps=10)[0]


def test_observations_come_on_sensing_steps_only() -> None:
    sim = WorldSim(make_scenario([robot(1, 2.0, 2.0)], sense_every_steps=5), seed=1)
    first = sim.observe()[1]
    assert first.t_s == 0.0
    results = [sim.step() for _ in range(10)]
    assert [bool(r) for r in results] == [False] * 4 + [True] + [False] * 4 + [True]
    fifth, tenth = results[4][1], results[9][1]
    assert fifth.t_s == pytest.approx(0.05) and tenth.t_s == pytest.approx(0.10)
    assert first.seq < fifth.seq < tenth.seq
    assert sim.step_to_sense()[1].t_s == pytest.approx(0.15)


def test_observation_contents() -> None:
    robots = [robot(1, 2.5, 2.5), robot(2, 4.0, 2.5, 1.0), robot(3, 5.0, 1.8)]
    obj = {"id": 4, "shape": "disc", "radius_m": 0.4, "mass_kg": 5.0, "k": 2, "v": 3.0}
    obj["pose"] = [3.5, 4.3, 0.0]
    far = obj | {"id": 5, "pose": [7.0, 7.0, 0.0]}
    obstacles = [{"shape": "disc", "center_m": [2.5, 3.7], "radius_m": 0.3}]
    goal = {"min_m": [4.0, 0.2], "max_m": [5.0, 1.5]}
    sc = make_scenario(robots, objects=[obj, far], obstacles=obstacles, goal=goal, arena_m=(9, 9))
    obs = WorldSim(sc, seed=1, check_observations=True).observe()[1]
    assert obs.pose == (2.5, 2.5, 0.0) and obs.robot == 1 and obs.sender == 0
    assert [(r.id, r.pose) for r in obs.robots] == [(2, (4.0, 2.5, 1.0))]
    assert [(o.id, o.x, o.y, o.k, o.v, o.delivered) for o in obs.objects] == [
        (4, 3.5, 4.3, 2, 3.0, False)
    ]
    ((ident, x, y, dist),) = [(o.id, o.x, o.y, o.distance_m) for o in obs.obstacles]
    assert ident == 0 and (x, y, dist) == pytest.approx((2.5, 3.4, 0.9))
    assert obs.goal == (4.0, 0.2, 5.0, 1.5)
    walls = WorldSim(sc, seed=1).observe()[3].obstacles
    assert [(o.id, o.x, o.y, o.distance_m) for o in walls] == [(WALL_ID_BASE, 5.0, 0.0, 1.8)]


def test_world_frames_validate_as_messages() -> None:
    sim = WorldSim(load_scenario(SCENARIOS / "world-demo.toml"), 3, check_observations=True)
    rng = random.Random(3)
    for k in range(300):
        for obs in sim.step(_random_commands(rng, sim) if k % 10 == 0 else {}).values():
            for item in (obs.pose, obs.vel, obs.arm):
                assert all(type(v) is float for v in item)


def test_monitor_ends_the_run_and_the_world_imports_no_task() -> None:
    goal = {"min_m": [4.0, 4.0], "max_m": [6.0, 6.0]}
    obj = {"id": 9, "shape": "disc", "radius_m": 0.3, "mass_kg": 5.0, "k": 1, "pose": [5, 5, 0]}
    sc = make_scenario([robot(1, 1.0, 1.0)], objects=[obj], goal=goal)
    sim = WorldSim(sc, seed=1)
    calls: list[float] = []

    def spy(view: WorldView) -> str | None:
        calls.append(view.t_s)
        return None

    sim.add_monitor(spy)
    sim.add_monitor(monitor_object_in_goal(9))
    assert not sim.done
    sim.step_to_sense()
    assert sim.end_reason == "goal_reached" and sim.done
    assert sim.objects_in_goal() == (9,)
    assert monitor_all_objects_in_goal(sim) == "all_objects_in_goal"
    assert calls == [pytest.approx(0.1)]


def test_time_limit_ends_the_run() -> None:
    sim = WorldSim(make_scenario([robot(1, 1.0, 1.0)], duration_s_max=0.25), seed=1)
    for _ in range(24):
        sim.step()
    assert not sim.done
    sim.step()
    assert sim.end_reason == "timeout"


def _drift(seed: int) -> tuple[tuple[float, ...], tuple[float, ...]]:
    types = {"xr": {"drive": "holonomic", "odometry_noise": {"position_sd_m_per_m": 0.05}}}
    sim = WorldSim(make_scenario([robot(1, 1.0, 5.0, kind="xr")], types=types), seed)
    obs = sim.step_to_sense({1: cmd(1, u=(0.5, 0.0, 0.0))})
    for _ in range(60):
        obs = sim.step_to_sense()
    return obs[1].pose, robot_state(sim, 1).pose


def test_odometry_drift_is_seeded() -> None:
    (believed, true), (believed_again, _), (other, _) = _drift(1), _drift(1), _drift(2)
    error = math.hypot(believed[0] - true[0], believed[1] - true[1])
    assert 0.0 < error < 0.5
    assert believed == believed_again and believed != other


def test_commands_for_unknown_robots_are_counted_not_fatal() -> None:
    sim = WorldSim(make_scenario([robot(1, 1.0, 1.0)]), seed=1)
    sim.step({99: cmd(99)})
    assert sim.commands_rejected == 1


def test_a_pushed_sleeping_object_wakes_and_moves() -> None:
    obj = {"id": 2, "shape": "box", "size_m": [0.5, 0.5], "mass_kg": 5.0, "k": 1}
    obj["pose"] = [6.0, 5.0, 0.0]
    sim = WorldSim(make_scenario([robot(1, 2.0, 5.0)], objects=[obj]), seed=1)
    for _ in range(200):  # 2 s: long enough for the idle box to fall asleep
        sim.step()
    assert sim._physics.objects[0].body.is_sleeping
    sim.step({1: cmd(1, u=(0.5, 0.0, 0.0))})
    for _ in range(1200):
        sim.step()
    x, y, _ = object_state(sim, 2).pose
    assert x > 7.0 and y == pytest.approx(5.0, abs=0.1)
    body = sim._physics.objects[0].body
    assert (body.position.x, body.position.y) == (x, y)  # batch reads map rows correctly


def test_retired_object_is_released_unseen_and_passable() -> None:
    obj = {"id": 2, "shape": "disc", "radius_m": 0.3, "mass_kg": 5.0, "k": 3}
    obj["pose"] = [2.5, 2.0, 0.0]
    sim = WorldSim(make_scenario([robot(1, 2.0, 2.0)], objects=[obj]), seed=1)
    sim.step({1: cmd(1, grasp=2)})
    assert sim.grasps() == {1: 2}
    sim.retire_object(2)
    obs = sim.observe()[1]
    assert sim.grasps() == {} and obs.objects == () and obs.events[-1] == "released:2"
    sim.step({1: cmd(1, u=(0.5, 0.0, 0.0), grasp=2)})
    for _ in range(300):
        sim.step()
    assert sim.grasps() == {} and robot_state(sim, 1).pose[0] > 3.0


def test_a_retired_robot_lets_go_stops_and_takes_no_command_again() -> None:
    """The world's own stop command for a robot whose process went away, and any command of it
    still in flight, carry its old grasp: acted on after the retirement, they grasped the box
    again, a dead body holding it in place (team-mode chaos ``--replay 7:48``)."""
    obj = {"id": 2, "shape": "disc", "radius_m": 0.3, "mass_kg": 5.0, "k": 1}
    obj["pose"] = [2.5, 2.0, 0.0]
    sim = WorldSim(make_scenario([robot(1, 2.0, 2.0)], objects=[obj]), seed=1)
    sim.step({1: cmd(1, u=(0.3, 0.0, 0.0), grasp=2)})
    for _ in range(50):
        sim.step()
    assert sim.grasps() == {1: 2} and robot_state(sim, 1).vel[0] > 0.2
    sim.retire_robot(1)
    sim.step({1: cmd(1, u=(0.3, 0.0, 0.0), grasp=2)})
    for _ in range(200):
        sim.step()
    assert sim.grasps() == {}
    assert [e.name for e in sim.event_log] == ["grasped", "released"]
    assert robot_state(sim, 1).vel == pytest.approx((0.0, 0.0, 0.0), abs=1e-3)


def test_bench_world_prints_its_figures_as_json() -> None:
    import json

    from typer.testing import CliRunner

    from rolecast.cli.app import app

    result = CliRunner().invoke(app, ["bench", "world", "--json", "--seconds", "1"])
    assert result.exit_code == 0, result.stderr
    figures = json.loads(result.stdout)
    assert figures["robots"] == 20 and figures["objects"] == 30
    assert figures["rtf"] > 0 and figures["steps_per_s"] > 0 and figures["cores"] >= 1


def test_bench_world_runs_a_task_scene_for_real_and_times_pymunk_inside_it() -> None:
    import json

    from typer.testing import CliRunner

    from rolecast.cli.app import app

    args = ["bench", "world", "--json", "--seconds", "5", "--repeat", "1"]
    args += ["--scenario", str(SCENARIOS / "manipulation" / "turning-box.toml")]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.stderr
    figures = json.loads(result.stdout)
    assert figures["robots"] == 2 and figures["grasps"] == 2  # both arms latched: a real run
    assert figures["steps"] == 500 and figures["observations"] == 100
    assert 0 < figures["pymunk_us_per_step"] < figures["world_us_per_step"]


def test_a_crowd_is_reported_nearest_first_up_to_the_message_limit() -> None:
    from wire.body import SEEN_MAX

    types = {"eye": {"drive": "holonomic", "sensing_radius_m": 50.0}}
    robots = [
        robot(1 + i * 20 + j, 0.3 + 0.45 * i, 0.3 + 0.45 * j, kind="eye")
        for i in range(15)
        for j in range(20)
    ]
    sim = WorldSim(
        make_scenario(robots, types=types, arena_m=(7.0, 9.5)), 1, check_observations=True
    )
    obs = sim.observe()[1]  # robot 1 is in a corner and sees 299 others
    assert len(obs.robots) == SEEN_MAX
    farthest_kept = max(math.hypot(r.pose[0] - 0.3, r.pose[1] - 0.3) for r in obs.robots)
    kept = {r.id for r in obs.robots}
    dropped = [r for r in robots if r["id"] not in kept and r["id"] != 1]
    assert all(math.hypot(r["pose"][0] - 0.3, r["pose"][1] - 0.3) >= farthest_kept for r in dropped)


def test_event_log_keeps_every_body_event() -> None:
    obj = {"id": 2, "shape": "disc", "radius_m": 0.3, "mass_kg": 5.0, "k": 3, "pose": [2.5, 2, 0]}
    sim = WorldSim(make_scenario([robot(1, 2.0, 2.0)], objects=[obj]), seed=1)
    sim.step({1: cmd(1, grasp=2)})
    sim.step({1: cmd(1, grasp=NO_OBJECT)})
    sim.step()
    assert [(e.robot, e.name, e.object) for e in sim.event_log] == [
        (1, "grasped", 2),
        (1, "released", 2),
    ]
    assert sim.snapshot().events == ()  # the last step had none
