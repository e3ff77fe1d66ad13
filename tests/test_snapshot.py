"""The recordings as a user sees them: rerun's web viewer in headless Chromium, on loopback.

One manipulation run (Fig. 7's handover) and one search run are recorded, served and shot once
for the module; the tests look at what a user needs on screen (the viewer holds the run, the
arena is drawn, the handover's roles show), not at exact pixels.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import psutil
import pytest
from PIL import Image
from rerun.chunk import RrdReader
from typer.testing import CliRunner

from rolecast.cli.app import app
from rolecast.recording.recorder import Sinks, recording
from rolecast.recording.scene import ROBOT_COLORS, ROLE_COLORS
from rolecast.recording.snapshot import Snapshots, browser_problem, snapshot
from rolecast.sim.world_run import RunOptions, run
from scenarios import load_scenario
from tests.children import sigint_as_at_a_terminal

ROOT = Path(__file__).resolve().parents[1]
COMM = ROOT / "scenarios" / "manipulation" / "comm-failure.toml"
SEARCH = ROOT / "scenarios" / "search" / "small.toml"
HANDOVER_S = 4.65  # comm-failure, seed 1: robot 1 waits (4.6 s) while robot 2 accepts (4.7 s)
LATER_S = 20.0  # robot 2 leads, robot 1 follows: no exchange under way
SIZE_PX = (1120, 630)  # smaller than a figure's: software rendering pays per pixel
ARENA_X = 0.6  # the arena is the left 3/5 of the window (the layout's column shares)

pytestmark = pytest.mark.skipif(browser_problem() is not None, reason=str(browser_problem()))


@dataclass(frozen=True)
class Shots:
    rrd: Path
    shots: Snapshots
    end_s: float


@pytest.fixture(scope="module")
def shots(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[str, Shots]]:
    tmp = tmp_path_factory.mktemp("snapshots")
    out: dict[str, Shots] = {}
    for name, scenario, times in (
        ("comm", COMM, (HANDOVER_S, LATER_S)),
        ("search", SEARCH, (40.0,)),
    ):
        rrd = tmp / f"{name}.rrd"
        sc = load_scenario(scenario)
        with recording(Sinks(path=rrd), sc) as rec:
            assert rec is not None
            result = run(sc, RunOptions(seed=1), recorder=rec)
        pngs = [(t, tmp / f"{name}-{t:g}.png") for t in times]
        taken = snapshot(rrd, pngs, size_px=SIZE_PX)
        out[name] = Shots(rrd, taken, float(result.summary["sim_time_s"]))
    yield out


def _pixels(path: Path) -> np.ndarray:
    return np.asarray(Image.open(path).convert("RGB")).astype(np.int16)


def _count(region: np.ndarray, hex_color: str, tol: int = 24) -> int:
    """Pixels of this colour, drawn opaque or as the state timeline draws it (80% on white)."""
    rgb = np.array([int(hex_color[i : i + 2], 16) for i in (1, 3, 5)], dtype=np.int16)
    lane = np.round(0.8 * rgb + 0.2 * 255).astype(np.int16)
    near = [np.abs(region - c).max(axis=2) <= tol for c in (rgb, lane)]
    return int((near[0] | near[1]).sum())


def _arena(img: np.ndarray) -> np.ndarray:
    h, w, _ = img.shape
    return img[60 : h - 40, : int(w * ARENA_X)]


def _panels(img: np.ndarray) -> np.ndarray:
    h, w, _ = img.shape
    return img[40 : h - 40, int(w * ARENA_X) + 10 :]


def _shot(s: Shots, t_s: float) -> np.ndarray:
    return _pixels(next(x.path for x in s.shots.shots if x.t_s == t_s))


def test_the_viewer_holds_the_whole_run_and_goes_to_each_time(shots: dict[str, Shots]) -> None:
    for s in shots.values():
        store = RrdReader(s.rrd).recordings()[0]
        assert s.shots.store_id.endswith(store.recording_id), s.shots.store_id
        assert s.shots.end_s == pytest.approx(s.end_s, abs=0.25)  # the last ticks arrived
        assert s.shots.opened_at_s == 0.0, "a recording opens at its start, paused"
        for shot in s.shots.shots:
            assert shot.cursor_s == pytest.approx(shot.t_s), shot
            assert shot.path.stat().st_size > 10_000


def test_the_arena_is_drawn_with_the_robots_in_their_role_colours(
    shots: dict[str, Shots],
) -> None:
    comm = shots["comm"]
    for t_s in (HANDOVER_S, LATER_S):
        arena = _arena(_shot(comm, t_s))
        assert len(np.unique(arena.reshape(-1, 3), axis=0)) > 50, f"a blank arena at {t_s} s"
    later = _arena(_shot(comm, LATER_S))
    assert _count(later, ROLE_COLORS["Lead"]) > 30 and _count(later, ROLE_COLORS["Follow"]) > 30
    assert _count(later, ROLE_COLORS["Wait"]) < 5, "nobody waits at 20 s"
    search = _arena(_shot(shots["search"], 40.0))
    assert len(np.unique(search.reshape(-1, 3), axis=0)) > 50


def test_at_the_handover_wait_and_accept_show_in_the_arena_and_the_role_lanes(
    shots: dict[str, Shots],
) -> None:
    img = _shot(shots["comm"], HANDOVER_S)
    assert _count(_arena(img), ROLE_COLORS["Wait"]) > 30, "robot 1 is drawn waiting"
    lanes = _panels(img)
    for role in ("Wait", "Accept"):  # each at least MIN_ROLE_SHOWN_S wide, in both lanes
        assert _count(lanes, ROLE_COLORS[role]) > 150, role


def test_every_robot_of_a_search_team_has_its_own_plot_colour(shots: dict[str, Shots]) -> None:
    panels = _panels(_shot(shots["search"], 40.0))
    seen = [c for c in ROBOT_COLORS[:6] if _count(panels, c, tol=40) > 20]
    assert len(seen) == 6, seen


def test_snapshot_names_a_missing_recording_in_one_line(tmp_path: Path) -> None:
    result = CliRunner().invoke(app, ["snapshot", str(tmp_path / "none.rrd"), "--at", "1"])
    assert result.exit_code == 2
    assert result.stderr.strip().count("\n") == 0 and "no such recording" in result.stderr


@pytest.mark.slow  # two more browser starts (about 35 s)
def test_bench_view_opens_the_floor_and_a_recording_and_says_how_much_longer(
    shots: dict[str, Shots],
) -> None:
    rrd = shots["comm"].rrd
    result = CliRunner().invoke(app, ["bench", "view", str(rrd), "--repeat", "1", "--json"])
    assert result.exit_code == 0, result.output
    figures = json.loads(result.stdout)
    row = figures["recordings"][str(rrd)]
    assert figures["floor_load_s"] > 0 and len(figures["floor_runs_s"]) == 1
    over = row["load_s"] - figures["floor_load_s"]
    assert row["load_s"] > 0 and abs(row["over_floor_s"] - over) <= 0.011  # (each rounded)
    missing = CliRunner().invoke(app, ["bench", "view", str(rrd) + ".none"])
    assert missing.exit_code == 2 and "no such recording" in missing.stderr


def test_ctrl_c_ends_the_server_the_browser_and_node(shots: dict[str, Shots]) -> None:
    cmd = [sys.executable, "-m", "rolecast.cli", "snapshot", str(shots["comm"].rrd)]
    out = [*cmd, "--at", "1", "--out", str(shots["comm"].rrd) + ".png"]
    cli = subprocess.Popen(
        out, stderr=subprocess.PIPE, text=True, preexec_fn=sigint_as_at_a_terminal
    )
    me = psutil.Process(cli.pid)
    started: list[psutil.Process] = []
    try:
        while not any("chromium" in p.name() for p in started) and cli.poll() is None:
            time.sleep(0.2)
            started = me.children(recursive=True)
        assert cli.poll() is None, "the command ended before the browser started"
        cli.send_signal(signal.SIGINT)
        _, err = cli.communicate(timeout=30)
    finally:
        cli.kill()
    assert cli.returncode == 130 and err.strip() == "error: snapshot interrupted", err
    alive = [p for p in started if p.is_running() and p.status() != psutil.STATUS_ZOMBIE]
    assert not alive, [p.cmdline()[:2] for p in alive]
