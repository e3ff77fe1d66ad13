"""Cooperative search and transportation (paper §6) in bench mode, on real physics.

Every run made here goes through `run`, which checks the task's safety properties on the
run's trace (`rolecast.tasks.search.check_safety`) before handing the run to a test.
"""

from __future__ import annotations

import json
import math
import shlex
from functools import cache
from pathlib import Path

import pytest
from typer.testing import CliRunner

from agent.automaton.draw import to_mermaid
from agent.automaton.model import EdgeKind
from agent.tasks import search
from rolecast.cli.app import app
from rolecast.experiments.plots import wilson95
from rolecast.sim.world_run import RunOptions, WorldRun, run_file
from rolecast.tasks.registry import TASKS
from rolecast.tasks.search import SearchBinding, SearchLog, check_safety
from tests.test_automaton import MERMAID_LINE

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios" / "search"
SMALL, PAPER = SCENARIOS / "small.toml", SCENARIOS / "paper.toml"


def repro(path: Path, seed: int, tau: float, loss_p: float) -> str:
    """The command that replays a run."""
    argv = ["rolecast", "run", str(path), "--seed", str(seed), "--tau", str(tau)]
    return shlex.join([*argv, "--loss", str(loss_p)])


@cache
def run(path: Path, seed: int, tau: float = 0.0, loss_p: float = 0.0) -> WorldRun:
    """A seeded run, checked for safety from its trace."""
    result = run_file(path, RunOptions(seed=seed, tau=tau, loss_p=loss_p))
    binding = TASKS["search"]
    assert isinstance(binding, SearchBinding)
    problems = check_safety(binding.log_of(result.world))
    assert problems == [], f"{problems}; reproduce with: {repro(path, seed, tau, loss_p)}"
    assert result.summary["safety_violations"] == []
    return result


@pytest.mark.parametrize("seed", range(1, 11))
def test_small_scenario_completes_at_tau_zero(seed: int) -> None:
    s = run(SMALL, seed).summary
    assert s["completed"], f"{s['end_reason']}; reproduce with: {repro(SMALL, seed, 0.0, 0.0)}"
    assert s["objects_delivered"] == s["objects"] == 5
    assert not s["deadlocked"]
    assert s["unhandled"] == 0  # every message found its handler in every role


@pytest.mark.parametrize("seed", range(1, 4))
def test_recruiting_completes_under_30_percent_loss(seed: int) -> None:
    s = run(SMALL, seed, 0.0, 0.3).summary
    assert s["completed"], f"{s['end_reason']}; reproduce with: {repro(SMALL, seed, 0.0, 0.3)}"
    assert s["messages_lost"] > 0 and s["retransmissions"] > 0
    assert s["reallocations"] > 0


@pytest.mark.parametrize(("seed", "tau", "loss_p"), [(4, 0.3, 0.0), (5, 0.5, 0.2), (6, 0.8, 0.5)])
def test_other_thresholds_and_losses_stay_safe(seed: int, tau: float, loss_p: float) -> None:
    s = run(SMALL, seed, tau, loss_p).summary  # `run` checks the safety properties
    assert s["completed"] or s["deadlocked"]


DEADLOCK_TOML = """
team = "deadlock"
dt_s = 0.05
substeps = 2
sense_every_steps = 4
duration_s_max = 600.0

[arena]
width_m = 20.0
height_m = 20.0

[goal]
min_m = [9.0, 9.0]
max_m = [11.0, 11.0]

[robot_types.xr4000]
drive = "holonomic"
sensing_radius_m = 3.0
{robots}
{objects}
[task]
kind = "search"

[task.params]
tau = 0.9
deadlock_s = 20.0
"""


