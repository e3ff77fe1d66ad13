"""`rolecast bench team`'s per-phase figures, from a real 3-robot team (separate processes, real
Zenoh on 127.0.0.1, free ports; the launcher ends every process it started, every wait is
bounded). No timing is asserted: only that the figures come from real timestamps and that
peer traffic stays out of a tick's critical path.

Two small teams, because the two kinds of peer traffic fall in different phases of a tick: a
search team's heartbeats come from the robot shell, in the quiet part of the tick; a
manipulation team's States come from the engine's step, in the burst.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import pytest

from agent.timeline import CREEP_WALL_S, TickClock, TickPhases
from rolecast.perf.team import measure

REPO = Path(__file__).resolve().parents[1]
SECONDS = 5.0
ROBOT_PHASES = ("obs_to_step", "obs_to_cmd")
WORLD_PHASES = ("tick_to_cmd", "tick_to_all")
PEER_PHASES = ("peer_burst", "peer_quiet")


@pytest.mark.parametrize("rtf", [2.0, None])
def test_the_tick_clock_finds_the_worlds_schedule_under_late_arrivals(rtf: float | None) -> None:
    clock = TickClock(rtf)
    assert not clock.ready and clock.phase(5.0) == 0.0
    start_s, late_s = 1000.0, (0.004, 0.030, 0.001, 0.012, 0.050, 0.002)
    for k, late in enumerate(late_s * 3):  # ticks every 0.2 s of sim time, 0.1 s of wall time
        clock.observed(0.2 * k, start_s + 0.1 * k + late)
    assert clock.ready and clock.tick_wall_s() == pytest.approx(
        0.1, rel=0.3 if rtf is None else 1e-9
    )
    if rtf is not None:  # the earliest arrivals, give or take the creep: not the late ones
        assert start_s + 0.001 <= clock.published_s(0.0) <= start_s + 0.002 + 3 * CREEP_WALL_S
        assert clock.phase(clock.published_s(4.0) + 0.035) == pytest.approx(0.35)
    if rtf is None:
        return
    # A world that fell behind for good is followed, a creep at a time.
    t_s, wall_s = 10.0, start_s + 5.0 + 0.5
    for k in range(400):
        clock.observed(t_s + 0.2 * k, wall_s + 0.1 * k)
    assert clock.published_s(t_s) == pytest.approx(wall_s, abs=0.01)


def test_peer_latency_is_split_by_the_part_of_the_tick_it_was_sent_in() -> None:
    clock = TickClock(2.0)
    for k in range(3):
        clock.observed(0.2 * k, 50.0 + 0.1 * k)
    phases = TickPhases(clock)
    phases.peer(50.2 + 0.01, 0.020)  # 10 % into a tick: the burst
    phases.peer(50.2 + 0.06, 0.002)  # 60 %: the quiet part
    phases.peer(50.2 + 0.09, 0.003)
    phases.stepped(50.2, 50.201, 50.205)
    assert (phases.peer_burst.total, phases.peer_quiet.total) == (1, 2)
    assert phases.obs_to_step.percentile_s(0.5) == pytest.approx(0.001, rel=0.15)
    assert phases.obs_to_cmd.percentile_s(0.5) == pytest.approx(0.005, rel=0.15)


def _three_searchers(tmp: Path) -> Path:
    text = (REPO / "scenarios" / "search" / "small.toml").read_text()
    text = re.sub(r"(?m)^count = 6$", "count = 3", text)
    assert "count = 3" in text
    path = tmp / "search-three.toml"
    path.write_text(text.replace('team = "search-small"', 'team = "search-three"'))
    return path


def _three_carriers(tmp: Path) -> Path:
    text = (REPO / "scenarios" / "manipulation" / "leadership-request.toml").read_text()
    head, robot4 = text.split("[[robots]]   # top", 1)
    rest = robot4.split("\n\n", 1)[1] if "\n\n" in robot4 else ""
    path = tmp / "carry-three.toml"
    path.write_text((head + rest).replace('team = "request"', 'team = "carry-three"'))
    assert path.read_text().count("[[robots]]") == 3
    return path


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, dict[str, Any]]:
    tmp = tmp_path_factory.mktemp("phases")
    quiet = _three_searchers(tmp), _three_carriers(tmp)
    return {path.stem: measure(path, SECONDS, lambda _line: None, floor_s=None) for path in quiet}


@pytest.mark.timeout(240)
def test_every_phase_has_samples_from_real_timestamps(runs: dict[str, dict[str, Any]]) -> None:
    for name, r in runs.items():
        phases = r["phases"]
        steps = 3 * r["ticks"]
        for phase in (*ROBOT_PHASES, *WORLD_PHASES):
            assert phases[phase]["samples"] > 0, (name, phase)
        # A robot's phases count every step it took, the world's every command in time.
        assert phases["obs_to_cmd"]["samples"] == phases["obs_to_step"]["samples"]
        assert 0.9 * steps <= phases["obs_to_cmd"]["samples"] <= steps, name
        assert phases["tick_to_cmd"]["samples"] <= steps
        assert phases["tick_to_all"]["samples"] <= r["ticks"]
        # Each probed message falls in one part of the tick or the other.
        split = sum(phases[p]["samples"] for p in PEER_PHASES)
        assert split == r["latency_samples"] > 0, name
        for phase, row in phases.items():
            if phase != "peer_traffic" and row["samples"]:
                assert 0.0 < row["p50_ms"] <= row["p99_ms"], (name, phase)
                worst = row.get("robot_p99_ms_max")
                assert worst is None or worst >= row["p50_ms"], (name, phase)
    for phase in PEER_PHASES:  # each kind of traffic fills one
        assert max(r["phases"][phase]["samples"] for r in runs.values()) > 0, phase
    # The engine's own States go out in its step: in the burst.
    carriers = runs["carry-three"]["phases"]
    assert carriers["peer_burst"]["samples"] > carriers["peer_quiet"]["samples"]


@pytest.mark.timeout(240)
def test_peer_traffic_is_not_handled_between_an_observation_and_its_command(
    runs: dict[str, dict[str, Any]],
) -> None:
    for name, r in runs.items():
        peer = r["phases"]["peer_traffic"]
        assert peer["peer_in"] > 0, name
        assert peer["peer_in_step"] == 0, name  # nothing drains the bus inside a step
        # Taken in late in the tick, before the next observation comes: at most a few that
        # arrived after that (the first ticks, before a robot knows the world's schedule).
        assert peer["peer_ahead_of_obs"] <= 0.1 * peer["peer_in"], (name, peer)
