"""Team mode over real Zenoh: separate OS processes on 127.0.0.1, free ports, bounded waits.

Every process a test starts is ended in a finally (``Team.close``: SIGTERM to its process
group, SIGKILL after a bound); every wait has a timeout. The runs use a high real-time factor
(``RTF``) so the file stays within a few minutes on a 2-core machine.
"""

from __future__ import annotations

import asyncio
import math
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections.abc import AsyncIterator, Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest
import pytest_asyncio

from agent.liveness import heartbeat_deadline_s
from netem.faults import DEFAULT_LOSS_KINDS, PEER_KINDS
from rolecast.sim.world_run import RunOptions, run_file
from rolecast.team.compose import resolved
from rolecast.team.launcher import Supervisor, Team, TeamOptions, endpoint, run_team
from tests.children import sigint_as_at_a_terminal
from wire.bus import state_key
from wire.messages import Event, State
from wire.team import REPORT_PEER_LOST, trace_key
from wire.zenoh_bus import ZenohBus, ZenohSettings, free_port

REPO = Path(__file__).resolve().parents[1]
SCENARIOS = REPO / "scenarios" / "manipulation"
COMM = SCENARIOS / "comm-failure.toml"  # two robots
REQUEST = SCENARIOS / "leadership-request.toml"  # four robots
RTF = 20.0
LOSSES = (0.0, 0.3, 0.6)
SWEEP_SEEDS = (1, 2, 3)
SIGMAS = 4.0  # bound on the lossy layer's drop rate: within 4 binomial standard deviations


def quiet(line: str) -> None:
    """Launcher progress is not needed in the tests' output."""


def team_run(
    path: Path,
    *,
    seed: int = 1,
    loss: float = 0.0,
    rtf: float = RTF,
    kinds: tuple[str, ...] = DEFAULT_LOSS_KINDS,
) -> dict[str, Any]:
    sc = resolved(path, seed)
    opts = TeamOptions(path, rtf=rtf, loss=loss, seed=seed, timeout_s=120.0, loss_kinds=kinds)
    return run_team(opts, sorted(r.id for r in sc.robots), sc.duration_s_max, quiet)


def leaders(summary: dict[str, Any]) -> list[int]:
    return [robot for _t, robot, _src, dst in summary["role_changes"] if dst == "Lead"]


def repro(summary: dict[str, Any]) -> str:
    """What went on, and the command that runs the same team again."""
    team = summary["team"]
    seen = {k: team[k] for k in ("robots_lost", "peer_changes", "commands_late", "lag_max_s")}
    command = f"rolecast team up {COMM} --seed {summary['seed']} --loss {summary['loss']}"
    command += f" --loss-kinds {summary['loss_kinds']}"
    return f"{seen}; reproduce with: {command} --rtf {RTF}"


# -- (1) team mode is bench mode on a real network -----------------------------------------


def test_two_robot_run_completes_with_bench_modes_leader_sequence() -> None:
    team = team_run(COMM, seed=1)
    bench = run_file(COMM, RunOptions(seed=1)).summary
    assert team["completed"], f"{team['end_reason']}; {repro(team)}"
    assert team["two_leaders"] == 0 and team["dropped"] == 0, repro(team)
    assert leaders(team) == leaders(bench), repro(team)
    assert team["team"]["reports_missing"] == {}
    if not team["team"]["commands_late"]:
        # Every command made its tick's window: bench mode's run, each role change at the same
        # tick (normally the same trace, hash included; a peer message delayed past the next
        # tick by a stalled machine may shift a change by one tick).
        pairs = list(zip(team["role_changes"], bench["role_changes"], strict=True))
        for (t_team, *change), (t_bench, *expected) in pairs:
            assert change == expected and abs(t_team - t_bench) <= 0.1 + 1e-9, repro(team)


# -- (2) a loss sweep over real processes ---------------------------------------------------


