"""Communication range and large teams in bench mode, on real physics.

A message reaches the robots within its sender's ``comm_range_m`` (``netem.reach``); team mode
applies the same rule on receive (``netem.heard``). The search scenarios here are those of
``rolecast bench scale`` (the paper's density, made on the fly).
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import pytest

from agent.engine import StepResult
from agent.tasks.search.flows import LEAD, TRANSPORT
from netem.heard import HeardReach
from netem.reach import UNLIMITED, Reach
from rolecast.perf.scale import scenario
from rolecast.sim.lockstep import Bench
from rolecast.sim.world_run import RunOptions, run
from rolecast.tasks.registry import TASKS
from rolecast.tasks.search import check_safety
from scenarios.load import load_scenario
from wire.body import Observation
from world.snapshot import Snapshot

RANGE_M = 10.0


def test_reach_finds_the_robots_in_the_senders_range() -> None:
    reach = Reach({1: RANGE_M, 2: RANGE_M, 3: RANGE_M, 4: UNLIMITED, 5: 2.0})
    xy = np.array([[0.0, 0.0], [9.9, 0.0], [10.1, 0.0], [50.0, 50.0], [-1.0, -1.0]])
    reach.place([1, 2, 3, 4, 5], xy)
    assert reach.receivers(1) == (1, 2, 5)  # 3 is 10.1 m away, 4 far off
    assert reach.receivers(3) == (2, 3)  # 1 is 10.1 m from it
    assert reach.receivers(4) == (1, 2, 3, 4, 5)  # an unlimited radio reaches everyone
    assert reach.receivers(5) == (1, 5)  # the sender's range counts, not the receiver's
    reach.place([3], np.array([[200.0, 0.0]]))
    assert reach.receivers(1) == (1, 2, 5) and reach.receivers(3) == (3,)


def test_reach_is_the_whole_team_when_unlimited() -> None:
    reach = Reach(dict.fromkeys([3, 1, 2], UNLIMITED))
    reach.place([1, 2, 3], np.array([[0.0, 0.0], [1e6, 0.0], [0.0, 1e6]]))
    assert not reach.limited and reach.receivers(2) == (1, 2, 3)


class LinkWatch:
    """Per tick: every link that delivered since the previous tick, with its length."""

    def __init__(self) -> None:
        self.delivered: dict[tuple[int, int, str], int] = {}
        self.hops: list[tuple[float, int, int, float]] = []  # (t_s, src, dst, distance_m)

    def on_tick(
        self,
        snapshot: Snapshot,
        results: Sequence[StepResult],
        bench: Bench,
        obs: Mapping[int, Observation],
    ) -> None:
        xy = {r.id: r.pose[:2] for r in snapshot.robots}
        for key, counters in bench.netem.counters().items():
            if counters.delivered > self.delivered.get(key, 0):
                src, dst, _ = key
                d = math.dist(xy[src], xy[dst])
                self.hops.append((snapshot.t_s, src, dst, d))
            self.delivered[key] = counters.delivered


def test_bench_delivers_in_range_and_never_beyond() -> None:
    sc = scenario(30, RANGE_M, 20.0)
    watch = LinkWatch()
    result = run(sc, RunOptions(seed=3), recorder=watch, record_velocity=False)
    assert result.bench.deliveries > 0
    far = [hop for hop in watch.hops if hop[3] > RANGE_M]
    assert far == [], f"delivered beyond {RANGE_M} m: {far[:3]}"
    near = {(s, d) for _, s, d, _ in watch.hops}
    assert len(near) > 10  # messages did flow, between robots in range


def test_same_seed_same_trace_at_200_robots() -> None:
    sc = scenario(200, None, 4.0)
    a = run(sc, RunOptions(seed=5), record_velocity=False).summary
    b = run(sc, RunOptions(seed=5), record_velocity=False).summary
    assert a["messages_sent"] > 0
    assert a["trace_hash"] == b["trace_hash"]


def test_heard_reach_judges_by_the_senders_latest_state() -> None:
    heard = HeardReach(1, {1: RANGE_M, 2: RANGE_M, 3: RANGE_M})
    heard.moved((0.0, 0.0))
    assert not heard.admits(2, None)  # no State from 2 yet: its position is unknown
    assert heard.admits(2, (6.0, 0.0, 0.0))  # a State carries its sender's pose
    assert heard.admits(2, None)  # judged by that State
    assert not heard.admits(3, (12.0, 0.0, 0.0)) and not heard.admits(3, None)
    heard.moved((5.0, 0.0))
    assert heard.admits(3, None) and heard.dropped == 3
    assert HeardReach(1, {}).admits(9, None)  # unlimited radios: everything passes


def _leaders_per_object(log_roles: list[tuple[float, int, tuple[str, int, int]]]) -> int:
    """The most robots leading one object (AttachLead, or carrying it as its leader) at one
    sim time, after that time's changes."""
    leading: dict[int, int] = {}
    worst, i = 0, 0
    while i < len(log_roles):
        t_s = log_roles[i][0]
        while i < len(log_roles) and log_roles[i][0] == t_s:
            _, robot, (mode, obj, leader) = log_roles[i]
            leading.pop(robot, None)
            if mode == LEAD or (mode == TRANSPORT and leader == robot):
                leading[robot] = obj
            i += 1
        counts: dict[int, int] = {}
        for obj in leading.values():
            counts[obj] = counts.get(obj, 0) + 1
        worst = max([worst, *counts.values()])
    return worst


PAPER = Path(__file__).resolve().parents[1] / "scenarios" / "search" / "paper.toml"


