"""The tutorial's task (docs/writing-a-task.md): the code it shows is the code that runs, and
the patrol it builds completes, hands the Scout role over by utility and exchange, and never
has two scouts, in bench mode (seeds 1-10, loss 0 and 0.3) and in team mode."""

from __future__ import annotations

import re
from itertools import pairwise
from pathlib import Path
from typing import Any

import pytest
from typer.testing import CliRunner

from agent.automaton.compose import compose
from agent.tasks import patrol
from rolecast.cli.app import app
from rolecast.sim.world_run import RunOptions, run_file
from rolecast.tasks.registry import MODULES, TASKS
from rolecast.team.compose import resolved
from rolecast.team.launcher import Team, TeamOptions

REPO = Path(__file__).resolve().parents[1]
TUTORIAL = REPO / "docs" / "writing-a-task.md"
LOOP = REPO / "scenarios" / "patrol" / "loop.toml"
FILES = (
    "agent/tasks/patrol/__init__.py",
    "agent/tasks/patrol/automaton.py",
    "rolecast/tasks/patrol.py",
    "scenarios/patrol/loop.toml",
    "tests/test_tutorial.py",
)
SEEDS = range(1, 11)
LOSSES = (0.0, 0.3)
MARKED = re.compile(r"^<!-- (file|output): (.+?) -->\n```\w*\n(.*?)^```$", re.M | re.S)


def marked(kind: str) -> dict[str, list[str]]:
    """The tutorial's fenced blocks right after a `<!-- kind: name -->` line, by name."""
    found: dict[str, list[str]] = {}
    for what, name, body in MARKED.findall(TUTORIAL.read_text()):
        if what == kind:
            found.setdefault(name, []).append(body)
    return found


def reproduce(seed: int, loss: float) -> str:
    return f"reproduce with: rolecast run scenarios/patrol/loop.toml --seed {seed} --loss {loss}"


def scout_spans(summary: dict[str, Any]) -> list[tuple[float, float, int]]:
    """(start_s, end_s, robot) of every spell in Scout, from the summary's role changes."""
    spans: list[tuple[float, float, int]] = []
    since: dict[int, float] = {}
    for t_s, robot, source, target in summary["role_changes"]:
        if target == patrol.SCOUT:
            since[robot] = t_s
        elif source == patrol.SCOUT:
            spans.append((since.pop(robot), t_s, robot))
    spans += [(t_s, summary["sim_time_s"], robot) for robot, t_s in since.items()]
    return sorted(spans)


@pytest.fixture(scope="module")
def bench() -> dict[tuple[int, float], dict[str, Any]]:
    """Every seed at every loss rate, run once for the tests below (about 0.6 s a run)."""
    runs = [(seed, loss) for seed in SEEDS for loss in LOSSES]
    return {
        (seed, loss): run_file(LOOP, RunOptions(seed=seed, loss_p=loss)).summary
        for seed, loss in runs
    }


# -- the tutorial is the code -------------------------------------------------------------------


def test_the_tutorial_shows_every_file_as_shipped() -> None:
    blocks = marked("file")
    assert sorted(blocks) == sorted(FILES)
    for name, parts in blocks.items():
        assert "\n".join(parts) == (REPO / name).read_text(), f"{TUTORIAL}: {name} differs"


def test_the_task_is_registered_and_its_scenario_is_valid() -> None:
    assert "rolecast.tasks.patrol" in MODULES
    assert TASKS["patrol"].automaton is patrol
    out = CliRunner().invoke(app, ["scenario", "check", str(LOOP)])
    assert out.exit_code == 0, out.output


def test_automaton_show_draws_it_as_the_tutorial_does() -> None:
    out = CliRunner().invoke(app, ["automaton", "show", "patrol", "--format", "mermaid"])
    assert out.exit_code == 0, out.output
    assert out.stdout.startswith("stateDiagram-v2\n")
    assert "Scout --> Wait : exchange hand_over ?volunteer !offer" in out.stdout
    assert marked("output")["rolecast automaton show patrol"] == [out.stdout]