@pytest.mark.timeout(240)
def test_loss_sweep_completes_slows_down_and_drops_at_the_configured_rate() -> None:
    # Every kind lost, so that the drop rate over all the traffic is the configured one.
    runs = {
        loss: [team_run(COMM, seed=s, loss=loss, kinds=PEER_KINDS) for s in SWEEP_SEEDS]
        for loss in LOSSES
    }
    for group in runs.values():
        for s in group:
            assert s["completed"], f"{s['end_reason']}; {repro(s)}"
            assert s["two_leaders"] == 0, repro(s)
    means = [sum(s["sim_time_s"] for s in runs[loss]) / len(runs[loss]) for loss in LOSSES]
    times = {loss: [s["sim_time_s"] for s in group] for loss, group in runs.items()}
    assert means == sorted(means), f"mean completion time fell as loss rose: {times}"
    for loss, group in runs.items():
        sent = sum(s["team"]["net"]["sent"] for s in group)
        dropped = sum(s["team"]["net"]["dropped"] for s in group)
        assert sent > 1000
        bound = SIGMAS * math.sqrt(loss * (1 - loss) / sent)
        assert abs(dropped / sent - loss) <= bound, (loss, dropped, sent, bound)
        assert dropped == sum(s["messages_lost"] for s in group)


# -- (3) a killed and a hung robot ----------------------------------------------------------


@dataclass
class Observer:
    """A Zenoh peer in the test that watches the team's states and peer-loss reports."""

    bus: ZenohBus
    states: dict[int, State] = field(default_factory=dict)
    losses: list[tuple[Event, float]] = field(default_factory=list)  # (report, arrival wall)

    def on_state(self, key: str, msg: Any) -> None:
        if type(msg) is State:
            self.states[msg.sender] = msg

    def on_trace(self, key: str, msg: Any) -> None:
        if type(msg) is Event and msg.name == REPORT_PEER_LOST:
            self.losses.append((msg, time.time()))

    def now_s(self) -> float:
        return max((s.t_s for s in self.states.values()), default=0.0)

    def leader(self) -> State | None:
        leading = [s for s in self.states.values() if s.role == "Lead"]
        return max(leading, key=lambda s: s.term) if leading else None

    def reports_of(self, peer: int) -> dict[int, Event]:
        return {e.sender: e for e, _ in self.losses if e.data.get("peer") == peer}


@pytest_asyncio.fixture
async def request_team() -> AsyncIterator[tuple[Team, Observer]]:
    sc = resolved(REQUEST, 1)
    team = Team(TeamOptions(REQUEST, rtf=4.0, seed=1), [r.id for r in sc.robots], 300.0, quiet)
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
        for child in team.robots.values():  # a stopped process ignores SIGTERM until resumed
            if child.proc.poll() is None:
                os.kill(child.pid, signal.SIGCONT)
        if bus is not None:
            await bus.close()
        team.close()


async def until(done: Callable[[], bool], timeout_s: float, what: str) -> None:
    async def poll() -> None:
        while not done():
            await asyncio.sleep(0.01)

    try:
        await asyncio.wait_for(poll(), timeout_s)
    except TimeoutError:
        raise AssertionError(f"timed out after {timeout_s} s waiting for {what}") from None


@pytest.mark.asyncio
@pytest.mark.timeout(120)
async def test_hung_and_killed_robots_are_reported_and_a_new_leader_takes_over(
    request_team: tuple[Team, Observer],
) -> None:
    team, watcher = request_team
    robots = sorted(team.robots)
    await until(lambda: watcher.now_s() >= 3.0 and watcher.leader() is not None, 60, "a leader")
    first = watcher.leader()
    assert first is not None

    # SIGSTOP: a hung process keeps its token; its silence is seen by the heartbeat deadline.
    hung = max(r for r in robots if r != first.sender)
    os.kill(team.robots[hung].pid, signal.SIGSTOP)
    others = [r for r in robots if r != hung]
    await until(lambda: set(watcher.reports_of(hung)) >= set(others), 20, "the hang reported")
    last_beat_s = watcher.states[hung].t_s  # the last state it sent before it stopped
    deadline_s = heartbeat_deadline_s(0.1, 0.0)
    for robot, report in watcher.reports_of(hung).items():
        assert report.data["reason"] == "heartbeat", robot
        # Within the deadline of its last heartbeat, to the next tick (0.1 s of sim time).
        assert report.t_s - last_beat_s <= deadline_s + 0.1 + 1e-9, (robot, report.t_s)

    # The leader's lease lapsed while the hung robot no longer confirmed it; it leads again
    # once every peer it hears has lost the hung robot too (`agent.engine`: a disputed loss).
    await until(lambda: watcher.leader() is not None, 10, "a leader after the hang")
    leader = watcher.leader()
    assert leader is not None and leader.sender != hung
    os.kill(team.robots[leader.sender].pid, signal.SIGKILL)
    killed_wall = time.time()
    survivors = [r for r in others if r != leader.sender]
    await until(lambda: set(watcher.reports_of(leader.sender)) >= set(survivors), 10, "the kill")
    for robot, report in watcher.reports_of(leader.sender).items():
        assert float(report.data["wall_s"]) - killed_wall <= 2.0, robot

    # The task reacts: the lowest surviving robot leads a new term.
    def new_leader() -> bool:
        s = watcher.leader()
        return s is not None and s.sender in survivors and s.term > leader.term

    await until(new_leader, 10, "a new leader")
    now = watcher.leader()
    assert now is not None and now.sender == min(survivors)

    # End the run: the summary sees one leader at a time (the dead one left at its death).
    os.kill(team.robots[hung].pid, signal.SIGKILL)
    assert team.world is not None
    team.world.proc.send_signal(signal.SIGTERM)
    await until(team.poll, 20, "the world to end")
    summary = team.result()
    assert summary["end_reason"] == "stopped"
    assert summary["two_leaders"] == 0
    assert {int(r) for r in summary["team"]["robots_lost"]} == {hung, leader.sender}


