"""The attacks of an open team, replayed by a plain Zenoh session against a real `team up`.

A stranger on the same host joins the team's Zenoh network (its endpoint is on the world's
command line) and publishes forged frames: before the start, ready tokens for every robot;
during the run, a State with seq 2**63 - 1, a ``peer_lost`` event, an observation and a
command stamped 10^6 s, a result (one plausible, one from the future), forged trace reports
and a final report claiming 10^7 reports, and a State on a key whose id is a Unicode digit.
Each must be a counted drop (or, for the plausible result, taken back), and the run must
still complete with never two leaders. One team run, at RTF, on 127.0.0.1 and free ports;
the team is torn down and the session closed in a finally.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from typing import Any

import pytest
import zenoh

from rolecast.team.compose import resolved
from rolecast.team.launcher import Team, TeamOptions, endpoint
from tests.test_team import COMM, quiet
from wire.access import Credentials
from wire.body import Command, Observation
from wire.bus import cmd_key, event_key, obs_key, state_key
from wire.codec import decode, encode
from wire.messages import SEQ_MAX, Event, State
from wire.team import (
    REPORT_FINAL,
    REPORT_TRANSITION,
    RESULT,
    WORLD_ID,
    ready_key,
    result_key,
    trace_key,
)
from wire.zenoh_bus import ZenohSettings, free_port, make_config, secure_endpoints

RTF = 10.0
SEED = 3
POSE = (1.0, 1.0, 0.0)


class Stranger:
    """A plain Zenoh peer that watches the robots' States and publishes forged frames.

    With `credentials` it holds a member's keys (``wire.access``: TLS endpoints, the team's
    rules); `tls` replaces its ``transport/link/tls`` section (a certificate of its own, or
    none), and then it listens nowhere.
    """

    def __init__(
        self,
        team_endpoint: str,
        credentials: Credentials | None = None,
        tls: dict[str, Any] | None = None,
    ) -> None:
        listen = (endpoint(free_port()),) if tls is None else ()
        settings = ZenohSettings(listen=listen, connect=(team_endpoint,))
        if credentials is not None:
            settings = secure_endpoints(settings, credentials)
        config = make_config(settings)
        if tls is not None:
            config.insert_json5("transport/link/tls", json.dumps(tls))
        # Retry the world's endpoint every 50 ms, so the tokens are there before any robot.
        retry = {"period_init_ms": 50, "period_max_ms": 50, "period_increase_factor": 1}
        config.insert_json5("connect/retry", json.dumps(retry))
        self.session = zenoh.open(config)
        self.states: dict[int, State] = {}
        self.t_s = 0.0
        self.entities: list[Any] = []

    def watch(self, team: str) -> None:
        def on_sample(sample: zenoh.Sample) -> None:  # a Zenoh thread: record and return
            msg = decode(sample.payload.to_bytes())
            if type(msg) is State:
                self.states[msg.sender] = msg
                self.t_s = max(self.t_s, msg.t_s)

        self.entities.append(self.session.declare_subscriber(state_key(team, "*"), on_sample))

    def token(self, key: str) -> None:
        self.entities.append(self.session.liveliness().declare_token(key))

    def put(self, key: str, msg: Any) -> None:
        # Block rather than drop when the link's queue is full: every forged frame goes out.
        self.session.put(key, encode(msg), congestion_control=zenoh.CongestionControl.BLOCK)

    def leader(self) -> int | None:
        leads = [s.sender for s in self.states.values() if s.role == "Lead"]
        return leads[0] if len(leads) == 1 else None

    def close(self) -> None:
        for entity in self.entities:
            entity.undeclare()
        self.session.close()


def until(done: Callable[[], bool], timeout_s: float, what: str, team: Team) -> None:
    deadline = time.monotonic() + timeout_s
    while not done():
        assert not team.poll(), f"the run ended before {what}"
        assert time.monotonic() < deadline, f"no {what} within {timeout_s} s"
        time.sleep(0.01)


def run_out(team: Team, timeout_s: float = 120.0) -> dict[str, Any]:
    """Wait (bounded) for a launched team's run to end; its summary."""
    deadline = time.monotonic() + timeout_s
    while not team.poll():
        assert time.monotonic() < deadline, "the run did not end"
        time.sleep(0.05)
    result: dict[str, Any] = team.result()
    return result


