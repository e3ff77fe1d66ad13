"""Recordings: a bench run's .rrd read back with rerun's own reader, viewers that are not there,
streaming to one that is, merging per-process files, flushing on SIGTERM, and replay."""

from __future__ import annotations

import contextlib
import dataclasses
import json
import signal
import socket
import subprocess
import sys
import time
import warnings
from collections import Counter
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path

import pytest
from rerun.chunk import RrdReader
from typer.testing import CliRunner

from agent.engine import StepResult
from rolecast.cli.app import app
from rolecast.recording.recorder import (
    APPLICATION_ID,
    Recorder,
    Sinks,
    merge,
    rerun_binary,
    scene_of,
)
from rolecast.sim.lockstep import Bench
from rolecast.sim.world_run import RunOptions, run
from scenarios import load_scenario
from wire.body import Observation
from world import WorldSim
from world.snapshot import Snapshot

ROOT = Path(__file__).resolve().parents[1]
COMM = ROOT / "scenarios" / "manipulation" / "comm-failure.toml"
TICK_S = 0.1  # comm-failure: dt_s 0.01 x sense_every_steps 10
PER_ROBOT = ("body", "heading", "sensing", "arm", "velocity", "role", "messages", "log")
STATIC = ("/world/arena", "/world/walls", "/world/obstacles/discs", "/world/goal")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def read_entities(path: Path) -> tuple[set[str], Counter[str], Counter[str]]:
    """(static entities, rows per temporal entity, robot frames: body rows with positions)."""
    static: set[str] = set()
    rows: Counter[str] = Counter()
    frames: Counter[str] = Counter()
    for chunk in RrdReader(path).stream():
        if chunk.is_static:
            static.add(chunk.entity_path)
            continue
        rows[chunk.entity_path] += chunk.num_rows
        batch = chunk.to_record_batch()
        for name in batch.schema.names:
            if name.endswith("Points2D:positions"):
                column = batch.column(name)
                frames[chunk.entity_path] += len(column) - column.null_count
    return static, rows, frames


def _ticks(summary: Mapping[str, object]) -> int:
    sim_time_s = summary["sim_time_s"]
    assert isinstance(sim_time_s, float)
    return round(sim_time_s / TICK_S)


RUN_WITHOUT_RECORDING = f"""
import sys
import rolecast.recording.recorder
from rolecast.cli.app import app
from typer.testing import CliRunner
out = CliRunner().invoke(app, ["run", {str(COMM)!r}, "--json"])
print(out.exit_code, "rerun" in sys.modules)
"""


def test_a_run_without_recording_never_imports_rerun() -> None:
    cmd = [sys.executable, "-c", RUN_WITHOUT_RECORDING]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    assert out.stdout.split() == ["0", "False"], out.stderr


def test_bench_run_with_record_writes_an_rrd_with_every_entity_and_a_speed_per_tick(
    tmp_path: Path,
) -> None:
    rrd = tmp_path / "run.rrd"
    out = CliRunner().invoke(
        app, ["run", str(COMM), "--loss", "0.2", "--record", str(rrd), "--json"]
    )
    assert out.exit_code == 0, out.output
    summary = json.loads(out.stdout)
    ticks = _ticks(summary)
    reader = RrdReader(rrd)
    [store] = reader.recordings()
    assert store.application_id == APPLICATION_ID
    assert reader.blueprints(), "the default layout is in the file"
    static, rows, frames = read_entities(rrd)
    assert set(STATIC) <= static
    assert "/world/objects/0" in rows
    for robot in (1, 2):
        for part in PER_ROBOT:
            assert rows[f"/robots/{robot}/{part}"] > 0, (robot, part)
        assert 0 < frames[f"/robots/{robot}/body"] <= ticks  # a robot at rest is not logged
        assert rows[f"/robots/{robot}/velocity"] == ticks
        changes = [c for c in summary["role_changes"] if c[1] == robot]
        assert rows[f"/robots/{robot}/role"] == len(changes) + 1  # the initial role, then each
    assert rows["/robots/1/path"] + rows["/robots/2/path"] > 0, "the leader's plan"
    assert rows["/robots/1/lost"] + rows["/robots/2/lost"] > 0, "losses at 20% loss"
    plain = CliRunner().invoke(app, ["run", str(COMM), "--loss", "0.2", "--json"])
    assert json.loads(plain.stdout)["trace_hash"] == summary["trace_hash"], "recording is passive"