# -- (4) the launcher leaves nothing behind -------------------------------------------------


class Launcher:
    """`rolecast team up` as a real subprocess, its stderr read line by line."""

    def __init__(self, *args: str) -> None:
        argv = [sys.executable, "-m", "rolecast.cli", "team", "up", str(COMM), *args]
        self.proc = subprocess.Popen(
            argv,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            preexec_fn=sigint_as_at_a_terminal,
        )
        self.lines: list[str] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stderr is not None
        for raw in self.proc.stderr:
            self.lines.append(raw.decode(errors="replace").rstrip())

    def wait_for(self, text: str, timeout_s: float = 60.0) -> None:
        deadline = time.monotonic() + timeout_s
        while not any(text in line for line in self.lines):
            assert self.proc.poll() is None, "\n".join(self.lines)
            assert time.monotonic() < deadline, f"no {text!r} in:\n" + "\n".join(self.lines)
            time.sleep(0.02)

    def children(self) -> dict[str, int]:
        found = {}
        for line in self.lines:
            if line.startswith("team: started ") and "(pid " in line:
                name = line.removeprefix("team: started ").split(" (pid ")[0]
                found[name] = int(line.rsplit("(pid ", 1)[1].rstrip(")"))
        return found

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait(timeout=10)
        self._reader.join(timeout=10)  # ends when the last writer (a child, too) is gone
        for pipe in (self.proc.stdout, self.proc.stderr):
            if pipe is not None:
                pipe.close()


