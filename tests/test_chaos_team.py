"""Team-mode chaos (`rolecast chaos --team`): the fault schedule drawn from the seed, the cut link
(`--cut A-B@T0:T1`) in the lossy layer and in a real team, and a small real batch end to end.

Real teams run as processes on 127.0.0.1 on free ports, with bounded waits; every process a
test starts is ended in a finally (a stopped one resumed first).
"""

from __future__ import annotations

import asyncio
import contextlib
import csv
import os
import re
import signal
import subprocess
import sys
import time
from collections.abc import AsyncIterator, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest
import pytest_asyncio
from typer.testing import CliRunner

from netem.faults import PEER_KINDS
from netem.net import Netem
from rolecast.chaos import team_faults as tf
from rolecast.chaos.case import bound_s
from rolecast.chaos.team import FAMILIES, TeamCase, draw
from rolecast.cli.app import app
from rolecast.team.compose import Cut, parse_cut, resolved, robot_netem
from rolecast.team.launcher import ROBOT_LISTEN, Team, TeamOptions
from tests.test_team import REQUEST, alive, quiet
from wire.bus import event_key, state_key
from wire.messages import Ack, Event, State
from wire.team import REPORT_PEER_BACK, REPORT_PEER_LOST, trace_key
from wire.zenoh_bus import ZenohBus, ZenohSettings

# -- (a) the fault schedule ------------------------------------------------------------------


def _cases() -> Iterator[TeamCase]:
    for root in (1, 7):
        for i in range(60):
            yield TeamCase(root, i, FAMILIES[i % 2])


def test_team_faults_are_drawn_from_the_seed_and_stay_within_bounds() -> None:
    seen: set[str] = set()
    kinds: dict[str, set[str]] = {f: set() for f in FAMILIES}
    for case in _cases():
        drawn = draw(case)
        assert drawn == draw(case)  # the same seed, the same scenario and faults
        plan, gen = drawn.plan, drawn.gen
        team = range(1, gen.team + 1)
        assert 5.0 <= plan.window_s <= 120.0
        assert tf.atoms(plan), f"{case}: a plan without faults"
        kinds[case.family] |= set(tf.kinds(plan))
        if plan.pause:
            robot, start_s, wall_s = plan.pause
            assert robot in team and 1.0 <= start_s <= plan.window_s
            assert 0.5 <= wall_s <= 6.0
        if plan.kill:
            robot, t_s = plan.kill
            assert case.family == "manipulation" and robot in team
            assert 1.0 <= t_s <= plan.window_s
            assert plan.pause is None or plan.pause[0] != robot
        if plan.cut:
            c = plan.cut
            assert c.a < c.b and c.a in team and c.b in team
            assert 0.0 <= c.start_s <= plan.window_s and 0.5 <= c.end_s - c.start_s <= 10.01
        limit = plan.last_fault_s(case.rtf) + bound_s(gen)
        assert drawn.limit_s == pytest.approx(limit, abs=0.02)
        if plan.pause:  # a pause can last rtf x its wall time in sim time
            assert drawn.limit_s >= plan.pause[1] + case.rtf * plan.pause[2] + bound_s(gen) - 0.02
        seen.add(tf.describe(plan))
    assert len(seen) > 100  # the seed matters
    assert kinds == {"manipulation": {"pause", "kill", "cut"}, "patrol": {"pause", "cut"}}
    # another root seed, another schedule; a dropped fault is gone, the others kept
    assert draw(TeamCase(1, 4, "manipulation")).plan != draw(TeamCase(2, 4, "manipulation")).plan
    full = draw(TeamCase(1, 10, "manipulation")).plan
    assert full.kill and full.cut
    less = draw(TeamCase(1, 10, "manipulation", drop=("kill",))).plan
    assert less.kill is None and less.cut == full.cut
    assert tf.atoms(draw(TeamCase(1, 10, "manipulation", drop=("all",))).plan) == []


@pytest.mark.parametrize(
    "args",
    [
        ["--family", "search"],
        ["--runs", "0"],
        ["--jobs", "2"],
        ["--minutes", "1"],
        ["--rtf", "0"],
        ["--replay", "1:0", "--drop", "loss.state"],
        ["--drop", "pause"],
        ["--replay", "1:0", "--family", "manipulation", "--robots", "40"],
    ],
)
def test_bad_team_arguments_exit_2_with_one_line(args: list[str]) -> None:
    out = CliRunner().invoke(app, ["chaos", "--team", *args])
    assert out.exit_code == 2, out.output
    assert "Traceback" not in out.output and len(out.output.strip().splitlines()) == 1


