"""Team mode's sans-IO parts, with explicit times: failure detection, pacing, the latency
histogram, the robot's hold of early messages, and manipulation's reaction to a lost leader."""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import pytest

from agent.automaton.model import EdgeKind
from agent.engine import RoleEngine, Transition
from agent.liveness import Liveness, heartbeat_deadline_s
from agent.process import BEAT_FIRST, BEAT_LAST, HOLD_MAX_S, _beat_at, _due, _slot
from netem.faults import LinkFaults, NetemConfig
from netem.net import Netem
from rolecast.seeds import child_seed
from rolecast.sim.lockstep import Bench
from rolecast.sim.trace import SILENT, Trace, exclusive_overlaps
from rolecast.tasks.base import RunOptions
from rolecast.tasks.registry import binding_for
from rolecast.team.summary import _end_the_silent
from scenarios import load_scenario
from wire.latency import Histogram, upper_edge_s
from wire.messages import Event, State
from world.pacing import Pacer
from world.sim import WorldSim

COMM = Path(__file__).resolve().parents[1] / "scenarios" / "manipulation" / "comm-failure.toml"


def test_the_heartbeat_deadline_grows_with_loss_so_loss_does_not_fake_a_death() -> None:
    assert heartbeat_deadline_s(0.1, 0.0) == pytest.approx(1.1)
    for loss in (0.3, 0.6, 0.9):
        deadline = heartbeat_deadline_s(0.1, loss)
        misses = round(deadline / 0.1) - 1
        assert loss**misses < 1e-6, (loss, deadline)
    assert heartbeat_deadline_s(0.1, 1.0) == math.inf


def test_a_silent_peer_is_lost_once_at_its_deadline_and_back_when_heard() -> None:
    live = Liveness([2, 3], deadline_s=1.0)
    assert live.poll(0.0) == []
    live.heard(2, 0.5)
    live.heard(3, 0.5)
    assert live.poll(1.5) == []  # 1.0 s since: not yet past the deadline
    live.heard(3, 1.4)
    lost = live.poll(1.6)
    assert [(c.peer, c.reason, c.lost) for c in lost] == [(2, "heartbeat", True)]
    assert [c.peer for c in live.poll(5.0)] == [3]  # 2 is reported once, not at every poll
    assert live.poll(5.0) == []
    live.heard(2, 5.0)
    back = live.poll(5.1)
    assert [(c.peer, c.reason, c.lost) for c in back] == [(2, "back", False)]
    assert set(live.lost) == {3}


def test_a_dead_peer_goes_with_its_token_and_stale_messages_do_not_revive_it() -> None:
    live = Liveness([2], deadline_s=1.0)
    live.poll(0.0)
    live.heard(2, 0.1)
    live.token(2, False)
    assert [(c.peer, c.reason) for c in live.poll(0.2)] == [(2, "token")]
    live.heard(2, 0.1)  # sent before it died, delivered after
    assert live.poll(0.3) == [] and live.is_lost(2)
    live.token(2, True)  # restarted
    live.heard(2, 0.4)
    assert [(c.peer, c.reason) for c in live.poll(0.5)] == [(2, "back")]


def test_the_pacer_keeps_absolute_deadlines_and_counts_late_steps() -> None:
    pacer = Pacer(start_s=100.0, dt_s=0.01, rtf=2.0)
    assert pacer.deadline(4) == pytest.approx(100.02)
    assert pacer.wait_s(4, 100.015) == pytest.approx(0.005)
    assert pacer.wait_s(4, 100.03) == 0.0
    assert not pacer.started(1, 100.006)  # 1 ms late: within the 5 ms tolerance
    assert pacer.started(2, 100.02)  # 10 ms late
    assert (pacer.stats.steps, pacer.stats.late) == (2, 1)
    assert pacer.stats.lag_max_s == pytest.approx(0.01)


def test_the_latency_histogram_merges_and_reads_percentiles_from_above() -> None:
    a, b = Histogram(), Histogram()
    for _ in range(99):
        a.add(0.0004)
    b.add(0.015)
    a.merge(Histogram.from_data(b.to_data()))
    assert a.total == 100
    p50, p99, p100 = a.percentile_s(0.5), a.percentile_s(0.99), a.percentile_s(1.0)
    assert p50 is not None and 0.0004 <= p50 <= 0.0004 * 1.15
    assert p99 == p50 and p100 is not None and 0.015 <= p100 <= 0.015 * 1.15
    assert Histogram().percentile_s(0.5) is None
    assert Histogram.from_data({"b999": 3, "x": 1, "b1": -2}).total == 0
    assert upper_edge_s(0) == pytest.approx(50e-6)
    assert len(Histogram.from_data({f"b{i}": 1 for i in range(99)}).to_data()) <= 64