def alive(pid: int) -> bool:
    """True if pid is a running (not zombie) process."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except FileNotFoundError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


def wait_gone(pids: list[int], timeout_s: float) -> list[int]:
    deadline = time.monotonic() + timeout_s
    while any(alive(p) for p in pids) and time.monotonic() < deadline:
        time.sleep(0.05)
    return [p for p in pids if alive(p)]


def kill_strays(pids: list[int]) -> None:
    for pid in pids:
        if alive(pid):
            os.kill(pid, signal.SIGKILL)


@pytest.mark.timeout(120)
@pytest.mark.parametrize("fault", ["world crashes", "ctrl-c", "launcher killed"])
def test_the_launcher_leaves_no_process_behind(fault: str) -> None:
    launcher = Launcher("--rtf", "1", "--json")
    pids: list[int] = []
    try:
        launcher.wait_for("sim time starts")
        children = launcher.children()
        pids = list(children.values())
        assert set(children) == {"world", "robot 1", "robot 2"} and all(map(alive, pids))
        if fault == "world crashes":
            os.kill(children["world"], signal.SIGKILL)
        elif fault == "ctrl-c":
            launcher.proc.send_signal(signal.SIGINT)
        else:  # the children notice through PR_SET_PDEATHSIG
            launcher.proc.kill()
        code = launcher.proc.wait(timeout=20)
        assert code != 0
        assert wait_gone(pids, 15) == [], "\n".join(launcher.lines)
        if fault == "world crashes":
            assert any("world exited with code -9" in line for line in launcher.lines)
    finally:
        launcher.kill()
        kill_strays(pids)


def test_a_robot_runs_below_the_world_also_in_its_own_scheduling_group() -> None:
    # A child has a session of its own; with autogroup scheduling its nice value alone would not
    # rank it below the world (see rolecast.team.launcher._lower_priority).
    supervisor = Supervisor(quiet)
    child = supervisor.spawn("sleeper", [sys.executable, "-c", "import time; time.sleep(30)"], 7)
    try:
        assert os.getpriority(os.PRIO_PROCESS, child.pid) == os.getpriority(os.PRIO_PROCESS, 0) + 7
        assert os.getsid(child.pid) == child.pid != os.getsid(0)
        group = Path(f"/proc/{child.pid}/autogroup")
        if group.exists():  # a kernel built with autogroup scheduling
            assert group.read_text().split()[-1] == str(os.getpriority(os.PRIO_PROCESS, child.pid))
    finally:
        supervisor.teardown()
    assert child.proc.poll() is not None


# -- docker compose --------------------------------------------------------------------------


def test_docker_compose_file_is_valid_for_compose_1_29() -> None:
    # scripts/test.sh installs Debian's docker-compose 1.29 (no engine needed) when missing.
    assert shutil.which("docker-compose"), "docker-compose is not installed: see scripts/test.sh"

    def compose(*args: str) -> subprocess.CompletedProcess[str]:
        argv = ["docker-compose", "-f", str(REPO / "docker-compose.yml"), "config", *args]
        return subprocess.run(argv, capture_output=True, text=True, timeout=60, cwd=REPO)

    result = compose("-q")
    assert result.returncode == 0, result.stderr
    services = set(compose("--services").stdout.split())
    assert {"router", "world", "robot1", "robot2"} <= services, services


def test_the_compose_file_is_what_rolecast_compose_writes_and_any_team_gets_one(
    tmp_path: Path,
) -> None:
    """docker-compose.yml is `rolecast compose` of the default scenario (kept in step), and a
    scenario of four robots from outside the project gets four robot services, its directory
    mounted; the image is built by one service only."""
    made = rolecast("compose", str(COMM.relative_to(REPO)), cwd=REPO)
    assert made.returncode == 0, made.stderr
    assert made.stdout == (REPO / "docker-compose.yml").read_text(), "rolecast compose > it"
    four = tmp_path / "four.toml"
    four.write_text((REPO / "scenarios/manipulation/leadership-request.toml").read_text())
    out = tmp_path / "team.yml"
    made = rolecast("compose", str(four), "--out", str(out))
    assert made.returncode == 0 and "robots 1, 2, 3, 4" in made.stdout, made.stderr
    argv = ["docker-compose", "-f", str(out), "config"]
    config = subprocess.run(argv, capture_output=True, text=True, timeout=60, cwd=tmp_path)
    assert config.returncode == 0, config.stderr
    services = set(
        subprocess.run([*argv, "--services"], capture_output=True, text=True).stdout.split()
    )
    assert {"router", "world", "robot1", "robot2", "robot3", "robot4"} <= services
    assert config.stdout.count("build:") == 2  # the router builds the image; the viewer its own
    assert f"{tmp_path}:/scenario:ro" in config.stdout and "/scenario/four.toml" in config.stdout
    bad = rolecast("compose", str(four), "--out", str(tmp_path / "no" / "team.yml"))
    assert bad.returncode == 2 and bad.stderr.startswith("error: --out: cannot write")
    assert len(bad.stderr.strip().splitlines()) == 1


# -- errors a user can cause -------------------------------------------------------------------


def rolecast(
    *args: str, env: dict[str, str] | None = None, cwd: Path | None = None
) -> subprocess.CompletedProcess[str]:
    argv = [sys.executable, "-m", "rolecast.cli", *args]
    return subprocess.run(
        argv, capture_output=True, text=True, timeout=60, env={**os.environ, **(env or {})},
        cwd=cwd,
    )  # fmt: skip


def test_user_errors_are_one_line_and_a_nonzero_exit(tmp_path: Path) -> None:
    bad = tmp_path / "bad.json5"
    bad.write_text("{ mode: 'bogus' }")
    cases = [
        (["robot", "--id", "9", str(COMM)], {}, 2, "--id: robot 9 is not in"),
        (["robot", "--id", "1", str(COMM)], {"ZENOH_CONFIG": str(bad)}, 2, "zenoh config"),
        (["world", str(COMM), "--listen", endpoint(free_port()), "--start-timeout", "1"], {},
         1, "never became ready"),
    ]  # fmt: skip
    for args, env, code, text in cases:
        result = rolecast(*args, env=env)
        assert result.returncode == code, (args, result.stderr)
        errors = [line for line in result.stderr.splitlines() if line.startswith("error:")]
        assert len(errors) == 1 and text in errors[0], result.stderr
        assert "Traceback" not in result.stderr
