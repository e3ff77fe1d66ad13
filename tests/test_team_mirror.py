"""The world's replicas mirror the robots' task state in team mode.

Fast tests (no processes): the ``task_state`` encoding, ``RoleEngine.mirror``, the robot's
report before its command, the collector applying reports out of order and twice. Then one
team-mode search run: the world in this process (``team_compose.world``, as ``rolecast world``
runs it, with spies on what it builds) and six robots as real processes (``rolecast robot``)
over real Zenoh on 127.0.0.1 with free ports; every wait is bounded and every process is
ended in a finally (``Supervisor.teardown``).
"""

from __future__ import annotations

import tempfile
import time
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import pytest

from agent.automaton.model import AutomatonError
from agent.engine import RoleEngine, StepResult
from agent.process import RobotConfig, RobotProcess
from agent.tasks.search.automaton import COMMITTED
from agent.tasks.search.flows import APPROACH, ATTACH, CLAIM, EXPLORE, LEAD, OBJECT_ROLES
from netem.faults import LinkFaults, NetemConfig
from netem.net import Netem
from rolecast.seeds import child_seed
from rolecast.tasks.base import RunOptions
from rolecast.tasks.registry import TASKS
from rolecast.tasks.search import SearchBinding, _waits, check_safety
from rolecast.team import compose as team_compose
from rolecast.team.launcher import Supervisor, endpoint, rolecast_argv
from rolecast.team.summary import Collector
from scenarios import load_scenario
from wire.body import NO_OBJECT
from wire.bus import cmd_key
from wire.messages import STR_LEN_MAX, Event
from wire.team import REPORT_STATE, WORLD_ID, decode_state, encode_state, trace_key
from wire.zenoh_bus import ZenohSettings, free_port
from world.sim import WorldSim

SMALL = Path(__file__).resolve().parents[1] / "scenarios" / "search" / "small.toml"  # 6 robots
MIRRORED = ("obj", "leader", "committed")
RTF = 6.0
RUN_S = 30.0  # sim seconds: the world's own time limit, so the summary reports "timeout"


def quiet(line: str) -> None:
    """Supervisor progress is not needed in the tests' output."""


def search_engines() -> dict[int, RoleEngine]:
    sc = team_compose.resolved(SMALL, 1)
    return SearchBinding().engines(sc, RunOptions(seed=1))


def state_report(robot: int, seq: int, mode: str, **values: Any) -> Event:
    return Event(robot, seq, 0.1 * seq, WORLD_ID, REPORT_STATE, data=encode_state(mode, values))


# -- fast: the pieces -------------------------------------------------------------------------


def test_task_state_data_round_trips_every_kind_of_value() -> None:
    values: dict[str, Any] = {
        "obj": 3,
        "leader": -1,
        "committed": (4, 5),
        "none": (),
        "gone": None,
        "mixed": (1.5, 2, float("inf")),
        "name": "x" * (STR_LEN_MAX + 10),
        "flag": True,
        "big": tuple(range(10_000, 10_200)),  # longer than one string item
    }
    data = encode_state(LEAD, values)
    assert data["mode"] == LEAD and data["v:obj"] == 3 and data["t0:committed"] == "4,5"
    assert data["t0:none"] == "" and "t1:big" in data
    assert all(len(v) <= STR_LEN_MAX for v in data.values() if isinstance(v, str))
    mode, back = decode_state(data)
    assert mode == LEAD
    assert back == {**values, "name": "x" * STR_LEN_MAX}
    mixed = back["mixed"]
    assert isinstance(mixed, tuple) and [type(x) for x in mixed] == [float, int, float]
    with pytest.raises(ValueError, match="numbers only"):
        encode_state(LEAD, {"t": ("a",)})  # type: ignore[dict-item]
    for bad in ({}, {"mode": LEAD, "t1:x": "1"}, {"mode": LEAD, "t0:x": "one"}, {"mode": 1}):
        with pytest.raises(ValueError):
            decode_state(bad)


def test_mirror_sets_mode_and_variables_and_rejects_unknown_ones_changing_nothing() -> None:
    engine = search_engines()[1]
    assert engine.mode == EXPLORE
    engine.mirror(APPROACH, {"obj": 7, "leader": 2})
    assert engine.mode == APPROACH and engine.chain[-2:] == (COMMITTED, APPROACH)
    assert engine.vars["obj"] == 7 and engine.vars["leader"] == 2
    engine.mirror(COMMITTED, {})  # a composite mode: its initial leaf, as on entering it
    assert engine.mode == APPROACH
    for mode, values in ((CLAIM, {"nope": 1}), ("Bogus", {"obj": 1})):
        with pytest.raises(AutomatonError):
            engine.mirror(mode, values)
        assert engine.mode == APPROACH and engine.vars["obj"] == 7