# -- (b) the cut ----------------------------------------------------------------------------------


def test_parse_cut_reads_the_option_and_rejects_bad_input_in_one_line() -> None:
    assert parse_cut("1-3@5:12.5") == Cut(1, 3, 5.0, 12.5)
    assert parse_cut(" 2-1@0:inf ").end_s == float("inf")
    assert parse_cut(Cut(4, 2, 0.25, 7.0).arg()) == Cut(4, 2, 0.25, 7.0)
    bad_cuts = ("1-2", "1-2@5", "a-b@1:2", "1-2@x:3", "1-1@1:2", "1-2@5:3", "1-2@-1:2", "1-2@nan:3")
    for bad in bad_cuts:
        with pytest.raises(ValueError, match=r"^--cut: ") as err:
            parse_cut(bad)
        assert "\n" not in str(err.value)


def test_a_cut_drops_exactly_the_two_robots_messages_in_its_window() -> None:
    cut = Cut(1, 2, 5.0, 10.0)
    for loss in (0.0, 0.3):
        cut_net = Netem(robot_netem(loss, [cut]), seed=3)
        plain = Netem(robot_netem(loss), seed=3)
        for step in range(150):
            now_s = round(0.1 * step, 1)
            for src in range(1, 5):
                for dst in range(1, 5):
                    for kind in PEER_KINDS:
                        if src == dst:
                            continue
                        got = cut_net.link(src, dst, kind).receive(now_s)
                        expected = plain.link(src, dst, kind).receive(now_s)
                        inside = {src, dst} == {1, 2} and 5.0 <= now_s < 10.0
                        # in the window nothing passes; elsewhere the same seeded fate
                        assert got == ([] if inside else expected), (loss, src, dst, kind, now_s)


@dataclass
class Counter:
    """A Zenoh peer in the test: every robot-to-robot message sent, and the peer reports."""

    sent: list[tuple[int, float]] = field(default_factory=list)  # (sender, t_s)
    reports: list[Event] = field(default_factory=list)

    def on_peer(self, key: str, msg: Any) -> None:
        if type(msg) in (State, Event, Ack):
            self.sent.append((msg.sender, msg.t_s))

    def on_trace(self, key: str, msg: Any) -> None:
        if type(msg) is Event and msg.name in (REPORT_PEER_LOST, REPORT_PEER_BACK):
            self.reports.append(msg)

    def count(self, senders: set[int], start_s: float, end_s: float) -> int:
        return sum(1 for s, t in self.sent if s in senders and start_s <= t < end_s)


CUT = Cut(1, 2, 5.0, 11.0)
TICK_S = 0.1 + 1e-6  # a message is judged at the receiver's step: its sender's tick, or next to it


@pytest_asyncio.fixture
async def cut_team() -> AsyncIterator[tuple[Team, Counter]]:
    sc = resolved(REQUEST, 1)
    opts = TeamOptions(REQUEST, rtf=4.0, seed=1, duration_s=16.0, cuts=(CUT,))
    team = Team(opts, [r.id for r in sc.robots], 16.0, quiet)
    bus: ZenohBus | None = None
    try:
        team.start()
        settings = ZenohSettings(listen=(ROBOT_LISTEN,), connect=(team.endpoint,))
        bus = await asyncio.wait_for(ZenohBus.open(settings), 15.0)
        counter = Counter()
        for key in (state_key(sc.team, "*"), event_key(sc.team, "*")):
            bus.subscribe(key, counter.on_peer)
        bus.subscribe(trace_key(sc.team, "*"), counter.on_trace)
        yield team, counter
    finally:
        if bus is not None:
            await bus.close()
        team.close()


