"""The simulation-testing harness (`rolecast chaos`): generated scenarios, fault plans, pauses,
determinism, a planted unsafe handover found, replayed and shrunk, and a fixed-seed batch.

The fixed-seed batch asserts safety only: liveness figures are the command's, not a test's.
"""

from __future__ import annotations

import csv
import shlex
import sys
import types
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import replace
from pathlib import Path

import pytest
from typer.testing import CliRunner

from agent.automaton import Automaton, EdgeKind
from agent.engine import StepResult
from agent.tasks import patrol
from agent.tasks.patrol import automaton as patrol_automaton
from netem.faults import PEER_KINDS, LinkFaults, NetemConfig
from rolecast.chaos import faults as fl
from rolecast.chaos.batch import Job, jobs_for, run_batch, run_job
from rolecast.chaos.case import Case, draw, run_case
from rolecast.chaos.generate import FAMILIES, generate, toml_text
from rolecast.chaos.shrink import shrink
from rolecast.cli.app import app
from rolecast.experiments.sweep import LocalPool
from rolecast.sim.lockstep import Bench
from rolecast.sim.world_run import SHELL_HEARTBEAT_PERIOD_S, run, run_file
from rolecast.tasks import registry
from rolecast.tasks.base import RunOptions
from rolecast.tasks.patrol import PatrolBinding
from scenarios import load_scenario
from wire.body import Observation
from world.snapshot import Snapshot

ROOT = Path(__file__).resolve().parents[1]
LOOP = ROOT / "scenarios" / "patrol" / "loop.toml"
COMM = ROOT / "scenarios" / "manipulation" / "comm-failure.toml"


# -- generated scenarios -------------------------------------------------------------------------


@pytest.mark.parametrize("family", sorted(FAMILIES))
def test_generated_scenarios_are_valid_files_and_deterministic(family: str, tmp_path: Path) -> None:
    runner = CliRunner()
    texts = set()
    for seed in range(50):
        text = toml_text(generate(family, seed))
        assert text == toml_text(generate(family, seed))  # deterministic per seed
        path = tmp_path / f"{family}-{seed}.toml"
        path.write_text(text)
        assert load_scenario(path).task is not None
        out = runner.invoke(app, ["scenario", "check", str(path)])
        assert out.exit_code == 0, f"seed {seed}: {out.output}"
        texts.add(text)
    assert len(texts) == 50  # and the seed matters
    written = tmp_path / "out.toml"
    out = runner.invoke(app, ["scenario", "generate", family, "--seed", "7", "--out", str(written)])
    assert out.exit_code == 0, out.output
    assert written.read_text() == toml_text(generate(family, 7))
    printed = runner.invoke(app, ["scenario", "generate", family, "--seed", "7"])
    assert printed.stdout == written.read_text()


def test_generate_rejects_unknown_families_and_team_sizes() -> None:
    runner = CliRunner()
    for args in (["nope"], ["patrol", "--robots", "9"]):
        out = runner.invoke(app, ["scenario", "generate", *args])
        assert out.exit_code == 2 and "Traceback" not in out.output
        assert len(out.output.strip().splitlines()) == 1


def test_smaller_teams_keep_the_rest_of_the_scenario() -> None:
    full = generate("manipulation", 11)
    small = generate("manipulation", 11, full.team_min)
    assert small.team == full.team_min < full.team or full.team == full.team_min
    assert small.data["arena"] == full.data["arena"]
    assert small.data["objects"][0]["k"] == full.data["objects"][0]["k"]


# -- fault plans ---------------------------------------------------------------------------------


def _plan() -> fl.FaultPlan:
    return fl.FaultPlan(
        heal_s=20.0,
        loss={"state": 0.1, "event": 0.2},
        burst={"ack": (0.05, 0.3, 0.9)},
        partitions=(fl.Partition(2.0, 5.0, (2,), 1), fl.Partition(6.0, 7.0, (), 2)),
        kill=(3, 12.0),
        pause=(1, 4.0, 9.0),
    )


def test_atoms_drop_one_at_a_time_and_keep_partition_numbers() -> None:
    plan = _plan()
    assert fl.atoms(plan) == [
        "kill",
        "pause",
        "partition.1",
        "partition.2",
        "burst.ack",
        "loss.state",
        "loss.event",
    ]
    less = fl.drop(plan, ("partition.1", "kill", "loss.state"))
    assert fl.atoms(less) == ["pause", "partition.2", "burst.ack", "loss.event"]
    assert fl.drop(plan, ("all",)) == fl.FaultPlan(heal_s=20.0)
    assert not fl.drop(plan, ("all",)).network()
    assert plan.last_fault_s() == 20.0 and fl.FaultPlan(3.0, kill=(1, 2.0)).last_fault_s() == 2.0
    assert fl.for_team(plan, 2).kill is None and fl.for_team(plan, 2).pause == (1, 4.0, 9.0)
    with pytest.raises(ValueError, match="unknown fault"):
        fl.check_atoms(["loss.nope"])


