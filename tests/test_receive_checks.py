"""The receive checks of an open team (``wire.guard``, ``agent.inbound``, ``world.inbound``),
each with explicit frames, times and wall clocks."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import pytest

from agent.inbound import PEER_LOST, RobotInbound
from agent.process import RobotConfig, RobotProcess
from netem.faults import LinkFaults, NetemConfig
from netem.net import Netem
from rolecast.seeds import child_seed
from rolecast.tasks.base import RunOptions
from rolecast.tasks.registry import TASKS
from rolecast.team.summary import Collector
from scenarios import load_scenario
from wire.body import Command, Observation
from wire.bus import cmd_key, event_key, obs_key, state_key
from wire.guard import (
    BAD_KEY,
    EARLY,
    FAR_TIME,
    HORIZON_SLACK_S,
    IMPLAUSIBLE,
    OUT_OF_ORDER,
    RTF_MAX,
    SEQ_JUMP,
    SEQ_RATE_MAX_PER_S,
    SEQ_SLACK,
    SPOOFED,
    SeqGuard,
    drops_from,
    horizon_s,
    plain_id,
)
from wire.latency import Histogram
from wire.messages import BROADCAST, SEQ_MAX, Ack, Event, State
from wire.team import (
    REPORT_FINAL,
    REPORT_SENT_BY_NAME,
    REPORT_TRANSITION,
    REPORT_TRANSITIONS,
    RESEND,
    RESULT,
    ROUTER_DROPS,
    ROUTER_DROPS_MAX,
    TRANSITIONS_PER_REPORT,
    WORLD_ID,
    result_key,
    robot_of,
    trace_key,
    transitions_data,
    transitions_rows,
)
from world.inbound import REPORT_AHEAD_MAX, WorldInbound
from world.sim import WorldSim

TEAM = "t"
COMM = Path(__file__).resolve().parents[1] / "scenarios" / "manipulation" / "comm-failure.toml"
POSE = (0.0, 0.0, 0.0)
TRANSITION = {"source": "Follow", "target": "Lead", "kind": "exchange", "reason": "confirm"}


def state(sender: int, seq: int, t_s: float = 1.0) -> State:
    return State(sender, seq, t_s, "Lead", term=99)


def obs(t_s: float, *, sender: int = WORLD_ID, robot: int = 1) -> Observation:
    return Observation(sender, 1, t_s, robot, POSE, POSE)


def ready_robot(rtf: float | None = 10.0) -> RobotInbound:
    inbound = RobotInbound(1, (2, 3), rtf)
    inbound.ready_wall_s = 100.0
    return inbound


# -- keys ----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("chunk", "expected"),
    [("2", 2), ("0", 0), ("65535", 65535), ("²", None), ("٣", None), ("65536", None),
     ("", None), ("-1", None), ("1e3", None), ("0000002", None), ("world", None)],
)  # fmt: skip
def test_a_robot_id_in_a_key_is_plain_ascii_digits_within_range(
    chunk: str, expected: int | None
) -> None:
    assert plain_id(chunk) == expected
    assert robot_of(f"rc/{TEAM}/robot/{chunk}/state") == expected


# -- sequence numbers ----------------------------------------------------------------------


def test_a_seq_moves_forward_by_a_bounded_step_in_the_receivers_time() -> None:
    seqs = SeqGuard()
    assert seqs.check(2, SEQ_MAX, 1.0) == SEQ_JUMP  # the forged 2**63 - 1 cannot pin anything
    assert seqs.check(2, 5, 1.0) is None
    assert seqs.check(2, 5, 1.1) == OUT_OF_ORDER
    assert seqs.check(2, 4, 1.2) == OUT_OF_ORDER
    assert seqs.check(2, 5 + SEQ_SLACK + 1, 1.0) == SEQ_JUMP  # no time has passed
    assert seqs.check(2, 6, 1.1) is None  # the real sender goes on after the forgeries
    # After a 60 s cut the real sender is far ahead, and is taken back at once.
    far = 6 + SEQ_SLACK + SEQ_RATE_MAX_PER_S * 60
    assert seqs.check(2, far, 61.1) is None
    assert seqs.check(3, 1, 0.0) is None  # each sender on its own


# -- a robot ---------------------------------------------------------------------------------


def test_a_robots_horizon_is_rtf_times_the_wall_time_since_it_was_ready() -> None:
    inbound = RobotInbound(1, (2,), 10.0)
    assert inbound.horizon_s(5.0) == HORIZON_SLACK_S  # before it is ready: sim time is 0
    inbound.ready_wall_s = 100.0
    assert inbound.horizon_s(104.0) == pytest.approx(horizon_s(10.0, 4.0))
    assert 40.0 < inbound.horizon_s(104.0) < 45.0
    unknown = RobotInbound(1, (2,), None)
    unknown.ready_wall_s = 100.0
    assert unknown.horizon_s(101.0) == pytest.approx(RTF_MAX * 1.05 + HORIZON_SLACK_S)


def test_a_robot_drops_peer_frames_that_lie_about_their_origin_or_time() -> None:
    inbound = ready_robot()
    wall_s, now_s = 102.0, 19.0  # horizon: 10 x 1.05 x 2 + 2 = 23 s
    good = state(2, 7, 18.9)
    assert inbound.peer(state_key(TEAM, 2), good, now_s, wall_s)
    cases = [
        (state_key(TEAM, "²"), state(2, 8), BAD_KEY),
        (state_key(TEAM, 3), state(2, 8), SPOOFED),  # sender field is not the key's
        (state_key(TEAM, 9), state(9, 8), SPOOFED),  # no such robot in the team
        (event_key(TEAM, 2), Event(2, 8, 18.9, 1, PEER_LOST, data={"peer": 3}), SPOOFED),
        (event_key(TEAM, 2), Event(2, 8, 1e6, 1, "offer"), FAR_TIME),
        (event_key(TEAM, 2), Observation(2, 8, 1.0, 1, POSE, POSE), SPOOFED),
        (state_key(TEAM, 2), state(2, SEQ_MAX, 18.9), SEQ_JUMP),
        (state_key(TEAM, 2), state(2, 7, 18.9), OUT_OF_ORDER),
    ]
    for key, msg, kind in cases:
        before = inbound.drops.counts[kind]
        assert not inbound.peer(key, msg, now_s, wall_s), (key, msg)
        assert inbound.drops.counts[kind] == before + 1, (key, msg, inbound.drops.counts)
    assert inbound.peer(event_key(TEAM, 2), Event(2, 9, 18.9, 1, "offer", term=2), now_s, wall_s)
    assert inbound.peer(event_key(TEAM, 3), Ack(3, 4, 18.9, 1, 0, 1), now_s, wall_s)
    assert inbound.peer(state_key(TEAM, 2), state(2, 8, 19.0), now_s, wall_s)
    assert inbound.drops.total == len(cases)


def test_a_robot_takes_observations_only_from_the_world_for_itself_once_ready() -> None:
    inbound = RobotInbound(1, (2,), 10.0)
    assert not inbound.observation(obs(0.0), 99.0)
    assert inbound.drops.counts[EARLY] == 1  # the world starts only once we are ready
    inbound.ready_wall_s = 100.0
    assert inbound.observation(obs(0.0), 100.01)
    assert not inbound.observation(obs(1e6), 100.1)  # would freeze the robot for good
    assert not inbound.observation(obs(1.0, sender=2), 100.1)
    assert not inbound.observation(obs(1.0, robot=2), 100.1)
    assert not inbound.observation(state(0, 1), 100.1)
    assert inbound.drops.counts[FAR_TIME] == 1 and inbound.drops.counts[SPOOFED] == 3
    assert inbound.observation(obs(1.0), 100.1)


def test_a_robot_ignores_tokens_of_bad_keys_and_strangers() -> None:
    inbound = ready_robot()
    assert inbound.token(f"rc/{TEAM}/alive/2") == 2 and inbound.token(f"rc/{TEAM}/alive/1") == 1
    assert inbound.token(f"rc/{TEAM}/alive/world") is None  # the world's: not counted
    assert inbound.token(f"rc/{TEAM}/alive/²") is None
    assert inbound.token(f"rc/{TEAM}/alive/99") is None
    assert inbound.drops.counts[BAD_KEY] == 1 and inbound.drops.counts[SPOOFED] == 1


def test_a_robot_takes_results_only_from_the_world_and_not_from_the_future() -> None:
    inbound = ready_robot()
    result = Event(WORLD_ID, 1, 20.0, -1, RESULT, data={"end_reason": "completed"})
    assert inbound.result(result, 102.0)
    assert not inbound.result(Event(WORLD_ID, 1, 1e6, -1, RESULT), 102.0)
    assert not inbound.result(Event(2, 1, 20.0, -1, RESULT), 102.0)
    assert not inbound.result(Event(WORLD_ID, 1, 20.0, -1, "confirm"), 102.0)
    assert inbound.drops.counts[FAR_TIME] == 1 and inbound.drops.counts[SPOOFED] == 2
    counters = inbound.counters()
    assert drops_from(counters.items())[FAR_TIME] == 1 and counters["results_revoked"] == 0


# -- the world -------------------------------------------------------------------------------


def test_the_world_takes_commands_only_from_their_robot_and_never_from_the_future() -> None:
    inbound = WorldInbound((1, 2))
    now_s = 12.0
    assert inbound.command(cmd_key(TEAM, 1), Command(1, 5, 11.9), now_s, 11.8)
    cases = [
        (cmd_key(TEAM, 1), Command(1, 6, 1e6), FAR_TIME),  # would hijack the body for good
        (cmd_key(TEAM, 1), Command(1, 6, 11.7), OUT_OF_ORDER),
        (cmd_key(TEAM, 2), Command(1, 6, 11.9), SPOOFED),
        (cmd_key(TEAM, 7), Command(7, 6, 11.9), SPOOFED),
        (cmd_key(TEAM, "²"), Command(1, 6, 11.9), BAD_KEY),
        (cmd_key(TEAM, 1), state(1, 6), SPOOFED),
    ]
    for key, msg, kind in cases:
        before = inbound.drops.counts[kind]
        assert not inbound.command(key, msg, now_s, 11.8), (key, msg)
        assert inbound.drops.counts[kind] == before + 1, (key, msg)


def test_the_world_bounds_report_numbers_and_clamps_a_finals_claim() -> None:
    inbound = WorldInbound((1, 2))
    key, now_s = trace_key(TEAM, 1), 30.0
    for seq in range(1, 11):
        report = Event(1, seq, 1.0, WORLD_ID, REPORT_TRANSITION, data={"source": "a"})
        assert inbound.report(key, report, now_s) is report
    assert inbound.report(trace_key(TEAM, 2), Event(1, 11, 1.0, 0, "x"), now_s) is None
    assert inbound.report(key, Event(1, 11, 1e5, 0, REPORT_TRANSITION), now_s) is None
    assert inbound.report(key, Event(1, 10**6, 1.0, 0, REPORT_TRANSITION), now_s) is None
    assert inbound.drops.counts[SPOOFED] == 1 and inbound.drops.counts[FAR_TIME] == 1
    assert inbound.drops.counts[SEQ_JUMP] == 1
    forged = Event(1, 11, 30.0, WORLD_ID, REPORT_FINAL, data={"n_reports": 10**7})
    taken = inbound.report(key, forged, now_s)
    assert taken is not None and taken.data["n_reports"] == 10 + 1 + REPORT_AHEAD_MAX
    real = Event(1, 12, 30.0, WORLD_ID, REPORT_FINAL, data={"n_reports": 12})
    assert inbound.report(key, real, now_s) is real
    assert inbound.drops.counts["implausible"] == 1


def test_the_world_ignores_tokens_of_bad_keys_and_strangers() -> None:
    inbound = WorldInbound((1, 2))
    assert inbound.token(f"rc/{TEAM}/ready/2") == 2
    assert inbound.token(f"rc/{TEAM}/alive/world") is None  # its own: not counted
    assert inbound.token(f"rc/{TEAM}/ready/²") is None
    assert inbound.token(f"rc/{TEAM}/ready/5") is None
    assert inbound.drops.counts[BAD_KEY] == 1 and inbound.drops.counts[SPOOFED] == 1


def test_the_world_takes_a_routers_count_only_as_a_plausible_count() -> None:
    inbound = WorldInbound((1, 2))

    def drops(**data: Any) -> Event:
        return Event(WORLD_ID, 1, 0.0, BROADCAST, ROUTER_DROPS, data=data)

    assert inbound.router_drops(drops(acl_denied=65)) == 65
    assert inbound.router_drops(drops(acl_denied=-1)) is None
    assert inbound.router_drops(drops(acl_denied=ROUTER_DROPS_MAX + 1)) is None
    assert inbound.router_drops(drops(acl_denied=1.5)) is None
    assert inbound.router_drops(drops(other=3)) is None
    assert inbound.router_drops(Event(WORLD_ID, 1, 0.0, BROADCAST, RESULT)) is None
    assert inbound.router_drops(State(1, 1, 0.0, "Lead")) is None
    assert inbound.drops.counts[IMPLAUSIBLE] == 6


# -- the summary's collector -----------------------------------------------------------------


def test_the_collector_drops_reports_it_could_not_read_and_keeps_the_first_of_a_number() -> None:
    collector = Collector()
    real = Event(1, 1, 2.0, 0, REPORT_TRANSITION, data=TRANSITION)
    collector.add("k", real)
    collector.add("k", Event(1, 1, 3.0, 0, REPORT_TRANSITION, data={**TRANSITION, "target": "X"}))
    unreadable = [
        Event(1, 2, 2.0, 0, REPORT_TRANSITION, data={**TRANSITION, "kind": "teleport"}),
        Event(1, 3, 2.0, 0, REPORT_TRANSITION, data={"source": "Follow"}),
        Event(1, 4, 2.0, 0, REPORT_FINAL, data={"n_reports": "many"}),
        Event(1, 5, 2.0, 0, REPORT_FINAL, data={"n_reports": 5, "sent": "x"}),
        Event(1, 6, 2.0, 0, REPORT_SENT_BY_NAME, data={"offer": 1.5}),
    ]
    for event in unreadable:
        collector.add("k", event)
    assert collector.malformed == len(unreadable)
    assert collector.reports[1] == {1: real}  # a later report under a taken number is ignored
    assert [t.target for t in collector.trace({1: "Follow"}).transitions] == ["Lead"]
    final = Event(1, 7, 2.0, 0, REPORT_FINAL, data={"n_reports": 7, "sent": 3, "mode": "Lead"})
    collector.add("k", final)
    assert collector.final(1)["sent"] == 3 and collector.missing(1) == 5


def test_a_steps_transitions_travel_in_one_report_and_come_out_in_order() -> None:
    rows = [("Follow", "Follow", "self", "heard offer"), ("Follow", "Lead", "reallocation", "mu")]
    assert transitions_rows(transitions_data(rows)) == rows
    with pytest.raises(ValueError, match="more than"):
        transitions_data([rows[0]] * (TRANSITIONS_PER_REPORT + 1))
    collector = Collector()
    # Robot 2's report of t=1 comes first, robot 1's two reports of t=1 after; another at t=0.5.
    collector.add("k", Event(2, 1, 1.0, 0, REPORT_TRANSITIONS, data=transitions_data(rows[:1])))
    collector.add("k", Event(1, 2, 1.0, 0, REPORT_TRANSITIONS, data=transitions_data(rows[1:])))
    collector.add("k", Event(1, 1, 1.0, 0, REPORT_TRANSITIONS, data=transitions_data(rows)))
    collector.add("k", Event(1, 3, 0.5, 0, REPORT_TRANSITION, data=TRANSITION))
    got = [(t.t_s, t.robot, t.target, t.reason) for t in collector.trace({}).transitions]
    assert got == [
        (0.5, 1, "Lead", TRANSITION["reason"]),
        (1.0, 1, "Follow", "heard offer"),
        (1.0, 1, "Lead", "mu"),
        (1.0, 1, "Lead", "mu"),
        (1.0, 2, "Follow", "heard offer"),
    ]
    unreadable = [
        {},  # no transition
        {**transitions_data(rows), "kind1": "teleport"},
        {**transitions_data(rows), "extra": "x"},
        {k: v for k, v in transitions_data(rows).items() if k != "reason1"},
        {**transitions_data(rows[:1]), "source0": 3},
    ]
    for i, data in enumerate(unreadable):
        collector.add("k", Event(3, 1 + i, 1.0, 0, REPORT_TRANSITIONS, data=data))
    assert collector.malformed == len(unreadable)


def test_a_latency_histogram_ignores_buckets_named_with_unicode_digits() -> None:
    hist = Histogram.from_data({"b²": 5, "b3": 2, "b٣": 1})
    assert hist.total == 2


# -- the robot shell: results and resend requests ----------------------------------------------


class RecordingBus:
    """A bus that only records what is published (the shell's handlers are called directly)."""

    def __init__(self) -> None:
        self.published: list[tuple[str, Any]] = []

    def publish(self, key: str, msg: Any) -> None:
        self.published.append((key, msg))

    def flush(self) -> None:
        pass


def comm_robot() -> tuple[RobotProcess, RecordingBus, WorldSim]:
    sim = WorldSim(load_scenario(COMM), child_seed(1, "world"))
    engine = TASKS["manipulation"].engines(sim.scenario, RunOptions(seed=1))[1]
    bus = RecordingBus()
    netem = Netem(NetemConfig(LinkFaults()), child_seed(1, "net"))
    proc = RobotProcess(RobotConfig(TEAM, 1, (2,), 1.1, rtf=10.0), engine, bus, netem)
    proc.inbound.ready_wall_s = time.monotonic()
    return proc, bus, sim


def finals(bus: RecordingBus) -> int:
    return sum(1 for _, m in bus.published if getattr(m, "name", "") == REPORT_FINAL)


def test_a_robot_takes_back_a_result_that_a_newer_observation_follows() -> None:
    proc, bus, sim = comm_robot()
    first = sim.observe()[1]
    proc._on_obs(obs_key(TEAM, 1), first)
    assert proc.counters["steps"] == 1
    forged = Event(WORLD_ID, 1, first.t_s, -1, RESULT, data={"end_reason": "completed"})
    proc._on_result(result_key(TEAM), forged)
    assert finals(bus) == 1  # it answered, as it must for the real one
    proc._on_obs(obs_key(TEAM, 1), first)  # the same tick again: stale, not stepped twice
    assert proc.counters["steps"] == 1 and proc.counters["obs_stale"] == 1
    proc._on_obs(obs_key(TEAM, 1), sim.step_to_sense()[1])
    assert proc.counters["steps"] == 2 and proc.inbound.revoked == 1
    assert proc._result is None  # the run goes on


def test_a_robot_resends_reports_only_after_the_result() -> None:
    proc, bus, sim = comm_robot()
    proc._on_obs(obs_key(TEAM, 1), sim.observe()[1])
    ask = Event(WORLD_ID, 2, 0.0, 1, RESEND, data={"s0": 1})
    bus.published.clear()
    proc._on_result(result_key(TEAM), ask)
    assert bus.published == [] and proc.inbound.drops.counts[SPOOFED] == 1
    proc._on_result(result_key(TEAM), Event(WORLD_ID, 1, 0.0, -1, RESULT))
    bus.published.clear()
    proc._on_result(result_key(TEAM), ask)
    assert [m.seq for _, m in bus.published] == [1]