def test_what_did_not_move_is_logged_once_and_what_moved_again(tmp_path: Path) -> None:
    """The viewer shows an entity's latest value: a body or an object at rest is not logged
    again; one that moved is; the speed plot gets every tick."""
    sc = load_scenario(COMM)
    world = WorldSim(sc, 1)
    rrd = tmp_path / "rest.rrd"
    with Recorder(Sinks(path=rrd), scene=scene_of(sc)) as rec:
        still = world.snapshot()
        for t_s in (0.0, 0.1, 0.2):  # three ticks of the same world
            rec.world_frame(dataclasses.replace(still, t_s=t_s))
        moved = world.snapshot()
        first = moved.robots[0]
        robots = (dataclasses.replace(first, pose=(first.pose[0] + 0.1, *first.pose[1:])),)
        rec.world_frame(dataclasses.replace(moved, t_s=0.3, robots=robots + moved.robots[1:]))
    _, rows, frames = read_entities(rrd)
    one, other = (f"/robots/{r.id}" for r in still.robots[:2])
    assert frames[f"{one}/body"] == 2 and rows[f"{one}/heading"] == 2
    assert frames[f"{other}/body"] == 1 and rows[f"{other}/heading"] == 1
    assert rows["/world/objects/0"] == 1 and rows["/world/objects/0/label"] == 1
    assert rows[f"{one}/velocity"] == 4 and rows[f"{other}/velocity"] == 4
    assert rows[f"{one}/arm"] == 0  # never drawn: never cleared


def test_rerun_url_with_nothing_listening_warns_once_and_the_run_completes(tmp_path: Path) -> None:
    url = f"rerun+http://127.0.0.1:{_free_port()}/proxy"
    start = time.monotonic()
    out = CliRunner().invoke(app, ["run", str(COMM), "--rerun-url", url, "--json"])
    elapsed_s = time.monotonic() - start
    assert out.exit_code == 0, out.output
    assert json.loads(out.stdout)["completed"] is True
    warned = [ln for ln in out.stderr.splitlines() if ln.startswith("warning:")]
    assert len(warned) == 1 and url in warned[0], out.stderr
    assert elapsed_s < 8.0, "an unreachable viewer must not stall the run"