def _deadlock_scenario(tmp_path: Path) -> Path:
    corners = [(3.0, 3.0), (17.0, 3.0), (3.0, 17.0), (17.0, 17.0)]
    robots = "".join(
        f'\n[[robots]]\nid = {i + 1}\ntype = "xr4000"\npose = [{x + 1.2}, {y}, 0.0]\n'
        for i, (x, y) in enumerate(corners)
    )
    objects = "".join(
        f'\n[[objects]]\nid = {i}\nshape = "disc"\nradius_m = 0.4\nmass_kg = 10.0\n'
        f"k = 2\nv = 1.0\npose = [{x}, {y}, 0.0]\n"
        for i, (x, y) in enumerate(corners)
    )
    path = tmp_path / "deadlock.toml"
    path.write_text(DEADLOCK_TOML.format(robots=robots, objects=objects))
    return path


def test_constructed_deadlock_is_detected_well_before_the_timeout(tmp_path: Path) -> None:
    """Four robots, each alone at its own object that needs two, none willing to move."""
    path = _deadlock_scenario(tmp_path)
    s = run(path, 1).summary
    assert s["end_reason"] == "deadlocked" and s["deadlock_by"] == "supervisor"
    assert s["deadlocked"] and not s["completed"]
    assert s["deadlock_kind"] == "mechanism"  # each robot an AttachLead waiting for another
    assert s["sim_time_s"] < 60.0  # the timeout is 600 s
    waits = s["waiting"]
    assert sorted(waits) == ["0", "1", "2", "3"]
    for obj, wait in waits.items():
        assert wait["k"] == 2 and list(wait["robots"].values()) == ["AttachLead"], (obj, wait)
    assert sorted(r for w in waits.values() for r in w["robots"]) == ["1", "2", "3", "4"]


def test_safety_check_reports_each_kind_of_violation() -> None:
    log = SearchLog(need={0: 2, 1: 2}, value={0: 1.0, 1: 1.0})
    log.roles += [(1.0, r, ("Approach", 0, 9)) for r in (1, 2, 3)]  # three on an object of two
    log.roles.append((1.0, 9, ("AttachLead", 0, 9)))
    log.books.append((1.0, 9, (0, (1,))))  # robots 2 and 3 are not in the leader's books
    log.deliveries += [(50.0, 1), (60.0, 1)]
    log.end_s = 100.0
    problems = check_safety(log)
    assert any("robots on object 0" in p for p in problems)
    assert any("disagree" in p for p in problems)
    assert any("delivered twice" in p for p in problems)
    assert check_safety(SearchLog(need={0: 2}, value={0: 1.0})) == []


def test_same_seed_same_trace() -> None:
    first = run_file(SMALL, RunOptions(seed=3, tau=0.2, loss_p=0.2)).summary
    second = run_file(SMALL, RunOptions(seed=3, tau=0.2, loss_p=0.2)).summary
    assert first["trace_hash"] == second["trace_hash"]
    assert first["trace_hash"] != run(SMALL, 3).summary["trace_hash"]


def test_reallocations_fall_as_tau_rises() -> None:
    low = sum(run(SMALL, seed).summary["reallocations"] for seed in range(1, 6))
    high = sum(run(SMALL, seed, 0.8).summary["reallocations"] for seed in range(1, 6))
    assert low > 2 * high, (low, high)


def test_search_automaton_has_the_five_roles_and_the_papers_reallocations() -> None:
    a = search.build()
    assert TASKS["search"].automaton is search
    for mode in ("Explore", "AttachLead", "Attach", "Approach", "Transport"):
        assert mode in a.modes
    realloc = {(e.source, a.leaf_of(e.target)) for e in a.edges if e.kind is EdgeKind.REALLOCATION}
    assert {
        ("Explore", "Approach"),
        ("Attach", "Approach"),
        ("AttachLead", "Approach"),
        ("Approach", "AttachLead"),
        ("Approach", "Approach"),  # approaching j1, then j2
    } <= realloc
    text = to_mermaid(a)
    assert all(MERMAID_LINE.match(line) for line in text.splitlines())