def test_a_message_sent_on_this_tick_waits_for_the_next_step() -> None:
    def state(t_s: float) -> State:
        return State(sender=2, seq=1, t_s=t_s, role="Lead")

    early, now, late, wild = state(0.9), state(1.0), state(1.1), state(1.0 + 2 * HOLD_MAX_S)
    due, held = _due([early, now, late, wild], 1.0)
    assert due == [early, wild] and held == [now, late]


# -- manipulation: a new leader when the leader is lost ----------------------------------------


def _leading_pair() -> tuple[Bench, WorldSim]:
    """The comm-failure team in bench mode, a few ticks in: robot 1 leads, robot 2 follows."""
    opts = RunOptions(seed=1)
    world = WorldSim(load_scenario(COMM), child_seed(1, "world"))
    sc = world.scenario
    engines = binding_for(sc).engines(sc, opts)
    bench = Bench(sc.team, engines, Netem(NetemConfig(LinkFaults()), 1), 0.1)
    obs = world.observe()
    for _ in range(10):
        results = bench.step(obs, now_s=world.t_s)
        obs = world.step_to_sense({r.command.sender: r.command for r in results})
    assert bench.modes() == {1: "Lead", 2: "Follow"}
    return bench, world


def _lost(engine: RoleEngine, peer: int, t_s: float) -> None:
    engine.inject(Event(peer, 1, t_s, engine.robot, "peer_lost", data={"peer": peer}))
    engine.forget_peer(peer)


def test_the_follower_takes_the_lead_with_a_higher_term_when_the_leader_is_lost() -> None:
    bench, world = _leading_pair()
    follower = bench.engines[2]
    term = follower.vars["term"]
    assert isinstance(term, int)
    _lost(follower, 1, world.t_s)
    follower.step(world.t_s + 0.1, world.observe()[2], ())
    assert follower.mode == "Lead" and follower.vars["term"] == term + 1


def test_losing_a_follower_leaves_the_leader_in_place() -> None:
    bench, world = _leading_pair()
    leader = bench.engines[1]
    _lost(leader, 2, world.t_s)
    leader.step(world.t_s + 0.1, world.observe()[1], ())
    assert leader.mode == "Lead"
    assert leader.counters["unhandled"] == 0


def test_a_leader_that_sees_a_higher_term_lead_steps_down() -> None:
    bench, world = _leading_pair()
    leader = bench.engines[1]
    term = leader.vars["term"]
    assert isinstance(term, int)
    rival = State(sender=2, seq=10_000, t_s=world.t_s, role="Lead", term=term + 1)
    leader.step(world.t_s + 0.1, world.observe()[1], (rival,))
    assert leader.mode == "Follow" and leader.vars["term"] == term + 1


def test_a_robot_still_stopped_at_the_end_holds_its_role_only_to_its_lease() -> None:
    def lead(t_s: float, robot: int, source: str) -> Transition:
        return Transition(t_s, robot, source, "Lead", EdgeKind.REALLOCATION, "x")

    # Robot 2 leads, is stopped after its step at 4.7 s and never steps again; robot 1 is
    # elected at 5.9 s, after the stopped one's lease (0.9 s) has run out.
    trace = Trace({1: "Follow", 2: "Follow"}, [lead(0.1, 2, "Follow"), lead(5.9, 1, "Follow")])
    assert len(exclusive_overlaps(trace.initial, trace.transitions, ("Lead",), 23.0)) == 1
    _end_the_silent(trace, {1: 22.9, 2: 4.7}, 0.9, 23.0)
    assert [(t.t_s, t.robot, t.target) for t in trace.transitions if t.target == SILENT] == [
        (4.7 + 0.9, 2, SILENT)
    ]
    assert exclusive_overlaps(trace.initial, trace.transitions, ("Lead",), 23.0) == []
    # A robot that stepped again reports its own lapse: nothing is added for it.
    again = Trace({2: "Follow"}, [lead(0.1, 2, "Follow"), lead(9.0, 2, "Follow")])
    _end_the_silent(again, {2: 4.7}, 0.9, 23.0)
    assert all(t.target != SILENT for t in again.transitions)


@pytest.mark.parametrize("ticks", [1, 2, 3])
def test_a_teams_heartbeats_are_spread_over_every_tick_of_a_period(ticks: int) -> None:
    team = tuple(range(1, 21))
    beats = [_beat_at(_slot(r, tuple(p for p in team if p != r)), ticks) for r in team]
    per_tick = [sorted(phase for tick, phase in beats if tick == k) for k in range(ticks)]
    counts = [len(phases) for phases in per_tick]
    assert sum(counts) == len(team) and max(counts) - min(counts) <= 1
    for phases in per_tick:
        assert all(BEAT_FIRST <= phase < BEAT_LAST for phase in phases)
        gaps = [b - a for a, b in itertools.pairwise(phases)]
        assert min(gaps) >= (BEAT_LAST - BEAT_FIRST) * ticks / len(team) * 0.99  # none together
