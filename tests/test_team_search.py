"""The search task in team mode: a robot process SIGKILLed while it leads an object.

Real processes (world and six robots of ``scenarios/search/small.toml``), real Zenoh on
127.0.0.1 with free ports, every wait bounded. A Zenoh peer in the test follows each robot's
task state through its ``task_state`` reports (the world's mirror of it) and its peer-loss
reports, kills a leader that has robots committed to it, and checks that every survivor
knows within 2 s, that the robots committed to it are released, that the object is led
again, and that the run's task trace is safe.
"""

from __future__ import annotations

import asyncio
import os
import signal
import time
from collections.abc import AsyncIterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest
import pytest_asyncio

from agent.tasks.search.flows import COMMITMENTS, LEAD, TRANSPORT
from rolecast.team.compose import resolved
from rolecast.team.launcher import Team, TeamOptions
from tests.test_team import until
from wire.messages import Event
from wire.team import REPORT_PEER_LOST, REPORT_STATE, decode_state, trace_key
from wire.zenoh_bus import ZenohBus, ZenohSettings, free_port

SMALL = Path(__file__).resolve().parents[1] / "scenarios" / "search" / "small.toml"
RTF = 6.0


@dataclass
class Watcher:
    """Each robot's latest mirrored task state and every peer-loss report, as they arrive."""

    roles: dict[int, tuple[int, str, dict[str, Any]]] = field(default_factory=dict)  # seq, ...
    history: list[tuple[int, str, dict[str, Any]]] = field(default_factory=list)
    losses: list[tuple[Event, float]] = field(default_factory=list)

    def on_trace(self, key: str, msg: Any) -> None:
        if type(msg) is not Event:
            return
        if msg.name == REPORT_PEER_LOST:
            self.losses.append((msg, time.time()))
        elif msg.name == REPORT_STATE:
            mode, values = decode_state(msg.data)
            last = self.roles.get(msg.sender)
            if last is None or msg.seq > last[0]:
                self.roles[msg.sender] = (msg.seq, mode, values)
                self.history.append((msg.sender, mode, values))

    def leading_with_team(self) -> tuple[int, int] | None:
        """(leader, object) of a leader with a robot that counts itself committed to it."""
        for robot, (_, mode, v) in sorted(self.roles.items()):
            leads = mode in (LEAD, TRANSPORT) and v.get("leader") == robot
            if leads and v.get("committed") and self.committed_to(robot):
                return robot, int(v["obj"])
        return None

    def committed_to(self, leader: int) -> list[int]:
        return sorted(
            r
            for r, (_, mode, v) in self.roles.items()
            if r != leader and v.get("leader") == leader and mode in (*COMMITMENTS, TRANSPORT)
        )

    def reported(self, peer: int) -> set[int]:
        return {e.sender for e, _ in self.losses if e.data.get("peer") == peer}


@pytest_asyncio.fixture
async def search_team() -> AsyncIterator[tuple[Team, Watcher]]:
    sc = resolved(SMALL, 1)
    ids = [r.id for r in sc.robots]
    team = Team(TeamOptions(SMALL, rtf=RTF, seed=1), ids, sc.duration_s_max, lambda line: None)
    bus: ZenohBus | None = None
    try:
        team.start()
        settings = ZenohSettings(listen=(f"tcp/127.0.0.1:{free_port()}",), connect=(team.endpoint,))
        bus = await asyncio.wait_for(ZenohBus.open(settings), 15.0)
        watcher = Watcher()
        bus.subscribe(trace_key(sc.team, "*"), watcher.on_trace)
        yield team, watcher
    finally:
        if bus is not None:
            await bus.close()
        team.close()


@pytest.mark.asyncio
@pytest.mark.timeout(150)
async def test_a_killed_leader_is_known_its_team_released_and_its_object_led_again(
    search_team: tuple[Team, Watcher],
) -> None:
    team, watcher = search_team
    await until(lambda: watcher.leading_with_team() is not None, 90, "a leader with a team")
    found = watcher.leading_with_team()
    assert found is not None
    leader, obj = found
    followers = watcher.committed_to(leader)
    assert followers
    os.kill(team.robots[leader].pid, signal.SIGKILL)
    killed_wall = time.time()
    seen_before = len(watcher.history)
    survivors = [r for r in team.robots if r != leader]

    await until(lambda: watcher.reported(leader) >= set(survivors), 10, "the kill reported")
    for event, _ in watcher.losses:
        if event.data.get("peer") == leader:
            assert float(event.data["wall_s"]) - killed_wall <= 2.0, event.sender

    # Released: nobody stays committed to (or carrying with) the dead leader...
    await until(lambda: not watcher.committed_to(leader), 10, "its team released")

    # ... and the object is led again, by a survivor, after the death.
    def led_again() -> bool:
        later = watcher.history[seen_before:]
        return any(m == LEAD and v.get("obj") == obj and r != leader for r, m, v in later)

    await until(led_again, 60, f"object {obj} led again")

    assert team.world is not None
    team.world.proc.send_signal(signal.SIGTERM)
    await until(team.poll, 20, "the world to end")
    summary = team.result()
    assert summary["end_reason"] == "stopped"
    assert summary["safety_violations"] == []
    assert {int(r) for r in summary["team"]["robots_lost"]} == {leader}
    print(f"killed leader {leader} of object {obj} (committed: {followers})")