def test_the_plan_becomes_netems_config() -> None:
    config = fl.netem_config(_plan(), [1, 2, 3])
    assert config.loss_until_s == 20.0
    assert config.per_kind["state"].loss_p == 0.1
    assert config.per_kind["ack"].burst is not None
    cut = config.faults_for(2, 1, "state")  # robot 2 cut off, then every link
    assert cut.partitions == ((2.0, 5.0), (6.0, 7.0)) and cut.loss_p == 0.2
    assert config.faults_for(1, 3, "state").partitions == ((6.0, 7.0),)
    assert config.faults_for(1, 3, "state").partitioned(6.5)
    assert not config.faults_for(1, 3, "state").partitioned(3.0)


def test_drawn_plans_respect_the_loss_cap_and_the_families() -> None:
    for i in range(60):
        case = Case(5, i, ("manipulation", "search", "patrol")[i % 3], loss_max=0.2)
        plan = draw(case).plan
        assert all(fl.kind_loss_p(plan, kind) <= 0.2 + 0.01 for kind in PEER_KINDS)
        if case.family == "patrol":
            assert plan.kill is None  # patrol has no failover to test
        assert plan.pause is None or plan.kill is None or plan.pause[0] != plan.kill[0]
        assert all(p.end_s <= plan.heal_s for p in plan.partitions)


# -- world_run: pause and netem ------------------------------------------------------------------


class Steps:
    """A recorder of which robots' engines stepped at each tick, and where each body was."""

    def __init__(self) -> None:
        self.stepped: list[tuple[float, set[int]]] = []
        self.poses: dict[int, list[tuple[float, tuple[float, float, float]]]] = {}

    def on_tick(
        self,
        snapshot: Snapshot,
        results: Sequence[StepResult],
        bench: Bench,
        obs: Mapping[int, Observation],
    ) -> None:
        self.stepped.append((snapshot.t_s, {r.command.sender for r in results}))
        for robot in snapshot.robots:
            self.poses.setdefault(robot.id, []).append((snapshot.t_s, robot.pose))


def test_a_paused_robot_is_not_stepped_stands_still_and_resumes() -> None:
    sc = load_scenario(LOOP)
    opts = RunOptions(seed=3, duration_s_max=40.0)
    plain, paused = Steps(), Steps()
    base = run(sc, opts, record_velocity=False, recorder=plain)
    # pause a robot over one of its transitions, longer than the 1.1 s heartbeat deadline
    moment = next(t for t in base.bench.trace.transitions if t.t_s >= 10.0)
    robot, window = moment.robot, (moment.t_s - 1.0, moment.t_s + 3.0)
    got = run(sc, opts, record_velocity=False, recorder=paused, pause={robot: window})
    inside = [s for t, s in paused.stepped if window[0] <= t < window[1]]
    assert inside and all(robot not in s for s in inside)
    assert all(robot in s for t, s in plain.stepped if window[0] <= t < window[1])
    assert all(robot in s for t, s in paused.stepped if t < window[0] or t >= window[1])
    during = [t for t in got.bench.trace.transitions if window[0] <= t.t_s < window[1]]
    assert not [t for t in during if t.robot == robot]
    poses = [p for t, p in paused.poses[robot] if window[0] + 0.5 <= t < window[1]]
    assert max(abs(a - b) for p in poses for a, b in zip(p, poses[0], strict=True)) < 0.02
    assert got.summary["paused"] == [[robot, *window, True]]
    told = [e for e in got.bench.trace.events if "peer_lost" in str(e.detail)]
    assert told and all(e.robot != robot for e in told)  # its peers lost it, it did not
    after = [t for t in got.bench.trace.transitions if t.robot == robot and t.t_s >= window[1]]
    assert after  # it resumed