def test_utility_is_normalised_and_zero_exploring() -> None:
    from agent.tasks.search.flows import utility

    engine = SearchBinding().engines(_small_resolved(), RunOptions())[1]
    view = engine._view  # a view with this run's parameters
    assert math.isclose(utility(view, 5.0, 0, 0.0), 1.0)
    assert utility(view, 1.0, 3, 20.0) < utility(view, 5.0, 0, 2.0) < 1.0
    assert utility(view, 3.0, 1, 1.0) > utility(view, 3.0, 2, 1.0)  # fewer awaited is better


def _small_resolved():  # type: ignore[no-untyped-def]
    from scenarios import load_scenario
    from world.sim import WorldSim

    return WorldSim(load_scenario(SMALL), 1).scenario


def test_run_json_reports_the_task_figures() -> None:
    out = CliRunner().invoke(app, ["run", str(SMALL), "--tau", "0.4", "--seed", "2", "--json"])
    s = json.loads(out.stdout)
    for key in (
        "completed",
        "deadlocked",
        "sim_time_s",
        "objects_delivered",
        "value_delivered",
        "reallocations",
        "messages_sent",
        "seed",
    ):
        assert key in s, key
    assert s["seed"] == 2 and s["tau"] == 0.4


def test_unknown_task_parameter_is_one_line_and_exit_2(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text(SMALL.read_text().replace("tau = 0.0", "tau = 0.0\nspeeed_mps = 1.0"))
    out = CliRunner().invoke(app, ["run", str(bad)])
    assert out.exit_code == 2
    assert "task.params.speeed_mps" in out.stderr and "Traceback" not in out.output


def test_sweep_tau_writes_one_row_per_run_resumably_and_two_plots(tmp_path: Path) -> None:
    args = ["sweep", "tau", str(SMALL), "--taus", "0,0.8", "--runs", "2", "--jobs", "1"]
    first = CliRunner().invoke(app, [*args, "--out", str(tmp_path)])
    assert first.exit_code == 0, first.output
    rows = (tmp_path / "runs.csv").read_text().splitlines()
    assert len(rows) == 1 + 4 and rows[0].startswith("tau,seed,completed,deadlocked")
    for png in ("tau_completion.png", "tau_deadlocks.png"):
        assert (tmp_path / png).read_bytes()[:4] == b"\x89PNG"
    again = CliRunner().invoke(app, [*args, "--out", str(tmp_path)])
    assert again.exit_code == 0
    assert len((tmp_path / "runs.csv").read_text().splitlines()) == 5  # nothing run twice


def test_bench_search_prints_the_real_time_factor() -> None:
    args = ["bench", "search", "--json", "--repeat", "1", "--scenario", str(SMALL)]
    out = CliRunner().invoke(app, args)
    r = json.loads(out.stdout)
    assert r["rtf"] > 1.0 and r["steps_per_s"] > 0 and r["cores"] >= 1


def test_wilson_interval_of_a_proportion() -> None:
    p, low, high = wilson95(50, 100)
    assert p == 0.5 and 0.39 < low < 0.41 and 0.59 < high < 0.61
    assert wilson95(0, 100)[1] == 0.0 and 0.0 < wilson95(0, 100)[2] < 0.04


def test_paper_scenario_places_twenty_robots_and_thirty_objects() -> None:
    from scenarios import load_scenario
    from world.sim import WorldSim

    sc = WorldSim(load_scenario(PAPER), 7).scenario
    assert len(sc.robots) == 20 and len(sc.objects) == 30
    assert {o.k for o in sc.objects} <= {2, 3, 4, 5} and {o.v for o in sc.objects} <= {
        1,
        2,
        3,
        4,
        5,
    }
    assert (sc.arena.width_m, sc.arena.height_m) == (30.0, 30.0)
    assert sc.goal is not None and sc.goal.max_m[0] - sc.goal.min_m[0] == 4.0
    assert all(sc.robot_type(r).diameter_m == 0.30 for r in sc.robots)
