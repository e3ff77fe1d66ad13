"""Team-mode recording: one merged .rrd from real processes over Zenoh on 127.0.0.1, read back
with rerun's own reader; robots that import rerun only when asked; parts flushed on SIGTERM.

Every process a test starts is ended in a finally (``Team.close``, or SIGTERM then SIGKILL to
the launcher and any child it named); every wait is bounded.
"""

from __future__ import annotations

import contextlib
import os
import re
import signal
import subprocess
import sys
import time
import warnings
from collections import Counter
from pathlib import Path

import pytest
from rerun.chunk import RrdReader

from rolecast.recording.recorder import APPLICATION_ID
from rolecast.recording.team import TeamRecording
from rolecast.recording.tools import RecordingError
from rolecast.team.compose import resolved
from rolecast.team.launcher import Team, TeamOptions, run_team
from tests.test_recording import _free_port, read_entities, saving_server

REPO = Path(__file__).resolve().parents[1]
COMM = REPO / "scenarios" / "manipulation" / "comm-failure.toml"  # two robots
RTF = 20.0
TICK_S = 0.1  # comm-failure: dt_s 0.01 x sense_every_steps 10
FROM_WORLD = ("arm", "heading", "sensing", "velocity")
FROM_ROBOT = ("role", "messages", "log")
STATIC = ("/world/arena", "/world/walls", "/world/obstacles/discs", "/world/goal")
IMPORT_LINE = re.compile(r"^import time:\s+\d+ \|\s+\d+ \|\s*(\S+)\s*$")


def quiet(line: str) -> None:
    """Launcher progress is not needed in the tests' output."""


def read(path: Path) -> tuple[list[tuple[str, str]], set[str], Counter[str], Counter[str]]:
    """([(application id, recording id)], static entities, rows, body rows with positions)."""
    stores = [(s.application_id, s.recording_id) for s in RrdReader(path).recordings()]
    return (stores, *read_entities(path))


def test_a_two_robot_team_run_writes_one_merged_recording_of_every_process(
    tmp_path: Path,
) -> None:
    out = tmp_path / "team.rrd"
    said: list[str] = []
    ids = [r.id for r in resolved(COMM, 1).robots]
    opts = TeamOptions(COMM, rtf=RTF, seed=1, timeout_s=60.0, record=out)
    summary = run_team(opts, ids, 600.0, said.append)
    assert summary["completed"], summary["end_reason"]
    assert f"recording: {out}" in said and not [s for s in said if "warning" in s], said
    assert not out.with_name("team.rrd.parts").exists(), "the parts are removed once merged"
    stores, static, rows, frames = read(out)
    assert len(stores) == 1, f"one recording id in every process: {stores}"
    assert stores[0][0] == APPLICATION_ID
    assert set(STATIC) <= static and "/world/objects/0" in rows
    ticks = round(summary["sim_time_s"] / TICK_S)
    for robot in (1, 2):
        assert rows[f"/robots/{robot}/velocity"] == ticks  # the world's half, one per tick
        assert 0 < frames[f"/robots/{robot}/body"] <= ticks  # (not again while at rest)
        for part in FROM_WORLD:  # each tick, or each tick it changed
            assert 0 < rows[f"/robots/{robot}/{part}"] <= ticks, (robot, part)
        for part in FROM_ROBOT:  # the robot process's half
            assert rows[f"/robots/{robot}/{part}"] > 0, (robot, part)
        changes = [c for c in summary["role_changes"] if c[1] == robot]
        assert rows[f"/robots/{robot}/role"] == len(changes) + 1  # the initial role, then each
    assert rows["/robots/1/path"] + rows["/robots/2/path"] > 0, "the leader's plan"


def test_a_team_stopped_by_sigterm_mid_run_still_merges_complete_parts(tmp_path: Path) -> None:
    out = tmp_path / "stopped.rrd"
    ids = [r.id for r in resolved(COMM, 1).robots]
    team = Team(TeamOptions(COMM, rtf=2.0, seed=1, record=out), ids, 600.0, quiet)
    rec = team.recording
    assert rec is not None
    try:
        team.start()
        deadline = time.monotonic() + 30.0
        while not all(p.exists() for p in rec.parts(ids)) or rec.world_part().stat().st_size < 1e5:
            assert not team.poll() and time.monotonic() < deadline, "the run did not get going"
            time.sleep(0.1)
    finally:
        team.close()  # SIGTERM to every child: each flushes its part; then the merge
    codes = {c.name: c.proc.returncode for c in team.supervisor.children}
    assert -signal.SIGKILL not in codes.values(), codes  # each ended on its own SIGTERM
    # A part cut off without its footer makes rerun warn, and warnings are errors here.
    stores, _static, rows, _frames = read(out)
    assert len(stores) == 1
    assert 5 < rows["/robots/1/velocity"] < 400, "stopped mid-run"
    assert rows["/robots/1/role"] > 0 and rows["/robots/2/role"] > 0


