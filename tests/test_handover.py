"""The explicit hand-over's two protocols (manipulation ``handover``): "confirm", the default
(offer, accept, confirm; a request before the offer), and "pass", the paper's §5.1 (the leader
"sends another message passing the leadership": one ``grant``, acknowledged).

Counted from the robots' sent messages on the paper's scenarios, and checked where a grant can
go wrong: a grant that reaches its heir after the heir was counted lost."""

from __future__ import annotations

from pathlib import Path
from random import Random
from typing import Any

import pytest

from agent.automaton.model import View
from agent.tasks import manipulation
from agent.tasks.manipulation.automaton import _granted
from agent.tasks.manipulation.flows import FOLLOW, LEAD, WAIT
from rolecast.sim.world_run import RunOptions, WorldRun, run
from scenarios import load_scenario
from wire.messages import Event, State

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios" / "manipulation"
EXCHANGE = {"request", "offer", "accept", "pass", "confirm", "decline", "grant"}


def _run(name: str, handover: str, seed: int = 1, **faults: Any) -> WorldRun:
    sc = load_scenario(SCENARIOS / f"{name}.toml")
    return run(sc, RunOptions(seed=seed, params={"handover": handover}), **faults)


def _sent(wr: WorldRun) -> dict[str, int]:
    sent: dict[str, int] = {}
    for engine in wr.bench.engines.values():
        for name, n in engine.sent_by_name.items():
            if name in EXCHANGE:
                sent[name] = sent.get(name, 0) + n
    return sent


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_passing_hands_the_lead_over_with_a_request_and_one_grant(seed: int) -> None:
    """leadership-request (Fig. 5): three requests, each answered by a grant, and three
    returns, each one grant: 2 messages for a requested hand-over (4 when confirmed: request,
    offer, accept, confirm), 1 for a return (3)."""
    passed = _run("leadership-request", "pass", seed)
    confirmed = _run("leadership-request", "confirm", seed)
    for wr in (passed, confirmed):
        assert wr.summary["completed"] and wr.summary["two_leaders"] == 0
        assert wr.summary["leader_changes"] == 6
    assert _sent(passed) == {"request": 3, "grant": 6}
    assert _sent(confirmed) == {"request": 3, "offer": 6, "accept": 6, "confirm": 6}


def test_a_pass_hand_over_names_the_robot_a_resignation_would_confirm() -> None:
    """leadership-resign (Fig. 6): the leader grants the lead to the robot furthest back, the
    one that accepts when it is offered to all; the same robots lead in the same order."""
    passed, confirmed = _run("leadership-resign", "pass"), _run("leadership-resign", "confirm")
    leaders = [
        [c[1] for c in wr.summary["role_changes"] if c[3] == LEAD] for wr in (passed, confirmed)
    ]
    assert leaders[0] == leaders[1] and len(leaders[0]) == 3
    assert _sent(passed) == {"grant": 2}
    assert _sent(confirmed)["offer"] == 4  # resign: to all three; return: to one


@pytest.mark.parametrize("until_s", [15.8, 19.3])
def test_a_grant_that_reaches_its_heir_after_the_heir_was_lost_is_refused(until_s: float) -> None:
    """leadership-request: robot 1 grants the lead to robot 2, which requested it and is then
    paused, before the grant arrives and for longer than the failure detector's deadline.
    Robot 1 counts it lost and leads again, with the term it granted; when robot 2 wakes, the
    retransmitted grant finds that term taken and is refused, and robot 2 asks again. (Led
    back with its old term, robot 1 had robot 2 lead beside it, in 9 of 27 such pauses: a
    grant is the lead itself, and only terms tell a stale one.)"""
    wr = _run("leadership-request", "pass", pause={2: (13.3, until_s)})
    assert wr.summary["completed"] and wr.summary["two_leaders"] == 0
    trace = wr.bench.trace.transitions
    back = [t for t in trace if t.reason == "taker_lost"]
    assert [(t.robot, t.target) for t in back] == [(1, LEAD)]
    refused = [t for t in trace if t.reason == "granted_too_late"]
    assert [t.robot for t in refused] == [2] and refused[0].t_s >= until_s
    taken = [t for t in trace if t.reason == "take_grant" and t.robot == 2]
    assert taken and taken[0].t_s > refused[0].t_s  # its next request was granted


def _heir(peers: dict[int, State], term: int = 1) -> View:
    view = View(4, {"comm": "explicit", "handover": "pass", "team": [1, 2, 3, 4]}, Random(0))
    variables = {v.name: v.initial for v in manipulation.build().variables.values()}
    view.vars = {**variables, "term": term}
    view.peers = peers
    return view


def test_a_grant_is_taken_only_when_its_term_is_newer_than_any_known() -> None:
    grant = Event(1, 7, 5.0, 4, "grant", 2, {"reason": "resign"})
    view = _heir({1: State(1, 9, 4.9, WAIT, 1), 2: State(2, 9, 4.9, FOLLOW, 1)})
    view.msg = grant
    assert _granted(view)  # the sender waits on it, its old Lead state would not matter
    view.peers = {**view.peers, 1: State(1, 12, 6.0, LEAD, 2)}  # it took the term back
    assert not _granted(view)
    view.peers = {1: State(1, 9, 4.9, WAIT, 1), 2: State(2, 9, 5.1, LEAD, 2)}  # elected meanwhile
    assert not _granted(view)
    mine = _heir({1: State(1, 9, 4.9, WAIT, 1)}, term=2)  # this robot already holds the term
    mine.msg = grant
    assert not _granted(mine)