def attack(s: Stranger, team: str, leader: int, follower: int) -> None:
    """The issue's frames, in one burst at the current sim time."""
    now = s.t_s
    for _ in range(3):  # the follower claims the lead with a seq no real State can follow
        s.put(state_key(team, follower), State(follower, SEQ_MAX, now, "Lead", term=99))
    lost = {"peer": leader, "reason": "token"}
    s.put(event_key(team, leader), Event(leader, 5, now, follower, "peer_lost", data=lost))
    s.put(obs_key(team, follower), Observation(WORLD_ID, 1, 1e6, follower, POSE, POSE))
    s.put(cmd_key(team, leader), Command(leader, 1, 1e6, (0.3, 0.0, 0.0)))
    end = {"end_reason": "completed", "t_s": now}
    s.put(result_key(team), Event(WORLD_ID, 1, now, -1, RESULT, data=end))  # plausible
    s.put(result_key(team), Event(WORLD_ID, 2, 1e6, -1, RESULT, data=end))
    lead = {"source": "Follow", "target": "Lead", "kind": "exchange", "reason": "forged"}
    for i in range(3):
        s.put(
            trace_key(team, follower), Event(follower, 3 + i, 1e5, 0, REPORT_TRANSITION, data=lead)
        )
    for i in range(2):
        forged = Event(follower, 10**6 + i, now, 0, REPORT_TRANSITION, data=lead)
        s.put(trace_key(team, follower), forged)
    claim = {"n_reports": 10**7}
    s.put(trace_key(team, leader), Event(leader, 3, now, 0, REPORT_FINAL, data=claim))
    s.put(f"rc/{team}/robot/²/state", State(follower, 1, now, "Lead", term=99))


@pytest.mark.timeout(150)
def test_forged_frames_on_an_open_team_are_counted_drops_and_the_run_completes() -> None:
    sc = resolved(COMM, SEED)
    ids = sorted(r.id for r in sc.robots)
    team = Team(TeamOptions(COMM, rtf=RTF, seed=SEED), ids, sc.duration_s_max, quiet)
    stranger: Stranger | None = None
    try:
        team.start()
        stranger = Stranger(team.endpoint)
        for robot in ids:  # a fake robot says every robot is ready
            stranger.token(ready_key(sc.team, robot))
        stranger.watch(sc.team)
        s = stranger
        until(lambda: s.leader() is not None and s.t_s >= 8.0, 60, "leader", team)
        leader = s.leader()
        assert leader is not None
        follower = next(r for r in ids if r != leader)
        attack(s, sc.team, leader, follower)
        summary = run_out(team)
    finally:
        if stranger is not None:
            stranger.close()
        team.close()
    drops = summary["team"]["receive_drops"]
    seen = json.dumps({k: summary[k] for k in ("end_reason", "role_changes")} | {"drops": drops})
    print(seen)
    assert summary["completed"], seen
    assert summary["two_leaders"] == 0, seen
    world, lead, follow = drops["world"], drops[str(leader)], drops[str(follower)]
    assert world["far_time"] == 1 + 3, seen  # the command and three reports from 1e5 s
    assert world["seq_jump"] == 2 and world["implausible"] == 1, seen
    assert lead["seq_jump"] == 3, seen  # the forged States: the real ones went on being taken
    assert follow["spoofed"] >= 1, seen  # the peer_lost event
    assert follow["far_time"] >= 2 and lead["far_time"] >= 1, seen  # observation, result
    for row in (lead, follow):
        assert row["results_revoked"] == 1 and row["bad_key"] >= 1, seen
    # The forged ready tokens start the world once the last robot's liveliness token is up.
    # A robot that was up sooner is ready only a settling time after it sees that token, so its
    # first observations come early; the last one may have been ready before its own token
    # (it saw its peers at once), so only the team's total is certain.
    assert lead["early"] + follow["early"] >= 1, seen
    assert summary["team"]["processes"]["world"]["rss_peak_kb"] < 250_000, seen
    finals = summary["team"]["reports_missing"]
    assert finals == {}, seen  # the clamped claim asked for nothing that was not sent
