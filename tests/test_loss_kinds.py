"""Loss per message kind (`--loss-kinds`): the paper's Fig. 9 loses the exchange messages and
their acknowledgements, not the synchronous state broadcasts.

The Fig. 9 cell runs the real comm-failure scenario through the sweep's own job runner; the
network tests drive real links; the command-line cases fail before anything runs.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from typer.testing import CliRunner

from netem.faults import (
    DEFAULT_LOSS_KINDS,
    PEER_KINDS,
    NetemConfig,
    loss_kinds_text,
    parse_loss_kinds,
)
from netem.net import Netem
from rolecast.cli.app import app
from rolecast.experiments.sweep import Job, LocalPool, read_rows, run_job, run_sweep
from rolecast.sim.world_run import RunOptions, run_file
from rolecast.team.compose import Cut, robot_netem

REPO = Path(__file__).resolve().parents[1]
COMM = REPO / "scenarios" / "manipulation" / "comm-failure.toml"
SEEDS = range(1, 21)
# comm-failure.toml, seed 1, loss 0.3, explicit, every kind lost: the trace hash pinned before
# loss had kinds (tests/data/trace_hashes.json then), so that variant is the old behaviour;
# pinned again when the leader began to keep its detour side (one `detour_side` record more,
# the same role changes at the same times).
ALL_KINDS_HASH = "6b0971ba4848a0a6fafcd53ab8202f688edc8ddb0870bccb391013388fdb2689"


def _cell(loss_p: float, kinds: tuple[str, ...], comm: str) -> list[float]:
    """One sweep cell's completion times (the sweep's own runner), seed by seed."""
    times = []
    for seed in SEEDS:
        job = Job((("seed", str(seed)),), str(COMM), seed, loss_p, comm, loss_kinds=kinds)
        row = run_job(job)
        assert row["completed"] is True and row["two_leaders"] == 0, (seed, row)
        times.append(float(row["sim_time_s"]))
    return times


def test_implicit_completion_at_90_percent_event_loss_is_its_zero_loss_time() -> None:
    zero = _cell(0.0, DEFAULT_LOSS_KINDS, "implicit")
    assert len(set(zero)) == 1  # no odometry noise: every seed gives one run at zero loss
    assert _cell(0.9, DEFAULT_LOSS_KINDS, "implicit") == zero


def test_losing_the_state_broadcasts_too_is_what_slows_implicit() -> None:
    zero = run_file(COMM, RunOptions(seed=1, comm="implicit")).summary["sim_time_s"]
    every = _cell(0.9, PEER_KINDS, "implicit")
    assert any(t != zero for t in every), every


def test_explicit_still_pays_for_lost_exchange_messages() -> None:
    opts = RunOptions(seed=1, loss_p=0.9, comm="explicit")
    lossy = run_file(COMM, opts).summary
    clean = run_file(COMM, RunOptions(seed=1, comm="explicit")).summary
    assert lossy["messages_lost"] > 0 and lossy["sim_time_s"] > clean["sim_time_s"]
    assert lossy["loss_kinds"] == "events,acks"


def test_every_kind_lost_is_the_behaviour_from_before_kinds() -> None:
    opts = RunOptions(seed=1, loss_p=0.3, comm="explicit", loss_kinds=PEER_KINDS)
    summary = run_file(COMM, opts).summary
    assert summary["trace_hash"] == ALL_KINDS_HASH
    assert summary["loss_kinds"] == "events,acks,states"


def test_the_sweep_csv_records_the_kinds_lost(tmp_path: Path) -> None:
    jobs = [
        Job(
            (("loss_kinds", loss_kinds_text(kinds)), ("seed", "1")),
            str(COMM),
            1,
            0.5,
            "implicit",
            loss_kinds=kinds,
        )
        for kinds in (DEFAULT_LOSS_KINDS, PEER_KINDS)
    ]
    run_sweep(jobs, tmp_path / "runs.csv", LocalPool(1))
    rows = read_rows(tmp_path / "runs.csv")
    assert sorted(r["loss_kinds"] for r in rows) == ["events,acks", "events,acks,states"]
    lost = {r["loss_kinds"]: int(r["messages_lost"]) for r in rows}
    assert lost["events,acks"] == 0 < lost["events,acks,states"]  # implicit sends no events


def test_parse_loss_kinds_reads_plural_names_in_a_fixed_order() -> None:
    assert parse_loss_kinds("events,acks") == ("event", "ack")
    assert parse_loss_kinds("states, acks,events") == ("state", "event", "ack")
    assert parse_loss_kinds("states") == ("state",)
    assert loss_kinds_text(("ack", "state")) == "acks,states"
    for bad in ("", "events,,acks", "event", "states,telepathy", "EVENTS"):
        with pytest.raises(ValueError) as err:
            parse_loss_kinds(bad)
        assert "\n" not in str(err.value)


def test_only_the_kinds_named_are_lost() -> None:
    netem = Netem(NetemConfig.lossy_kinds(1.0, ("event", "ack")), seed=5)
    for now_s in (0.0, 0.1, 0.2):
        assert netem.link(1, 2, "event").receive(now_s) == []
        assert netem.link(1, 2, "ack").receive(now_s) == []
        assert netem.link(1, 2, "state").receive(now_s) == [now_s]


def test_every_kind_named_gives_the_streams_of_plain_loss() -> None:
    kinds = Netem(NetemConfig.lossy_kinds(0.5, PEER_KINDS), seed=9)
    plain = Netem(NetemConfig.lossy(0.5), seed=9)
    for step in range(200):
        for kind in PEER_KINDS:
            now_s = 0.1 * step
            assert kinds.link(2, 1, kind).receive(now_s) == plain.link(2, 1, kind).receive(now_s)


def test_a_cut_link_keeps_each_kinds_loss_outside_its_window() -> None:
    net = Netem(robot_netem(1.0, [Cut(1, 2, 5.0, 10.0)], ("event",)), seed=3)
    for step in range(150):
        now_s = round(0.1 * step, 1)
        inside = 5.0 <= now_s < 10.0
        for src, dst in ((1, 2), (2, 1), (1, 3)):
            cut = inside and {src, dst} == {1, 2}
            assert net.link(src, dst, "event").receive(now_s) == []
            expected = [] if cut else [now_s]
            assert net.link(src, dst, "state").receive(now_s) == expected
            assert net.link(src, dst, "ack").receive(now_s) == expected


BAD = "events,telepathy"
COMMANDS = [
    ["run", str(COMM)],
    ["run", "relay"],
    ["replay", str(COMM)],
    ["plot", "timeline", str(COMM)],
    ["sweep", "loss", str(COMM)],
    ["team", "up", str(COMM)],
    ["world", str(COMM)],
    ["robot", "--id", "1", str(COMM)],
]


@pytest.mark.parametrize("argv", COMMANDS, ids=[" ".join(a[:2]) for a in COMMANDS])
def test_a_bad_loss_kinds_is_one_line_and_exit_2(argv: list[str], tmp_path: Path) -> None:
    result = CliRunner().invoke(app, [*argv, "--loss-kinds", BAD, *_out(argv, tmp_path)])
    assert result.exit_code == 2, (result.stdout, result.stderr, result.exception)
    lines = result.stderr.splitlines()
    assert len(lines) == 1 and "Traceback" not in result.stderr, result.stderr
    assert lines[0].startswith("error: --loss-kinds: unknown message kind 'telepathy'"), lines


def _out(argv: list[str], tmp_path: Path) -> list[str]:
    """Where a command that writes would write, should it run at all."""
    return ["--out", str(tmp_path / "out")] if argv[0] in ("sweep", "plot") else []