@pytest.mark.parametrize(
    "seed", [1, 2, 3, 5, *(pytest.param(s, marks=pytest.mark.slow) for s in (4, 6, 7, 8, 9, 10))]
)
def test_search_with_a_10_m_range_completes_safely(seed: int) -> None:
    # The paper's scene, 30 x 30 m: robots 10 m apart cannot hear each other. Seed 5 had two
    # leaders on one object before a team answered claims for its leader (README, "Scale").
    sc = load_scenario(PAPER)
    radio = sc.robot_types["xr4000"].model_copy(update={"comm_range_m": RANGE_M})
    sc = sc.model_copy(update={"robot_types": {"xr4000": radio}})
    result = run(sc, RunOptions(seed=seed, tau=0.0), record_velocity=False)
    log = TASKS["search"].log_of(result.world)  # type: ignore[attr-defined]
    replay = f"seed {seed}: {PAPER} with comm_range_m = {RANGE_M}"
    assert check_safety(log) == [], replay
    assert _leaders_per_object(log.roles) == 1, replay  # never two, and someone led
    assert result.summary["completed"], f"{result.summary['end_reason']}; {replay}"


def test_the_search_task_refuses_a_radio_too_short_for_its_claims() -> None:
    sc = scenario(12, 5.0, 10.0)
    with pytest.raises(ValueError, match="comm_range_m"):
        run(sc, RunOptions(seed=1), record_velocity=False)


def test_the_sensing_grid_sees_what_the_dense_broadcast_sees() -> None:
    sc = scenario(60, None, 1.0)
    from scenarios.resolve import resolve_scenario
    from world.sensing import Sensor

    sc = resolve_scenario(sc, 4)
    rng = np.random.default_rng(4)
    n, m = len(sc.robots), len(sc.objects)  # 60 robots, 90 objects
    range_m, obj_r = rng.uniform(1.0, 4.0, n), rng.uniform(0.2, 0.6, m)
    side = sc.arena.width_m
    xy, obj_xy = rng.uniform(0, side, (n, 2)), rng.uniform(0, side, (m, 2))
    dense = Sensor(sc, range_m, obj_r, dense=True)
    grid = Sensor(sc, range_m, obj_r, dense=False)
    for sensor in (dense, grid):
        sensor.retire(3)
    assert grid.scan(xy, obj_xy) == dense.scan(xy, obj_xy)
    assert sum(len(seen) for seen in dense.scan(xy, obj_xy)[0]) > 10  # robots do see robots
    assert sum(len(hits) for hits in dense.scan(xy, obj_xy)[2]) > 3  # and walls


def test_obstacles_pruned_by_their_boxes_are_those_the_grid_finds() -> None:
    from scenarios.load import load_scenario
    from scenarios.resolve import resolve_scenario
    from world.sensing import Sensor

    sc = resolve_scenario(load_scenario(PAPER.parents[1] / "bench-world.toml"), 1)
    rng = np.random.default_rng(5)
    n, m = len(sc.robots), len(sc.objects)
    range_m, obj_r = rng.uniform(1.0, 6.0, n), rng.uniform(0.2, 0.6, m)
    boxes = Sensor(sc, range_m, obj_r, dense=True)
    grid = Sensor(sc, range_m, obj_r, dense=False)
    hits = 0
    for _ in range(50):
        xy = rng.uniform(-1.0, sc.arena.width_m + 1.0, (n, 2))  # outside the arena too
        obj_xy = rng.uniform(0, sc.arena.width_m, (m, 2))
        assert boxes.scan(xy, obj_xy) == grid.scan(xy, obj_xy)
        hits += sum(len(h) for h in boxes.scan(xy, obj_xy)[2])
    assert hits > 100


class _Published:
    """A bus that records what is published (the shell's handlers are called directly)."""

    def __init__(self) -> None:
        self.published: list[tuple[str, object]] = []

    def publish(self, key: str, msg: object) -> None:
        self.published.append((key, msg))

    def flush(self) -> None:
        pass


def test_team_mode_admits_only_peers_in_range() -> None:
    from agent.process import RobotConfig, RobotProcess
    from netem.faults import LinkFaults, NetemConfig
    from netem.net import Netem
    from wire.bus import event_key, obs_key, state_key
    from wire.messages import Event, State
    from world.sim import WorldSim

    comm = PAPER.parents[1] / "manipulation" / "comm-failure.toml"
    sim = WorldSim(load_scenario(comm), 1)
    engine = TASKS["manipulation"].engines(sim.scenario, RunOptions(seed=1))[1]
    cfg = RobotConfig("t", 1, (2,), 1.1, rtf=10.0, comm_range_m=((1, 3.0), (2, 3.0)))
    proc = RobotProcess(cfg, engine, _Published(), Netem(NetemConfig(LinkFaults()), 1))  # type: ignore[arg-type]
    proc.inbound.ready_wall_s = time.monotonic()
    first = sim.observe()[1]
    proc._on_obs(obs_key("t", 1), first)  # the robot's own position, from its observation
    assert proc.counters["steps"] == 1
    x, y, _ = first.pose
    far, near = (x + 3.5, y, 0.0), (x + 2.5, y, 0.0)
    offer = Event(2, 9, first.t_s, 1, "offer")
    assert not proc._admit(event_key("t", 2), offer)  # no State from 2 yet: position unknown
    assert not proc._admit(state_key("t", 2), State(2, 1, first.t_s, "Lead", pose=far))
    assert not proc._admit(event_key("t", 2), offer)  # judged by that State: 3.5 m away
    assert proc._admit(state_key("t", 2), State(2, 2, first.t_s, "Lead", pose=near))
    assert proc._admit(event_key("t", 2), offer)
    assert proc.reach.dropped == 3