def test_view_without_a_display_warns_and_the_run_still_records(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    rrd = tmp_path / "view.rrd"
    out = CliRunner().invoke(app, ["run", str(COMM), "--view", "--record", str(rrd), "--json"])
    assert out.exit_code == 0, out.output
    assert "warning: no display" in out.stderr
    assert rrd.stat().st_size > 10_000


@contextlib.contextmanager
def saving_server(saved: Path) -> Iterator[str]:
    """A headless rerun server on a free port that saves what it receives to `saved`; its URL.
    Ended (after a moment to write) on leaving."""
    binary = rerun_binary()
    assert binary is not None
    port = _free_port()
    server = subprocess.Popen(
        [str(binary), "--port", str(port), "--save", str(saved)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        _wait_listening(port)
        yield f"rerun+http://127.0.0.1:{port}/proxy"
        time.sleep(0.5)  # the server writes what it got
    finally:
        server.terminate()
        server.wait(timeout=10)


def test_rerun_url_streams_to_a_listening_server(tmp_path: Path) -> None:
    saved = tmp_path / "streamed.rrd"
    with saving_server(saved) as url:
        out = CliRunner().invoke(app, ["run", str(COMM), "--rerun-url", url, "--json"])
        assert out.exit_code == 0, out.output
        assert "warning" not in out.stderr
    with warnings.catch_warnings():  # the server's file has no footer: rerun warns, and reads
        warnings.simplefilter("ignore")
        _static, rows, _frames = read_entities(saved)
    assert rows["/robots/1/velocity"] == _ticks(json.loads(out.stdout))


def _wait_listening(port: int, timeout_s: float = 10.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            socket.create_connection(("127.0.0.1", port), timeout=0.2).close()
            return
        except OSError:
            time.sleep(0.1)
    raise AssertionError(f"the rerun server did not listen on {port}")


class _TeamSplit:
    """Feeds a bench run into one recorder per 'process': the world and each robot."""

    def __init__(self, world: Recorder, robots: Mapping[int, Recorder]) -> None:
        self.world, self.robots = world, robots

    def on_tick(
        self,
        snapshot: Snapshot,
        results: Sequence[StepResult],
        bench: Bench,
        obs: Mapping[int, Observation],
    ) -> None:
        self.world.world_frame(snapshot)
        poses = {r.id: (r.pose[0], r.pose[1]) for r in snapshot.robots}
        for (robot, engine), result in zip(bench.engines.items(), results, strict=True):
            self.robots[robot].robot_frame(snapshot.t_s, robot, engine.mode, result.outbox, poses)


@pytest.fixture
def team_files(tmp_path: Path) -> Iterator[dict[str, Path]]:
    sc = load_scenario(COMM)
    paths = {name: tmp_path / f"{name}.rrd" for name in ("world", "robot-1", "robot-2")}
    recs = {
        n: Recorder(Sinks(path=p), recording_id="team-run", scene=scene_of(sc))
        for n, p in paths.items()
    }
    try:
        split = _TeamSplit(recs["world"], {1: recs["robot-1"], 2: recs["robot-2"]})
        run(sc, RunOptions(seed=2, duration_s_max=5.0), recorder=split)
    finally:
        for rec in recs.values():
            rec.close()
    yield paths


def test_merge_joins_per_process_recordings_into_one_run_with_every_robot(
    team_files: dict[str, Path], tmp_path: Path
) -> None:
    robot_only = read_entities(team_files["robot-1"])[1]
    assert "/robots/2/role" not in robot_only and "/robots/1/velocity" not in robot_only
    merged = merge(list(team_files.values()), tmp_path / "team.rrd")
    [store] = RrdReader(merged).recordings()
    assert (store.application_id, store.recording_id) == (APPLICATION_ID, "team-run")
    _static, rows, frames = read_entities(merged)
    for robot in (1, 2):
        assert rows[f"/robots/{robot}/role"] > 0  # from the robot's own process
        assert rows[f"/robots/{robot}/velocity"] == 50  # 5 s of 0.1 s ticks, from the world
        assert frames[f"/robots/{robot}/body"] > 0


SIGTERM_SCRIPT = """
import sys, time
from pathlib import Path
from rolecast.recording.recorder import Sinks, recording
from rolecast.sim.world_run import RunOptions, run
from scenarios import load_scenario

sc = load_scenario(Path(sys.argv[1]))
with recording(Sinks(path=Path(sys.argv[2])), sc) as rec:
    run(sc, RunOptions(seed=1, duration_s_max=3.0), recorder=rec)
    print("ready", flush=True)
    time.sleep(60)
"""


def test_sigterm_flushes_the_recording_into_a_complete_file(tmp_path: Path) -> None:
    rrd = tmp_path / "killed.rrd"
    proc = subprocess.Popen(
        [sys.executable, "-c", SIGTERM_SCRIPT, str(COMM), str(rrd)],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert proc.stdout is not None and proc.stdout.readline().strip() == "ready"
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=20) == -signal.SIGTERM
    finally:
        proc.kill()
        proc.wait(timeout=10)
        if proc.stdout is not None:
            proc.stdout.close()
    # A file cut off without its footer makes rerun warn, and warnings are errors here.
    _static, rows, _frames = read_entities(rrd)
    assert rows["/robots/1/velocity"] == 30


def test_replay_is_identical_for_a_real_run_and_detects_a_changed_trace(tmp_path: Path) -> None:
    runner = CliRunner()
    first = runner.invoke(app, ["run", str(COMM), "--seed", "4", "--loss", "0.3", "--json"])
    summary = json.loads(first.stdout)
    saved = tmp_path / "run.json"
    saved.write_text(first.stdout)
    same = runner.invoke(app, ["replay", str(COMM), "--from", str(saved)])
    assert same.exit_code == 0 and same.stdout.startswith("identical"), same.output
    args = ["replay", str(COMM), "--seed", "4", "--loss", "0.3"]
    by_hash = runner.invoke(app, [*args, "--trace-hash", summary["trace_hash"]])
    assert by_hash.exit_code == 0 and "identical" in by_hash.stdout, by_hash.output
    twice = runner.invoke(app, args)
    assert twice.exit_code == 0 and "identical" in twice.stdout, twice.output
    wrong = runner.invoke(app, [*args, "--trace-hash", "0" * 64])
    assert wrong.exit_code == 1 and "differs: trace hash" in wrong.stderr
    changed = dict(summary, role_changes=[list(c) for c in summary["role_changes"]])
    changed["role_changes"][1][3] = "Wait"
    saved.write_text(json.dumps(changed))
    named = runner.invoke(app, ["replay", str(COMM), "--from", str(saved)])
    assert named.exit_code == 1
    assert "role change #1" in named.stderr and "→ Wait" in named.stderr, named.stderr


def test_view_names_a_missing_file_or_a_missing_display_in_one_line(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    missing = CliRunner().invoke(app, ["view", str(tmp_path / "none.rrd")])
    assert missing.exit_code == 2 and "no such recording" in missing.stderr
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    rrd = tmp_path / "x.rrd"
    rrd.write_bytes(b"")
    headless = CliRunner().invoke(app, ["view", str(rrd)])
    assert headless.exit_code == 1
    assert headless.stderr.count("\n") == 1 and "no display" in headless.stderr


def _scalars(path: Path, entity: str) -> list[float]:
    values: list[float] = []
    for chunk in RrdReader(path).stream():
        if chunk.entity_path != entity or chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        for name in batch.schema.names:
            if name.endswith("Scalars:scalars"):
                for cell in batch.column(name).to_pylist():
                    values.extend(cell or [])
    return values


def test_search_recording_has_every_robots_utility_as_the_task_computes_it(
    tmp_path: Path,
) -> None:
    """The binding's utility hook: μ per robot per tick, in [0, 1], 1 while carrying."""
    from rolecast.recording.recorder import recording

    rrd = tmp_path / "search.rrd"
    sc = load_scenario(ROOT / "scenarios" / "search" / "small.toml")
    with recording(Sinks(path=rrd), sc) as rec:
        done = run(sc, RunOptions(seed=2, duration_s_max=60.0), recorder=rec)
    ticks = round(done.summary["sim_time_s"] / (sc.dt_s * sc.sense_every_steps))
    carried = set()
    for robot in done.bench.engines:
        mu = _scalars(rrd, f"/robots/{robot}/utility")
        assert len(mu) == ticks, robot
        assert all(0.0 <= m <= 1.0 for m in mu), robot
        if max(mu) == 1.0:
            carried.add(robot)
        assert len(set(mu)) > 1, f"robot {robot}: utility never changed"
    assert carried, "some robot carried an object (μ = 1 in Transport) within 60 s"
