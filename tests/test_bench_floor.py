"""The team benchmark's floor: the pacing loop alone, and bare Zenoh peers as real processes
on 127.0.0.1 (free ports; every peer is ended by the supervisor's teardown, every wait bounded).
"""

from __future__ import annotations

import os

import pytest

from rolecast.perf.floor import Schedule, pacing_floor, zenoh_floor
from rolecast.perf.team import against_floor, report


def test_the_pacing_floor_runs_the_worlds_schedule_and_counts_as_the_world_does() -> None:
    floor = pacing_floor(1.0, Schedule(0.025, 4))
    assert (floor["steps"], floor["ticks"]) == (40, 10)
    assert 0 <= floor["late_steps"] <= floor["steps"]
    assert 0.0 <= floor["overrun_rate"] <= 1.0
    assert floor["lag_max_ms"] >= 0.0


@pytest.mark.timeout(60)
def test_bare_zenoh_peers_hear_each_others_beats_and_report_latency_cpu_and_memory() -> None:
    peers, seconds, period_s = 3, 2.0, 0.1
    floor = zenoh_floor(peers, seconds, period_s, 120, lambda _line: None, beside=Schedule(0.05, 2))
    assert floor["peers"] == peers
    assert (floor["pacing"]["steps"], floor["pacing"]["ticks"]) == (40, 20)
    expected = peers * (peers - 1) * round(seconds / period_s)  # each beat to the others
    # DROP congestion control may lose a beat to a full queue; on an idle loopback, hardly.
    assert 0.9 * expected <= floor["latency_samples"] <= expected
    assert 0.0 < floor["latency_p50_ms"] <= floor["latency_p99_ms"] < 1000.0
    assert floor["cores"] > 0.0 and floor["rss_mb_mean"] > 10.0
    assert not [p for p in os.listdir("/proc") if p.isdigit() and _is_floor_peer(p)]


def test_the_floor_needs_two_peers() -> None:
    with pytest.raises(ValueError, match="at least two peers"):
        zenoh_floor(1, 1.0, 0.1, 64, print)


def test_the_report_puts_the_floor_under_the_teams_figures() -> None:
    team = {
        "scenario": "s.toml",
        "processes": 3,
        "rate_hz": 10.0,
        "wall_s": 5.0,
        "ticks": 50,
        "overrun_rate": 0.02,
        "late_steps": 3,
        "steps": 200,
        "lag_max_ms": 40.0,
        "robot_cpu_share_mean": 0.03,
        "robot_cpu_share_max": 0.04,
        "world_cpu_share": 0.1,
        "team_cores": 0.16,
        "robot_rss_mb_mean": 45.0,
        "robot_rss_mb_max": 46.0,
        "robot_pss_mb_mean": 23.0,
        "world_rss_mb": 90.0,
        "latency_samples": 100,
        "latency_p50_ms": 1.5,
        "latency_p99_ms": 30.0,
        "cores": 2,
        "load_avg_1m": 1.0,
        "meets_targets": dict.fromkeys(
            ("overrun", "latency_p50", "latency_p99", "team_cpu", "robot_rss"), False
        ),
    }
    pacing = {"overrun_rate": 0.015, "late_steps": 9, "steps": 800, "lag_max_ms": 120.0}
    bare = {
        "pacing": {**pacing, "overrun_rate": 0.03},
        "peers": 2,
        "latency_samples": 80,
        "latency_p50_ms": 1.2,
        "latency_p99_ms": 25.0,
        "cores": 0.05,
        "rss_mb_mean": 40.0,
    }
    row = {"samples": 10, "p50_ms": 2.0, "p99_ms": 9.0, "robot_p99_ms_max": 12.0}
    against = against_floor(team, {"pacing": pacing, "zenoh": bare})
    assert against is not None
    assert (against["latency_p50_ratio"], against["latency_p99_ratio"]) == (1.25, 1.2)
    assert against["overrun_points"] == 0.5 and against["meets"]["overrun"]
    assert not against["meets"]["latency_p99"]  # 30 ms: above 10 ms, whatever the ratio
    floor = {"pacing": pacing, "zenoh": bare}
    text = report({**team, "phases": {"obs_to_cmd": row}, "floor": floor, "against_floor": against})
    assert "observation in -> its command published: 2.0 / 9.0 (10; worst robot p99 12.0)" in text
    assert "latency p50 1.25x the bare peers', p99 1.2x" in text
    assert "pacing loop alone on this machine: tick overrun rate 1.50%" in text
    assert "2 bare Zenoh peers at the team's heartbeat rate: latency p50 1.2 ms" in text
    assert "pacing loop beside them: tick overrun rate 3.00%" in text
    assert "floor" not in report(team)
    failed = report({**team, "floor": {"pacing": pacing, "zenoh": {"error": "peers failed"}}})
    assert "floor, bare Zenoh peers: not measured (peers failed)" in failed


def _is_floor_peer(pid: str) -> bool:
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            return b"wire.zenoh_floor" in f.read()
    except OSError:
        return False