@pytest.mark.asyncio
@pytest.mark.timeout(90)
async def test_a_real_team_drops_only_the_cut_links_messages_and_only_in_the_window(
    cut_team: tuple[Team, Counter],
) -> None:
    team, counter = cut_team
    deadline = time.monotonic() + 60.0
    while not team.poll():
        assert time.monotonic() < deadline, "the run did not end"
        await asyncio.sleep(0.05)
    summary = team.result()
    assert summary["end_reason"] == "time limit"
    # Robots 1 and 2 each receive the other's messages through the cut link, robots 3 and 4
    # everyone's through perfect links: every drop is a message of 1 or 2 in the window.
    pair = {CUT.a, CUT.b}
    surely = counter.count(pair, CUT.start_s + TICK_S, CUT.end_s - TICK_S)
    maybe = counter.count(pair, CUT.start_s - TICK_S, CUT.end_s + TICK_S)
    dropped = summary["team"]["net"]["dropped"]
    assert surely > 100 and surely <= dropped <= maybe, (surely, dropped, maybe)
    assert summary["messages_lost"] == dropped
    # 1 and 2 lost each other (heartbeats, once the deadline passed in the window) and heard
    # each other again after it. (That no other link dropped anything is the count above; a
    # loaded machine may delay another robot's heartbeats past the deadline now and then.)
    pair_reports = [e for e in counter.reports if {e.sender, e.data["peer"]} == pair]
    lost = [e for e in pair_reports if e.name == REPORT_PEER_LOST]
    back = [e for e in pair_reports if e.name == REPORT_PEER_BACK]
    assert {(e.sender, e.data["peer"]) for e in lost} == {(1, 2), (2, 1)}, counter.reports
    assert all(CUT.start_s < e.t_s < CUT.end_s + TICK_S for e in lost), lost
    assert {(e.sender, e.data["peer"]) for e in back} == {(1, 2), (2, 1)}, counter.reports
    assert all(e.t_s >= CUT.end_s - TICK_S for e in back), back


def test_team_up_rejects_a_cut_of_robots_not_in_the_team() -> None:
    out = CliRunner().invoke(app, ["team", "up", str(REQUEST), "--cut", "1-9@1:2"])
    assert out.exit_code == 2 and "--cut: 1-9@1:2: robots must be in" in out.output
    out = CliRunner().invoke(app, ["robot", "--id", "1", str(REQUEST), "--cut", "2-2@1:2"])
    assert out.exit_code == 2 and "from itself" in out.output


# -- (c) a small real batch, end to end -------------------------------------------------------

BATCH_SEED = 38  # two short manipulation runs: a pause; a kill and a cut
PID = re.compile(r"\(pid (\d+)\)")


def _pids_in(out: Path) -> set[int]:
    found = set()
    for log in (out / "team-logs").glob("*.log"):
        found |= {int(p) for p in PID.findall(log.read_text(errors="replace"))}
    return found


def _end(pids: set[int]) -> list[int]:
    """Resume and kill whatever of pids still runs; the pids that did."""
    running = [p for p in sorted(pids) if alive(p)]
    for pid in running:
        for sig in (signal.SIGCONT, signal.SIGKILL):
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, sig)
    return running


@pytest.mark.slow  # real process teams, one after another: in CI's slow set
@pytest.mark.timeout(150)
def test_a_small_team_chaos_batch_runs_end_to_end(tmp_path: Path) -> None:
    argv = [sys.executable, "-m", "rolecast.cli", "chaos", "--team", "--runs", "2"]
    argv += ["--seed", str(BATCH_SEED), "--family", "manipulation", "--rtf", "8"]
    argv += ["--out", str(tmp_path)]
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        stdout, stderr = proc.communicate(timeout=130)
    finally:
        if proc.poll() is None:  # the harness tears its teams down on SIGTERM
            proc.terminate()
            try:
                proc.communicate(timeout=20)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.communicate()
        left = _end(_pids_in(tmp_path))
    assert proc.returncode in (0, 1), stderr[-3000:]
    assert left == [], f"processes left running: {left}"
    with (tmp_path / "team-runs.csv").open(newline="") as fh:
        rows = sorted(csv.DictReader(fh), key=lambda r: int(r["index"]))
    assert [r["index"] for r in rows] == ["0", "1"]
    kinds = set()
    for row in rows:
        assert row["status"] in ("ok", "unsafe", "liveness", "no-fault-fail", "exempt"), row
        assert row["error"] == "" and row["end_reason"] in ("completed", "time limit", "timeout")
        assert row["procs_left"] == "0" and row["trace_hash"], row
        pids = [int(p) for p in row["pids"].split()]
        assert len(pids) == int(row["team"]) + 1  # the world and one process per robot
        assert not any(alive(p) for p in pids)
        assert row["replay"].startswith("rolecast chaos --team --replay 38:")
        kinds |= set(row["fault_kinds"].split(";"))
        assert Path(row["log"]).exists()
    assert kinds == {"pause", "kill", "cut"}
    assert "two-leader overlaps" in stdout and "2 runs in" in stdout
    for row in rows:  # each failure printed with its replay command
        if row["status"] in ("unsafe", "liveness"):
            assert f"reproduce: {row['replay']}" in stdout
    assert (proc.returncode == 1) == any(r["status"] == "unsafe" for r in rows)