# -- safety, by construction and in runs --------------------------------------------------------


@pytest.mark.parametrize("lossy", [False, True])
def test_the_product_of_four_patrols_never_has_two_scouts(lossy: bool) -> None:
    a = patrol.build()
    assert a.exclusive_modes() == (patrol.SCOUT,) and TASKS["patrol"].exclusive == (patrol.SCOUT,)
    team = [(a, patrol.SCOUT), *[(a, "Escort")] * 3]  # as the muster leaves them
    product = compose(team, max_states=50_000, lossy=lossy)
    assert not product.truncated and product.conflicts == []
    assert {leaves.count(patrol.SCOUT) for leaves, _ in product.states} == {0, 1}
    assert {leaves.count("Accept") for leaves, _ in product.states} == {0, 1}  # explored


def test_bench_runs_complete_with_one_scout_at_a_time(bench: dict[Any, dict[str, Any]]) -> None:
    for (seed, loss), s in bench.items():
        assert s["completed"] and s["laps"] == 2, f"{s['end_reason']}; {reproduce(seed, loss)}"
        assert s["two_leaders"] == 0, reproduce(seed, loss)
        spans = scout_spans(s)
        for (_, end_s, a), (start_s, _, b) in pairwise(spans):
            assert start_s >= end_s, f"robots {a} and {b} both scout; {reproduce(seed, loss)}"
        held_s = sum(end - start for start, end, _ in spans)
        assert held_s > 0.95 * s["sim_time_s"], reproduce(seed, loss)  # the check has teeth


def test_the_role_changes_hands_by_utility_and_exchange(bench: dict[Any, dict[str, Any]]) -> None:
    for (seed, loss), s in bench.items():
        scouts = [robot for _, _, robot in scout_spans(s)]
        assert s["handovers"] >= 3 and len(scouts) == s["handovers"] + 1, reproduce(seed, loss)
        assert len(set(scouts)) >= 3, reproduce(seed, loss)
        assert s["volunteers"] >= s["handovers"] and s["reallocations"] >= s["handovers"]
        steps = [(src, dst) for _, _, src, dst in s["role_changes"]]
        assert steps.count(("Scout", "Wait")) == steps.count(("Accept", "Scout")) == s["handovers"]


def test_tau_decides_whether_the_role_moves() -> None:
    s = run_file(LOOP, RunOptions(seed=1, tau=5.0)).summary  # no robot is that much better
    assert s["completed"] and s["two_leaders"] == 0
    assert s["volunteers"] == s["handovers"] == 0


def test_same_seed_same_trace(bench: dict[Any, dict[str, Any]]) -> None:
    again = run_file(LOOP, RunOptions(seed=3, loss_p=0.3)).summary
    assert again["trace_hash"] == bench[3, 0.3]["trace_hash"], reproduce(3, 0.3)
    assert len({s["trace_hash"] for s in bench.values()}) == len(bench)


# -- team mode ----------------------------------------------------------------------------------


def test_team_mode_patrols_with_one_scout_at_a_time() -> None:
    """World and robots as processes over Zenoh on 127.0.0.1, at 30% loss; all ended after."""
    ids = sorted(r.id for r in resolved(LOOP, 1).robots)
    opts = TeamOptions(LOOP, rtf=20.0, loss=0.3, seed=1, timeout_s=120.0)
    team = Team(opts, ids, 400.0, lambda line: None)
    try:
        team.start()
        s = team.wait()
    finally:
        team.close()
    assert len(team.supervisor.children) == 1 + len(ids)
    assert all(child.proc.poll() is not None for child in team.supervisor.children)
    again = "reproduce with: rolecast team up scenarios/patrol/loop.toml --seed 1 --loss 0.3"
    assert s["completed"] and s["laps"] == 2, f"{s['end_reason']}; {again} --rtf 20"
    assert s["two_leaders"] == 0 and s["handovers"] >= 3, f"{again} --rtf 20"
    assert s["team"]["reports_missing"] == {} and s["messages_lost"] > 0