class RecordingBus:
    """A bus that only records what is published."""

    def __init__(self) -> None:
        self.published: list[tuple[str, Any]] = []

    def publish(self, key: str, msg: Any) -> None:
        self.published.append((key, msg))

    def subscribe(self, key_expr: str, handler: Any) -> Any:
        raise AssertionError("not used")

    def declare_alive(self, key: str) -> Any:
        raise AssertionError("not used")

    def watch_alive(self, key_expr: str, on_change: Any) -> Any:
        raise AssertionError("not used")

    def flush(self) -> None:
        pass


def test_a_robot_reports_its_task_state_before_its_command_and_only_when_it_changed() -> None:
    sim = WorldSim(load_scenario(SMALL), child_seed(1, "world"))
    robot = 1
    engine = SearchBinding().engines(sim.scenario, RunOptions(seed=1))[robot]
    bus = RecordingBus()
    netem = Netem(NetemConfig(LinkFaults()), child_seed(1, "net"))
    cfg = RobotConfig("t", robot, (), deadline_s=1.1, mirror=MIRRORED)
    proc = RobotProcess(cfg, engine, bus, netem)
    proc._step(sim.observe()[robot])
    keys = [key for key, _ in bus.published]
    states = [i for i, (_, m) in enumerate(bus.published) if getattr(m, "name", "") == REPORT_STATE]
    assert len(states) == 1 and keys[states[0]] == trace_key("t", robot)
    assert states[0] < keys.index(cmd_key("t", robot))  # the state goes first
    mode, values = decode_state(bus.published[states[0]][1].data)
    assert mode == engine.mode and values == {n: engine.vars[n] for n in MIRRORED}
    bus.published.clear()
    command = proc._step_engine(sim.step_to_sense()[robot]).command
    reports = [m for _, m in bus.published if getattr(m, "name", "") == REPORT_STATE]
    changed = (engine.mode, {n: engine.vars[n] for n in MIRRORED}) != (mode, values)
    assert len(reports) == int(changed)
    bus.published.clear()
    proc._send(StepResult(command, ()))  # nothing changed since the last report
    assert [key for key, _ in bus.published] == [cmd_key("t", robot)]
    with pytest.raises(ValueError, match="no engine variable 'nope'"):
        RobotProcess(RobotConfig("t", robot, (), 1.1, mirror=("nope",)), engine, bus, netem)


def test_the_collector_applies_the_newest_state_report_only() -> None:
    replicas = search_engines()
    collector = Collector(replicas)
    r = 2
    collector.add("k", state_report(r, 5, LEAD, obj=4, leader=r, committed=(3, 6)))
    collector.add("k", state_report(r, 3, CLAIM, obj=4, leader=-1, committed=()))  # older
    collector.add("k", state_report(r, 5, LEAD, obj=4, leader=r, committed=(3, 6)))  # twice
    collector.add("k", state_report(r, 4, EXPLORE, obj=-1, leader=-1, committed=()))  # older
    engine = replicas[r]
    assert engine.mode == LEAD
    assert {n: engine.vars[n] for n in MIRRORED} == {"obj": 4, "leader": r, "committed": (3, 6)}
    assert collector.state_seq == {r: 5} and collector.state_applied == {r: 1}
    bogus = Event(r, 6, 0.6, WORLD_ID, REPORT_STATE, data={"mode": "Bogus"})
    collector.add("k", bogus)
    collector.add("k", state_report(r, 7, ATTACH, obj=9))  # a newer one, later in the run
    assert engine.mode == ATTACH and engine.vars["obj"] == 9 and engine.vars["leader"] == r
    assert collector.state_rejected == 1 and collector.state_seq == {r: 7}
    collector.add("k", state_report(99, 1, LEAD))  # no such replica: kept, not applied
    assert set(collector.reports) == {r, 99} and len(collector.reports[r]) == 5
    assert collector.initial[r] == EXPLORE  # the trace starts from the unmirrored modes
    others = {str(x): EXPLORE for x in replicas if x != r}
    assert collector.mirror_summary() == {
        "modes": {**others, str(r): ATTACH},
        "applied": {str(r): 2},
        "rejected": 1,
    }
    Collector().add("k", state_report(r, 1, LEAD))  # without replicas: nothing to mirror


# -- a team-mode search run over real processes --------------------------------------------


def short_scene(where: Path) -> Path:
    """small.toml ending at RUN_S, under a team name of its own."""
    text = SMALL.read_text()
    assert 'team = "search-small"' in text and "duration_s_max = 900.0" in text
    text = text.replace('team = "search-small"', f'team = "mirror-{where.name}"')
    path = where / "small.toml"
    path.write_text(text.replace("duration_s_max = 900.0", f"duration_s_max = {RUN_S}"))
    return path


def modes_path(initial: str, changes: list[list[Any]], robot: int) -> list[tuple[float, str]]:
    """(since, mode) of one robot's successive modes, from the summary's role changes."""
    path = [(0.0, initial)]
    for t_s, r, _src, dst in changes:
        if r == robot and dst != path[-1][1]:
            path.append((float(t_s), str(dst)))
    return path


