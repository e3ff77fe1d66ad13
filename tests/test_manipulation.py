"""Cooperative manipulation in bench mode on real physics: the paper's three scenarios."""

from __future__ import annotations

import json
import shlex
from functools import cache
from pathlib import Path

import pytest
from typer.testing import CliRunner

from agent.automaton.draw import to_mermaid
from agent.tasks import manipulation
from rolecast.cli.app import app
from rolecast.sim.world_run import RunOptions, WorldRun, run_file
from tests.test_automaton import MERMAID_LINE

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios" / "manipulation"
REQUEST, RESIGN, COMM = (
    SCENARIOS / f"{n}.toml" for n in ("leadership-request", "leadership-resign", "comm-failure")
)


@cache
def run(path: Path, seed: int, loss_p: float = 0.0, comm: str | None = None) -> WorldRun:
    return run_file(path, RunOptions(seed=seed, loss_p=loss_p, comm=comm))


def assert_safe(result: WorldRun) -> None:
    s = result.summary
    repro = f"rolecast run {shlex.quote(str(s['task']))} --seed {s['seed']} --loss {s['loss']}"
    assert s["two_leaders"] == 0, f"two leaders at once; {repro}"
    assert s["dropped"] == 0, f"the box was dropped; {repro}"


@pytest.mark.parametrize("path", [REQUEST, RESIGN, COMM], ids=lambda p: p.stem)
@pytest.mark.parametrize("seed", range(1, 21))
def test_each_scenario_completes_at_zero_loss(path: Path, seed: int) -> None:
    result = run(path, seed)
    assert result.summary["completed"], result.summary["end_reason"]
    assert_safe(result)


def test_request_scenario_changes_leader_at_least_three_times() -> None:
    summary = run(REQUEST, 1).summary
    assert summary["leader_changes"] >= 3
    assert summary["messages_by_name"].get("request", 0) >= 3


def test_resign_scenario_backs_up_and_returns_the_lead() -> None:
    result = run(RESIGN, 1)
    leads = [r for _, r, _, dst in result.summary["role_changes"] if dst == "Lead"]
    first = leads[0]
    assert len(leads) >= 3 and first in leads[2:], f"lead was not returned: {leads}"
    backing = [
        (t, v)
        for robot, rows in result.velocities.items()
        for t, v, mode in rows
        if mode == "Lead" and robot != first and v < -0.05
    ]
    assert backing, "the new leader never drove backwards"


@pytest.mark.parametrize("seed", range(1, 201))
def test_never_two_leaders_nor_a_dropped_box_under_loss(seed: int) -> None:
    loss_p = (seed % 10) / 10
    comm = "explicit" if seed % 2 else "implicit"
    result = run(COMM, seed, loss_p, comm)
    assert_safe(result)


@pytest.mark.parametrize("loss_p", [0.0, 0.5, 0.9])
def test_implicit_runs_send_no_role_exchange_messages(loss_p: float) -> None:
    summary = run(COMM, 3, loss_p, "implicit").summary
    assert summary["completed"]
    assert summary["leader_changes"] >= 2
    assert summary["exchange_messages"] == 0
    assert run(COMM, 3, loss_p, "explicit").summary["exchange_messages"] > 0


def test_manipulation_automaton_draws_as_mermaid_with_wait() -> None:
    text = to_mermaid(manipulation.build())
    assert all(MERMAID_LINE.match(line) for line in text.splitlines())
    for mode in ("Dock", "Transport", "Lead", "Follow", "Wait"):
        assert f"{mode} : {mode}" in text or f"state {mode} {{" in text


def test_failing_run_prints_a_command_that_reproduces_it(tmp_path: Path) -> None:
    short = tmp_path / "short.toml"
    short.write_text(COMM.read_text().replace("duration_s_max = 600.0", "duration_s_max = 8.0"))
    runner = CliRunner()
    first = runner.invoke(app, ["run", str(short), "--seed", "5", "--loss", "0.4", "--json"])
    assert first.exit_code == 1
    line = next(ln for ln in first.stderr.splitlines() if "reproduce with:" in ln)
    argv = shlex.split(line.split("reproduce with:", 1)[1])
    again = runner.invoke(app, [*argv[1:], "--json"])
    assert again.exit_code == 1
    assert json.loads(again.stdout)["trace_hash"] == json.loads(first.stdout)["trace_hash"]


def test_bad_scenario_file_is_one_line_per_problem_and_exit_2(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text(
        COMM.read_text()
        .replace("stiffness_npm", "stiffnes")
        .replace("traction_n = 20.0", "traction_n = -1.0")
    )
    out = CliRunner().invoke(app, ["run", str(bad)])
    assert out.exit_code == 2
    lines = out.stderr.strip().splitlines()
    assert any("traction_n" in ln and "must be > 0" in ln for ln in lines), lines
    assert "Traceback" not in out.output


def test_implicit_takeover_waits_for_the_leader_to_say_it_stopped() -> None:
    # Seed 50 at 90% loss once made a follower take the lead on a stall while the leader's
    # broadcasts were lost: a second leader. The takeover must wait for "not Lead" news.
    assert_safe(run(COMM, 50, 0.9, "implicit"))
    # Seed 131: the resigning leader heard nobody take over, then took the lead back on a
    # stall just as the follower did. It must first hear another robot lead and stop.
    assert_safe(run(COMM, 131, 0.9, "implicit"))