def test_pause_is_noticed_only_after_the_heartbeat_deadline() -> None:
    sc = load_scenario(LOOP)
    opts = RunOptions(seed=3, duration_s_max=20.0)
    short = run(sc, opts, record_velocity=False, pause={2: (10.0, 10.5)})
    assert short.summary["paused"] == [[2, 10.0, 10.5, False]]
    assert SHELL_HEARTBEAT_PERIOD_S == 0.25  # agent.process.HEARTBEAT_PERIOD_S
    from agent.process import HEARTBEAT_PERIOD_S

    assert SHELL_HEARTBEAT_PERIOD_S == HEARTBEAT_PERIOD_S
    with pytest.raises(ValueError, match="also killed"):
        run(sc, opts, kill={2: 5.0}, pause={2: (1.0, 2.0)})
    with pytest.raises(ValueError, match="not in the team"):
        run(sc, opts, pause={9: (1.0, 2.0)})


def test_runs_without_pause_or_netem_are_unchanged() -> None:
    sc = load_scenario(COMM)
    for loss in (0.0, 0.3):
        for kinds, same in (
            (PEER_KINDS, NetemConfig(LinkFaults(loss_p=loss))),
            (
                ("event", "ack"),
                NetemConfig(per_kind={k: LinkFaults(loss_p=loss) for k in ("event", "ack")}),
            ),
        ):
            opts = RunOptions(seed=2, loss_p=loss, loss_kinds=kinds)
            plain = run(sc, opts).summary["trace_hash"]
            assert run(sc, opts, netem=same, pause={}).summary["trace_hash"] == plain
            assert run_file(COMM, opts).summary["trace_hash"] == plain
    import json

    pinned = json.loads((ROOT / "tests" / "data" / "trace_hashes.json").read_text())
    for seed, loss, comm, expected in pinned["scenarios/patrol/loop.toml"][:2]:
        opts = RunOptions(seed=int(seed), loss_p=float(loss), comm=comm)
        assert run(load_scenario(LOOP), opts).summary["trace_hash"] == expected


# -- determinism ---------------------------------------------------------------------------------

TIMES = ("wall_s", "shrink_wall_s")


def _read(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    return sorted(
        ({k: v for k, v in r.items() if k not in TIMES} for r in rows), key=lambda r: r["index"]
    )


def test_the_same_chaos_seed_gives_the_same_result(tmp_path: Path) -> None:
    jobs = jobs_for(11, "all", range(6), shrink=False)
    first = run_batch(jobs, tmp_path / "a.csv", LocalPool(1))
    assert len(first) == 6
    run_batch(jobs, tmp_path / "b.csv", LocalPool(2))
    assert _read(tmp_path / "a.csv") == _read(tmp_path / "b.csv")
    assert run_batch(jobs, tmp_path / "a.csv", LocalPool(1)) == []  # resumed: nothing to do
    assert len({r["trace_hash"] for r in _read(tmp_path / "a.csv")}) == 6


# -- a planted bug -------------------------------------------------------------------------------


def _unsafe_patrol() -> Automaton:
    """Patrol with an unsafe handover: the scout offers the role while it goes on scouting
    (no Wait), and the volunteer scouts as soon as it accepts (no confirm). Either alone is
    still safe in lockstep (a confirm is sent on leaving Scout and arrives a tick later; a
    scout that waits does not scout); together the two scout at once until the accept lands."""
    good = patrol_automaton.build()
    edges = []
    for edge in good.edges:
        if edge.name == "hand_over":
            edge = replace(edge, target=patrol.SCOUT, kind=EdgeKind.SELF)
        elif edge.name == "accept":
            edge = replace(edge, target=patrol.SCOUT)
        elif edge.name == "confirm":
            edge = replace(edge, source=patrol.SCOUT, priority=4)
        elif patrol.WAIT in (edge.source, edge.target):
            continue
        edges.append(edge)
    modes = [m for m in good.modes.values() if m.name != patrol.WAIT]
    variables = list(good.variables.values())
    return Automaton(good.name, modes, edges, variables, good.initial, state_data=good.state_data)


@pytest.fixture
def unsafe_patrol(monkeypatch: pytest.MonkeyPatch) -> Iterator[None]:
    """The patrol task with the unsafe handover, registered for this test only."""
    module = types.ModuleType("tests_unsafe_patrol")
    for name in patrol.__all__:
        setattr(module, name, getattr(patrol, name))
    module.build = _unsafe_patrol  # type: ignore[attr-defined]
    monkeypatch.setitem(sys.modules, module.__name__, module)

    class UnsafePatrol(PatrolBinding):
        automaton = module

    monkeypatch.setitem(registry.TASKS, patrol.NAME, UnsafePatrol())
    yield


def _size(case: Case) -> tuple[int, int]:
    drawn = draw(case)
    return drawn.gen.team, len(fl.atoms(drawn.plan))


def test_the_harness_finds_a_planted_unsafe_handover(unsafe_patrol: None, tmp_path: Path) -> None:
    rows = run_batch(jobs_for(3, "patrol", range(4)), tmp_path / "runs.csv", LocalPool(1))
    unsafe = sorted((r for r in rows if r["status"] == "unsafe"), key=lambda r: r["index"])
    assert unsafe, "the harness missed the planted bug in 4 runs"
    row = unsafe[0]
    assert row["safety"] == "two_leaders" and "Scout" in row["safety_detail"]
    for command in (row["replay"], row["shrunk_replay"]):  # each reproduces the violation
        argv = shlex.split(command)
        assert argv[:2] == ["rolecast", "chaos"]
        out = CliRunner().invoke(app, argv[1:])
        assert out.exit_code == 1, out.output
        assert "unsafe: two_leaders: Scout" in out.output
    original = Case(3, int(row["index"]), "patrol")
    shrunk = shrink(run_case(original))
    assert _size(shrunk.case) <= _size(original)
    assert shrunk.case.robots == 2  # no robot needed beyond the two that overlap
    assert fl.atoms(shrunk.outcome.drawn.plan) == []  # the bug needs no fault at all
    assert any(v.kind == "two_leaders" for v in shrunk.outcome.violations)
    assert shrunk.case.replay() == row["shrunk_replay"]


def test_the_real_patrol_passes_the_same_runs(tmp_path: Path) -> None:
    rows = [run_job(Job(Case(3, i, "patrol"), shrink=False)) for i in range(2)]
    assert [r["status"] for r in rows if r["status"] == "unsafe"] == []


# -- the command ---------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "args",
    [
        ["--family", "nope"],
        ["--runs", "0"],
        ["--runs", "2", "--minutes", "1"],
        ["--replay", "1"],
        ["--replay", "1:2", "--drop", "nope"],
        ["--robots", "3"],
        ["--loss-max", "1.5"],
        ["--replay", "1:0", "--family", "search", "--robots", "40"],
    ],
)
def test_bad_arguments_exit_2_with_one_line(args: list[str]) -> None:
    out = CliRunner().invoke(app, ["chaos", *args])
    assert out.exit_code == 2, out.output
    assert "Traceback" not in out.output and len(out.output.strip().splitlines()) == 1


