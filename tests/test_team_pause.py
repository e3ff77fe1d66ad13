"""A robot stopped (SIGSTOP) and resumed (SIGCONT) in a real team: never two leaders, and the
run completes once it is back. Real processes on 127.0.0.1, free ports, bounded waits; every
process is ended (and resumed first, as a stopped one ignores SIGTERM) in a finally.

Before leases and the shell's catch-up after a stall, both cases failed on this team and seed:
a paused leader still led when it woke (two_leaders 1), and a paused follower, stepping the
observations queued while it was stopped before its peer's queued States, declared the healthy
leader lost and led beside it (two_leaders 2, one overlap ~97 s of sim time).
"""

from __future__ import annotations

import asyncio
import os
import signal
from collections.abc import AsyncIterator

import pytest
import pytest_asyncio

from rolecast.team.compose import resolved
from rolecast.team.launcher import Team, TeamOptions, endpoint
from tests.test_team import COMM, Observer, quiet, until
from wire.bus import state_key
from wire.team import trace_key
from wire.zenoh_bus import ZenohBus, ZenohSettings, free_port

RTF = 4.0
PAUSE_WALL_S = 5.0  # 20 s of sim time at RTF: far past the 1.1 s heartbeat deadline


@pytest_asyncio.fixture
async def comm_team() -> AsyncIterator[tuple[Team, Observer]]:
    sc = resolved(COMM, 3)
    team = Team(TeamOptions(COMM, rtf=RTF, seed=3), [r.id for r in sc.robots], 300.0, quiet)
    bus: ZenohBus | None = None
    try:
        team.start()
        settings = ZenohSettings(listen=(endpoint(free_port()),), connect=(team.endpoint,))
        bus = await asyncio.wait_for(ZenohBus.open(settings), 15.0)
        watcher = Observer(bus)
        bus.subscribe(state_key(sc.team, "*"), watcher.on_state)
        bus.subscribe(trace_key(sc.team, "*"), watcher.on_trace)
        yield team, watcher
    finally:
        for child in team.robots.values():
            if child.proc.poll() is None:
                os.kill(child.pid, signal.SIGCONT)
        if bus is not None:
            await bus.close()
        team.close()


@pytest.mark.asyncio
@pytest.mark.timeout(180)
@pytest.mark.parametrize("who", ["leader", "follower"])
async def test_a_stopped_robot_leaves_one_leader_and_the_run_completes(
    comm_team: tuple[Team, Observer], who: str
) -> None:
    team, watcher = comm_team
    await until(lambda: watcher.now_s() >= 6.0 and watcher.leader() is not None, 60, "a leader")
    leader = watcher.leader()
    assert leader is not None
    others = [r for r in team.robots if r != leader.sender]
    stopped = leader.sender if who == "leader" else others[0]
    os.kill(team.robots[stopped].pid, signal.SIGSTOP)
    await asyncio.sleep(PAUSE_WALL_S)
    # Its silence was seen while it was stopped.
    assert set(watcher.reports_of(stopped)) == {r for r in team.robots if r != stopped}
    os.kill(team.robots[stopped].pid, signal.SIGCONT)
    await until(team.poll, 120, "the run to end")
    summary = team.result()
    lost = summary["team"]["robots_lost"]
    assert summary["two_leaders"] == 0, (summary["role_changes"], lost)
    assert summary["completed"], (summary["end_reason"], summary["role_changes"])