def follows(seen: list[tuple[float, str]], path: list[tuple[float, str]]) -> bool:
    """True if the modes seen, each at a time no earlier than the robot entered it, appear in
    the robot's order (a mode the world had no tick to see may be missing)."""
    j = 0
    for t_s, mode in seen:
        while j < len(path) and path[j][1] != mode:
            j += 1
        if j == len(path) or path[j][0] > t_s + 1e-9:
            return False
    return True


@pytest.fixture
def scene_dir() -> Iterator[Path]:
    with tempfile.TemporaryDirectory(prefix="mirror-") as name:
        yield Path(name)


@pytest.mark.timeout(120)
def test_a_team_mode_search_run_sees_the_robots_live_task_state(
    scene_dir: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    scenario = short_scene(scene_dir)
    ids = team_compose.team_ids(scenario, 1)
    assert len(ids) == 6
    binding = TASKS["search"]
    assert isinstance(binding, SearchBinding)
    built: dict[str, Any] = {}
    attach = binding.attach

    def spy_attach(world: WorldSim, engines: Mapping[int, RoleEngine]) -> None:
        built["world"], built["replicas"] = world, engines
        attach(world, engines)

    class SpyCollector(Collector):
        def __init__(self, replicas: Mapping[int, RoleEngine] | None = None) -> None:
            super().__init__(replicas)
            built["collector"] = self

    monkeypatch.setattr(binding, "attach", spy_attach)
    monkeypatch.setattr(team_compose, "Collector", SpyCollector)
    world_ep = endpoint(free_port())
    supervisor = Supervisor(quiet)
    began = time.monotonic()
    try:
        for r in ids:
            argv = ["robot", "--id", str(r), str(scenario), "--seed", "1", "--loss", "0.0"]
            argv += ["--expect", ",".join(map(str, ids)), "--start-timeout", "60"]
            argv += ["--listen", endpoint(free_port()), "--connect", world_ep]
            supervisor.spawn(f"robot {r}", rolecast_argv(*argv))
        wopts = team_compose.WorldRunOptions(rtf=RTF, start_timeout_s=60.0)
        settings = ZenohSettings(listen=(world_ep,))
        summary = team_compose.world(scenario, RunOptions(seed=1), wopts, settings)
    finally:
        supervisor.teardown()
    wall_s = time.monotonic() - began
    team = summary["team"]
    assert summary["end_reason"] == "timeout" and summary["sim_time_s"] == pytest.approx(RUN_S)
    assert team["robots_lost"] == {} and team["reports_missing"] == {}, team
    replicas: Mapping[int, RoleEngine] = built["replicas"]
    collector: Collector = built["collector"]
    log = binding.log_of(built["world"])
    final = {r: collector.final(r)["mode"] for r in ids}

    # The mirror ends where every robot says it ended, and the robots' trace agrees.
    assert {r: replicas[r].mode for r in ids} == final
    assert team["mirror"]["modes"] == {str(r): m for r, m in final.items()}
    assert team["mirror"]["rejected"] == 0 and set(team["mirror"]["applied"]) == set(map(str, ids))
    changes = summary["role_changes"]
    paths = {r: modes_path(EXPLORE, changes, r) for r in ids}
    assert {r: path[-1][1] for r, path in paths.items()} == final
    for r in ids:
        obj = replicas[r].vars["obj"]
        assert (obj != NO_OBJECT) or final[r] not in OBJECT_ROLES, (r, final[r], obj)

    # The task trace follows the robots' live roles (not the replicas' initial state).
    assert log.roles, "the search log saw no roles"
    assert {role[0] for _, _, role in log.roles} - {EXPLORE}, log.roles
    for r in ids:
        seen: list[tuple[float, str]] = []
        for t_s, robot, (mode, _obj, _leader) in log.roles:
            if robot == r and (not seen or seen[-1][1] != mode):
                seen.append((t_s, mode))
        assert follows(seen, paths[r]), (r, seen, paths[r])
    if any(dst in (APPROACH, ATTACH) for *_, dst in changes):  # someone was committed
        assert log.books, "no leader's books were seen, though robots committed"
        assert any(team_ for _, _, (_obj, team_) in log.books)

    # The search task's figures come from the live state.
    assert summary["objects_delivered"] == len(log.deliveries)
    assert summary["safety_violations"] == [] == check_safety(log)
    assert summary["deadlocked"] and summary["deadlock_by"] == "timeout"
    assert summary["waiting"] == _waits(replicas, log.need)
    holding = {r for r in ids if final[r] in OBJECT_ROLES and replicas[r].vars["obj"] != NO_OBJECT}
    listed = {
        int(r): m for entry in summary["waiting"].values() for r, m in entry["robots"].items()
    }
    assert listed == {r: final[r] for r in holding}
    figures = (len(log.roles), len(log.books), len(log.deliveries), summary["waiting"])
    print(f"team-mode search run, {wall_s:.1f} s wall: roles, books, deliveries, waiting {figures}")