def test_the_command_reports_a_batch_and_its_speed(tmp_path: Path) -> None:
    args = ["chaos", "--runs", "3", "--family", "search", "--jobs", "1", "--out", str(tmp_path)]
    out = CliRunner().invoke(app, [*args, "--floor"])
    assert out.exit_code in (0, 1), out.output
    assert "runs/min" in out.output and "floor: the same 3 runs" in out.output
    assert len(_read(tmp_path / "runs.csv")) == 3
    again = CliRunner().invoke(app, [*args, "--json"])
    assert '"new_runs": 0' in again.stdout


def test_the_report_counts_each_verdict_in_its_column() -> None:
    from rolecast.chaos import render, report

    def row(i: int, status: str, kinds: str, culprit: str = "") -> dict[str, str]:
        return {"family": "search", "index": str(i), "status": status, "completed": "False",
                "fault_kinds": kinds, "safety": "dropped" if status == "unsafe" else "",
                "culprit": culprit, "team": "3", "shrunk_team": "2" if culprit else "",
                "replay": f"r{i}", "shrunk_replay": f"s{i}" if culprit else "",
                "safety_detail": "", "faults": "", "shrunk_faults": ""}  # fmt: skip

    rows = [
        row(0, "unsafe", "loss;pause", "pause"),
        row(1, "liveness", "kill"),
        row(2, "no-fault-fail", "loss"),
        row(3, "exempt", "kill"),
        row(4, "ok", ""),
    ]
    tally = report.by_family(rows)["search"]
    assert [tally[v] for v in report.VERDICTS] == [1, 1, 1, 1] and tally["runs"] == 5
    assert len(render.COLUMNS) == len(report.VERDICTS)
    assert report.by_fault_kind(rows)[("search", "pause")] == {
        "runs": 1,
        "unsafe": 1,
        "liveness": 0,
    }
    assert [g["example"] for g in report.groups(rows)] == ["r1", "s0"]


# -- the fixed-seed batch ------------------------------------------------------------------------

# Every fault kind, pauses included: exclusive roles and search claims are held on leases.
BATCH_DROP: tuple[str, ...] = ()


