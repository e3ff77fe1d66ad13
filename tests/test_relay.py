"""The relay example under loss, duplication and reordering: safety always, liveness after."""

from __future__ import annotations

import json
import shlex

from hypothesis import given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from rolecast.cli.app import app
from rolecast.sim.relay_run import RelayConfig, run
from rolecast.sim.trace import exclusive_overlaps

FAULTS = st.builds(
    RelayConfig,
    seed=st.integers(0, 2**31),
    loss_p=st.sampled_from([0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9]),
    duplicate_p=st.sampled_from([0.0, 0.2]),
    reorder_p=st.sampled_from([0.0, 0.3]),
    loss_until_s=st.just(10.0),
    hold_s=st.just(0.5),
    terms_max=st.just(4),
    duration_s_max=st.just(200.0),
)


def check_run(cfg: RelayConfig) -> None:
    result, summary = run(cfg)
    trace = result.trace
    overlaps = exclusive_overlaps(trace.initial, trace.transitions, ["Lead"], result.sim_time_s)
    assert overlaps == [], f"two leaders: {overlaps[:3]}; reproduce: {cfg}"
    assert result.completed, f"handover did not complete after the loss stopped: {cfg}"
    leaders = [r for _, r, _, dst in trace.role_changes() if dst == "Lead"]
    ring = list(range(1, cfg.robots + 1))
    expected = [ring[(i + 1) % len(ring)] for i in range(cfg.terms_max - 1)]
    assert leaders == expected, f"the lead did not go round the ring in order: {cfg}"
    assert summary["leader_changes"] == cfg.terms_max - 1


@settings(max_examples=500, deadline=None, derandomize=True)
@given(FAULTS)
def test_two_robot_relay_is_safe_and_completes(cfg: RelayConfig) -> None:
    check_run(RelayConfig(**{**cfg.__dict__, "robots": 2}))


@settings(max_examples=500, deadline=None, derandomize=True)
@given(FAULTS)
def test_four_robot_relay_is_safe_and_completes(cfg: RelayConfig) -> None:
    check_run(RelayConfig(**{**cfg.__dict__, "robots": 4}))


@settings(max_examples=40, deadline=None, derandomize=True)
@given(st.integers(0, 2**31), st.sampled_from([0.5, 0.9, 1.0]))
def test_never_two_leaders_while_the_loss_never_stops(seed: int, loss_p: float) -> None:
    cfg = RelayConfig(
        robots=4,
        seed=seed,
        loss_p=loss_p,
        duplicate_p=0.2,
        reorder_p=0.3,
        hold_s=0.5,
        terms_max=50,
        duration_s_max=60.0,
    )
    result, _ = run(cfg)
    trace = result.trace
    assert exclusive_overlaps(trace.initial, trace.transitions, ["Lead"], result.sim_time_s) == []


def test_same_seed_same_trace_hash() -> None:
    cfg = RelayConfig(
        robots=4, seed=11, loss_p=0.4, duplicate_p=0.2, reorder_p=0.3, loss_until_s=10.0
    )
    first, second = run(cfg)[1], run(cfg)[1]
    assert first["trace_hash"] == second["trace_hash"]
    assert first["role_changes"] == second["role_changes"]
    other = run(RelayConfig(**{**cfg.__dict__, "seed": 12}))[1]
    assert other["trace_hash"] != first["trace_hash"]


def test_cli_run_prints_json_summary() -> None:
    out = CliRunner().invoke(app, ["run", "relay", "--seed", "2", "--loss", "0.2", "--json"])
    assert out.exit_code == 0, out.output
    summary = json.loads(out.stdout)
    assert summary["completed"] and summary["two_leaders"] == 0
    for key in (
        "sim_time_s",
        "leader_changes",
        "role_changes",
        "messages_sent",
        "messages_lost",
        "retransmissions",
        "seed",
    ):
        assert key in summary
    assert summary["messages_lost"] > 0


def test_a_failing_run_prints_the_command_that_reproduces_it() -> None:
    runner = CliRunner()
    out = runner.invoke(app, ["run", "relay", "--seed", "4", "--loss", "1.0", "--json"])
    assert out.exit_code == 1
    line = next(ln for ln in out.stderr.splitlines() if "reproduce with:" in ln)
    argv = shlex.split(line.split("reproduce with:", 1)[1])
    assert argv[:2] == ["rolecast", "run"]
    again = runner.invoke(app, [*argv[1:], "--json"])
    assert again.exit_code == 1
    assert json.loads(again.stdout)["trace_hash"] == json.loads(out.stdout)["trace_hash"]


def test_unknown_example_is_a_one_line_error() -> None:
    out = CliRunner().invoke(app, ["run", "nope"])
    assert out.exit_code == 2
    assert out.stderr.strip().startswith("nope: ")
    assert len(out.stderr.strip().splitlines()) == 1
    assert "Traceback" not in out.output
