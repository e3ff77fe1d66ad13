"""The cheap ways a large team's traffic is taken in give what the plain ways give.

A leader's offer reaches every robot; the engine takes it by a self-transition, the links hand
it to every receiver at once. These check, on constructed cases, that what is reused (a
function of the robot's state, a record, the links of a broadcast) is what would be made anew.
"""

from __future__ import annotations

import dataclasses
import gc

import pytest

from agent.automaton import Automaton, Edge, EdgeKind, Mode, Variable, View
from agent.automaton.model import per_state
from agent.engine import RoleEngine, StepResult
from netem.faults import LinkFaults, NetemConfig
from netem.net import Netem
from rolecast.sim.lockstep import Bench
from rolecast.sim.world_run import setup_frozen
from wire.body import Command
from wire.messages import BROADCAST, Event

S = EdgeKind.SELF


def _ping(seq: int, bump: bool = False, t_s: float = 0.0) -> Event:
    return Event(2, seq, t_s, BROADCAST, "ping", data={"bump": bump})


def _counting_engine(read: list[int], calls: list[int]) -> RoleEngine:
    @per_state
    def n_now(view: View) -> int:
        calls.append(1)
        return view.int_var("n")

    def hear(view: View) -> dict[str, int]:
        n = n_now(view)
        read.append(n)
        assert view.msg is not None
        return {"n": n + 1} if view.msg.data["bump"] else {}

    a = Automaton(
        "ping",
        [Mode("A", terminal=True)],
        [Edge("A", "A", S, receive="ping", reset=hear, name="hear")],
        [Variable("n", 0)],
    )
    return RoleEngine(a, 1, [1, 2], state_period_s=None)


def test_a_per_state_value_is_reused_until_the_state_changes() -> None:
    read: list[int] = []
    calls: list[int] = []
    e = _counting_engine(read, calls)
    e.step(0.0, None, [_ping(1), _ping(2), _ping(3, bump=True), _ping(4), _ping(5)])
    assert read == [0, 0, 0, 1, 1]  # the assignment made it read anew
    assert len(calls) == 2
    e.step(0.1, None, [_ping(6)])  # a new step: read anew
    assert read[-1] == 1 and len(calls) == 3
    e.mirror("A", {"n": 7})
    e.step(0.1, None, [_ping(7)])
    assert read[-1] == 7


def test_self_transitions_taken_again_are_recorded_as_the_first() -> None:
    e = _counting_engine([], [])
    first = e.step(0.0, None, [_ping(1), _ping(2), _ping(3)]).transitions
    later = e.step(0.1, None, [_ping(4)]).transitions
    fields = [dataclasses.astuple(t) for t in first]
    assert fields == [(0.0, 1, "A", "A", S, "hear")] * 3
    assert dataclasses.astuple(later[0]) == (0.1, 1, "A", "A", S, "hear")


def test_a_broadcast_reaches_as_many_one_link_at_a_time() -> None:
    faults = LinkFaults(loss_p=0.3, delay_s=0.05, jitter_s=0.02, duplicate_p=0.2)
    config = NetemConfig(per_link={(1, 3): faults, (1, 5): faults})
    many, one = Netem(config, 7), Netem(config, 7)
    receivers = (1, 2, 3, 4, 5)
    for k in range(40):
        now_s = 0.1 * k
        msg = Event(1, k + 1, now_s, BROADCAST, "offer")
        at_once, later = many.receive_many(now_s, msg, receivers)
        copies = [(dst, t_s) for dst in receivers for t_s, _ in one.receive(now_s, dst, msg)]
        assert list(at_once) == [dst for dst, t_s in copies if t_s == now_s]
        assert later == [(dst, t_s) for dst, t_s in copies if t_s != now_s]
    perfect = Netem(NetemConfig(), 7)
    for k in range(3):
        perfect.receive_many(0.0, Event(1, k + 1, 0.0, BROADCAST, "offer"), receivers)
    assert {key: (c.sent, c.delivered) for key, c in perfect.counters().items()} == {
        (1, dst, "event"): (3, 3) for dst in (2, 3, 4, 5)
    }
    assert {key: (c.sent, c.delivered) for key, c in many.counters().items()} == {
        key: (c.sent, c.delivered) for key, c in one.counters().items()
    }


def test_a_perfect_fan_counts_as_its_links_would_without_making_them() -> None:
    """A fault-free broadcast makes no Link; its links' counters appear when asked for, when
    its receivers change, and in the totals, as one link at a time would count them."""
    fans, one = Netem(NetemConfig(), 3), Netem(NetemConfig(), 3)
    everyone, fewer = (1, 2, 3, 4), (1, 3)
    for k in range(5):
        receivers = everyone if k < 3 else fewer
        msg = Event(1, k + 1, 0.1 * k, BROADCAST, "offer")
        fans.receive_many(0.1 * k, msg, receivers)
        for dst in receivers:
            one.receive(0.1 * k, dst, msg)
        if k == 1:
            assert fans._links == {}  # nothing made while the fan only counts
            assert fans.totals() == one.totals()  # totals read the count, still no links
            assert fans._links == {}
    assert fans.totals() == one.totals()
    assert fans.counters() == one.counters()
    assert fans.counters()[(1, 3, "event")].sent == 5


def test_a_fan_with_one_faulty_link_makes_its_links() -> None:
    config = NetemConfig(per_link={(1, 3): LinkFaults(loss_p=0.5)})
    fans, one = Netem(config, 9), Netem(config, 9)
    for k in range(30):
        msg = Event(1, k + 1, 0.1 * k, BROADCAST, "offer")
        at_once, _ = fans.receive_many(0.1 * k, msg, (1, 2, 3))
        copies = [dst for dst in (1, 2, 3) for _ in one.receive(0.1 * k, dst, msg)]
        assert list(at_once) == copies
    assert fans.counters() == one.counters()
    assert 0 < fans.counters()[(1, 3, "event")].dropped < 30


def test_the_bench_hands_a_robot_only_what_it_reads() -> None:
    """A unicast reaches only its robot's inbox (the others' engines would drop it unread),
    yet every copy is carried and counted, and a broadcast reaches everyone."""
    engines = {r: _counting_engine([], []) for r in (1, 2, 3)}
    bench = Bench("t", engines, Netem(NetemConfig(), 1), 0.1)
    to_3 = Event(1, 1, 0.0, 3, "ping", data={"bump": False})
    to_all = Event(1, 2, 0.0, BROADCAST, "ping", data={"bump": False})
    result = StepResult(Command(1, 1, 0.0, (0.0, 0.0, 0.0)), (to_3, to_all), (), ())
    bench._publish(result, 0.0)
    assert bench._inbox == {1: [to_all], 2: [to_all], 3: [to_3, to_all]}
    assert bench.deliveries == 6
    assert bench.netem.totals().delivered == 4  # loopback is not counted by the links


def test_a_run_leaves_the_collector_as_it_found_it() -> None:
    before = gc.get_threshold()
    with setup_frozen():
        assert gc.get_freeze_count() > 0
        assert gc.get_threshold()[0] > before[0]
    assert gc.get_freeze_count() == 0
    assert gc.get_threshold() == before
    with pytest.raises(RuntimeError), setup_frozen():
        raise RuntimeError("a run that fails")
    assert gc.get_freeze_count() == 0
    assert gc.get_threshold() == before