def _dropped_fault_free(row: Mapping[str, str]) -> bool:
    """A box dropped in the run and, the same scenario and seed, without any fault: a matter
    of the carrying controllers (mixed drives), not of the faults; reported by the command."""
    return row["safety"] == "dropped" and row["baseline"] == "unsafe"


@pytest.mark.slow
@pytest.mark.timeout(600)  # about 100 s on 2 cores: this catches a hang, not a slow machine
def test_a_fixed_seed_batch_is_safe(tmp_path: Path) -> None:
    jobs = [
        Job(Case(2024, i, ("manipulation", "search", "patrol")[i % 3], BATCH_DROP), shrink=False)
        for i in range(150)
    ]
    rows = run_batch(jobs, tmp_path / "runs.csv", LocalPool(2))
    unsafe = [
        f"{r['safety']}: {r['safety_detail']} ({r['replay']})"
        for r in rows
        if r["safety"] and not _dropped_fault_free(r)
    ]
    assert not unsafe, "\n".join(unsafe)
    kinds = {k for r in rows for k in str(r["fault_kinds"]).split(";")}
    assert {"loss", "burst", "partition", "kill", "pause"} <= kinds  # all safe under


def test_a_batch_can_set_manipulations_hand_over_and_its_replay_says_so(tmp_path: Path) -> None:
    """`rolecast chaos --handover pass`: every manipulation case runs the paper's two-message
    hand-over (its scenario's task parameter), other families as drawn; the replay command and
    the CSV row carry it, and a batch without it is a different batch (its own rows)."""
    passing = Case(17, 74, "manipulation", handover="pass")
    assert draw(passing).gen.data["task"]["params"]["handover"] == "pass"
    assert "handover" not in draw(Case(17, 74, "manipulation")).gen.data["task"].get("params", {})
    search = Case(17, 73, "search", handover="pass")
    assert draw(search).gen.data == draw(Case(17, 73, "search")).gen.data
    assert shlex.split(passing.replay())[-2:] == ["--handover", "pass"]
    out = tmp_path / "runs.csv"
    jobs = [*jobs_for(17, "manipulation", [74], shrink=False, handover="pass")]
    jobs += jobs_for(17, "manipulation", [74], shrink=False)
    run_batch(jobs, out, LocalPool(1))
    with out.open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert sorted(r["handover"] for r in rows) == ["", "pass"]
    assert rows[0]["trace_hash"] != rows[1]["trace_hash"]


def test_a_batch_can_draw_longer_pauses_and_its_replay_and_rows_say_so(tmp_path: Path) -> None:
    """`rolecast chaos --pause-max 36` (team mode's reach: 6 s of wall time at rtf 6): a paused
    robot can miss several hand-overs. Only the pause's length is scaled; at the default cap
    the draws are those of every batch before the option, and so are the CSV's keys (an old
    CSV, without the column, resumes)."""
    paused = [i for i in range(60) if draw(Case(5, i, "manipulation")).plan.pause][:3]
    for i in paused:
        short, long = (
            draw(Case(5, i, "manipulation")),
            draw(Case(5, i, "manipulation", pause_max=36.0)),
        )
        assert short.plan.pause and long.plan.pause
        (robot, start_s, end_s), (robot_l, start_l, end_l) = short.plan.pause, long.plan.pause
        assert (robot, start_s) == (robot_l, start_l) and end_l - start_l > end_s - start_s
        assert replace(long.plan, pause=short.plan.pause) == short.plan
        assert long.limit_s >= short.limit_s  # (a kill after the pause may set both)
    case = Case(5, paused[0], "manipulation", pause_max=36.0)
    assert shlex.split(case.replay())[-2:] == ["--pause-max", "36"]
    assert "--pause-max" not in Case(5, paused[0], "manipulation").replay()
    out = tmp_path / "runs.csv"
    run_batch(jobs_for(5, "patrol", [2], shrink=False), out, LocalPool(1))
    with out.open(newline="") as fh:
        reader = csv.DictReader(fh)
        fields, rows = list(reader.fieldnames or []), list(reader)
    assert fields[5] == "pause_max" and rows[0]["pause_max"] == ""
    with out.open("w", newline="") as fh:  # a CSV from before the option
        old = csv.DictWriter(fh, [f for f in fields if f != "pause_max"], extrasaction="ignore")
        old.writeheader()
        old.writerows(rows)
    assert run_batch(jobs_for(5, "patrol", [2], shrink=False), out, LocalPool(1)) == []