def test_parts_are_kept_with_one_warning_when_the_merge_fails(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    def failing(paths: object, out: Path) -> Path:
        raise RecordingError("rerun rrd merge failed: no space left")

    monkeypatch.setattr("rolecast.recording.team.merge", failing)
    rec = TeamRecording(tmp_path / "team.rrd", "run-1")
    rec.prepare([1, 2])
    for part in rec.parts([1, 2]):
        part.write_bytes(b"part")
    said: list[str] = []
    assert rec.finish([1, 2], said.append) is None
    assert len(said) == 1 and said[0].startswith("warning:") and "no space left" in said[0]
    assert str(rec.parts_dir) in said[0]
    assert all(p.exists() for p in rec.parts([1, 2]))


def rerun_imports(*args: str, timeout_s: float = 60.0) -> tuple[Counter[str], str]:
    """Run `rolecast team up COMM ARGS` with -X importtime in every process (the children
    inherit it): (times each module was imported, summed over processes; the stderr)."""
    env = {**os.environ, "PYTHONPROFILEIMPORTTIME": "1"}
    argv = [sys.executable, "-m", "rolecast.cli", "team", "up", str(COMM), "--rtf", str(RTF)]
    proc = subprocess.Popen(
        [*argv, *args], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=env
    )
    err = ""
    try:
        _out, err = proc.communicate(timeout=timeout_s)
    finally:
        err = end(proc, err)
    assert proc.returncode == 0, err[-3000:]
    imported = Counter(m.group(1) for m in map(IMPORT_LINE.match, err.splitlines()) if m)
    return imported, err


def end(proc: subprocess.Popen[str], err: str) -> str:
    """End the launcher if it still runs (SIGTERM: it tears its children down; then SIGKILL),
    and SIGKILL the process group of every child it named; its stderr."""
    for stop in (proc.terminate, proc.kill):
        if proc.poll() is None:
            stop()
            with contextlib.suppress(subprocess.TimeoutExpired):
                err = proc.communicate(timeout=15)[1] or err
    for pid in re.findall(r"^team: started .* \(pid (\d+)\)$", err, re.M):
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(int(pid), signal.SIGKILL)  # each child leads its own process group
    return err


def test_robot_processes_import_rerun_only_when_recording_is_asked(tmp_path: Path) -> None:
    plain, err = rerun_imports()
    assert plain["rolecast.cli.team"] == 4, "the launcher's, the world's and both robots' imports"
    assert not [m for m in plain if m.split(".")[0].startswith("rerun")], err[-2000:]
    recorded, err = rerun_imports("--record", str(tmp_path / "r.rrd"))
    assert recorded["rerun"] == 3, "the world and both robots, not the launcher"
    assert (tmp_path / "r.rrd").exists()


def test_a_team_streams_live_to_a_running_rerun_viewer_from_every_process(
    tmp_path: Path,
) -> None:
    """`team up --rerun-url`: a real rerun server (headless, saving what it receives) gets the
    world's and each robot's half, as one recording."""
    saved = tmp_path / "live.rrd"
    said: list[str] = []
    with saving_server(saved) as url:
        ids = [r.id for r in resolved(COMM, 1).robots]
        opts = TeamOptions(COMM, rtf=RTF, seed=1, timeout_s=60.0, rerun_url=url)
        summary = run_team(opts, ids, 600.0, said.append)
    assert summary["completed"], summary["end_reason"]
    assert not [s for s in said if "warning" in s], said
    with warnings.catch_warnings():  # the server's file has no footer: rerun warns, and reads
        warnings.simplefilter("ignore")
        stores, static, rows, _frames = read(saved)
    assert len({rid for _, rid in stores}) == 1, f"one run in the viewer: {stores}"
    assert set(STATIC) <= static
    ticks = round(summary["sim_time_s"] / TICK_S)
    for robot in (1, 2):
        assert rows[f"/robots/{robot}/velocity"] == ticks  # from the world process
        assert rows[f"/robots/{robot}/role"] > 0  # from the robot's own process


def test_a_team_pointed_at_no_viewer_completes_with_one_warning() -> None:
    url = f"rerun+http://127.0.0.1:{_free_port()}/proxy"
    said: list[str] = []
    ids = [r.id for r in resolved(COMM, 1).robots]
    opts = TeamOptions(COMM, rtf=RTF, seed=1, timeout_s=60.0, rerun_url=url)
    summary = run_team(opts, ids, 600.0, said.append)
    assert summary["completed"], summary["end_reason"]
    warned = [s for s in said if "warning" in s]
    assert len(warned) == 1 and url in warned[0], said
