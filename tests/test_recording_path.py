"""The leader's path in a recording is the way the leader goes: around the obstacle it passes
(never through it), a new one after each handover, and the way back while it backs up."""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import pytest
from rerun.chunk import RrdReader

from rolecast.recording.recorder import Sinks, recording
from rolecast.recording.scene import within
from rolecast.sim.world_run import RunOptions, run
from scenarios import load_scenario

ROOT = Path(__file__).resolve().parents[1]
COMM = ROOT / "scenarios" / "manipulation" / "comm-failure.toml"
Point = tuple[float, float]


def _paths(rrd: Path) -> dict[str, list[tuple[float, list[Point]]]]:
    """Per robot: (sim time, polyline) of every path logged."""
    out: dict[str, list[tuple[float, list[Point]]]] = {}
    for chunk in RrdReader(rrd).stream():
        if not chunk.entity_path.endswith("/path") or chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        names = batch.schema.names
        if "LineStrips2D:strips" not in names:
            continue  # a clear
        times = batch.column(names.index("sim_time")).to_pylist()
        strips = batch.column(names.index("LineStrips2D:strips")).to_pylist()
        for t, strip in zip(times, strips, strict=True):
            if strip:
                points = [(float(x), float(y)) for x, y in strip[0]]
                out.setdefault(chunk.entity_path, []).append((t.total_seconds(), points))
    return out


def _distance(p: Point, a: Point, b: Point) -> float:
    """Distance from p to segment a-b."""
    dx, dy = b[0] - a[0], b[1] - a[1]
    n = dx * dx + dy * dy
    t = 0.0 if n == 0 else max(0.0, min(1.0, ((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / n))
    return math.dist(p, (a[0] + t * dx, a[1] + t * dy))


def test_the_leaders_path_never_crosses_the_obstacle_and_follows_each_handover(
    tmp_path: Path,
) -> None:
    sc = load_scenario(COMM)
    rrd = tmp_path / "comm.rrd"
    with recording(Sinks(path=rrd), sc) as rec:
        done = run(sc, RunOptions(seed=1), recorder=rec)
    obstacle = sc.obstacles[0]
    center, radius = (obstacle.center_m[0], obstacle.center_m[1]), obstacle.radius_m
    paths = _paths(rrd)
    for entity, logged in paths.items():
        for t_s, path in logged:
            gap = min(_distance(center, a, b) for a, b in itertools.pairwise(path))
            assert gap > radius, f"{entity} at {t_s:.1f} s crosses the obstacle: {path}"
    leads = [c for c in done.summary["role_changes"] if c[3] == "Lead"]
    assert len(leads) == 3  # robot 1, robot 2 (backing up), robot 1 again
    for t_s, robot, _, _ in leads:  # a path from the tick each lead term starts
        times = [t for t, _ in paths[f"/robots/{robot}/path"]]
        assert any(abs(t - t_s) < 0.15 for t in times), (robot, t_s)
    bends = [p for _, p in paths["/robots/1/path"] if len(p) > 2]
    assert bends, "robot 1 passes the obstacle on a detour, not a straight line"


def test_within_cuts_a_path_where_it_leaves_the_disc() -> None:
    path = [(0.0, 0.0), (1.0, 0.0), (1.0, 5.0)]
    cut = within((0.0, 0.0), 2.0, path)
    assert cut[:2] == path[:2] and cut[2] == pytest.approx((1.0, math.sqrt(3.0)))
    assert within((0.0, 0.0), 10.0, path) == path
    assert within((9.0, 9.0), 1.0, path) == [(0.0, 0.0)]
