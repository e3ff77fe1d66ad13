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

from rolecast.perf.team import measure

REPO = Path(__file__).resolve().parents[1]
SECONDS = 5.0
ROBOT_PHASES = ("obs_to_step", "obs_to_cmd")
WORLD_PHASES = ("tick_to_cmd", "tick_to_all")
PEER_PHASES = ("peer_burst", "peer_quiet")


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
