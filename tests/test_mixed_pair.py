"""The paper's mixed pair (§5.3, Figs. 10-11): an XR4000-like holonomic robot and a Labmate-like
unicycle dock in turn and carry one box past a leadership request and a resignation."""

from __future__ import annotations

import shlex
from functools import cache
from pathlib import Path

import pytest

from rolecast.sim.world_run import RunOptions, WorldRun, run_file
from scenarios import load_scenario
from scenarios.schema import Drive

MIXED = Path(__file__).resolve().parents[1] / "scenarios" / "manipulation" / "mixed-pair.toml"
XR4000, LABMATE = 1, 2
SEEDS = range(1, 21)


@cache
def run(seed: int, loss_p: float = 0.0, comm: str | None = None) -> WorldRun:
    return run_file(MIXED, RunOptions(seed=seed, loss_p=loss_p, comm=comm))


def repro(result: WorldRun) -> str:
    s = result.summary
    where = shlex.quote(str(MIXED))
    return f"rolecast run {where} --seed {s['seed']} --loss {s['loss']} --comm {s['comm']}"


def assert_completed_safely(result: WorldRun) -> None:
    s = result.summary
    assert s["completed"], f"{s['end_reason']}; {repro(result)}"
    assert s["two_leaders"] == 0, f"two leaders at once; {repro(result)}"
    assert s["dropped"] == 0, f"the box was dropped; {repro(result)}"


def handed_back(result: WorldRun, why: str) -> list[tuple[int, int, float, float]]:
    """(leader, taker, taken_s, returned_s) of every hand-over of the lead that left Lead by
    edge `why` ("grant_request" or "resign") and came back: the next robot to lead is another
    one, which leaves Lead by "return_lead", after which the first robot leads again."""
    trans = result.bench.trace.transitions
    out = []
    for i, t in enumerate(trans):
        if not (t.source == "Lead" and t.target != "Lead" and t.reason == why):
            continue
        later = trans[i + 1 :]
        took = next((u for u in later if u.target == "Lead" and u.source != "Lead"), None)
        if took is None or took.robot == t.robot:
            continue
        after = [u for u in later if u.t_s >= took.t_s]
        gave = next(
            (u for u in after if u.robot == took.robot and u.source == "Lead" != u.target), None
        )
        if gave is None or gave.reason != "return_lead":
            continue
        if any(u.robot == t.robot and u.target == "Lead" and u.t_s >= gave.t_s for u in after):
            out.append((t.robot, took.robot, took.t_s, gave.t_s))
    return out


def drove_backwards(result: WorldRun, robot: int, start_s: float, end_s: float) -> bool:
    """`robot` drove backwards in Lead between start_s and end_s (the backup of a resignation)."""
    rows = result.velocities[robot]
    return any(mode == "Lead" and start_s <= t <= end_s and v < -0.05 for t, v, mode in rows)


def test_the_pair_is_an_xr4000_and_a_labmate() -> None:
    sc = load_scenario(MIXED)
    types = {r.id: sc.robot_type(r) for r in sc.robots}
    assert types[XR4000].drive is Drive.HOLONOMIC
    assert types[LABMATE].drive is Drive.UNICYCLE and types[LABMATE].turn_radius_m_min > 0
    assert types[LABMATE].sensing_radius_m < types[XR4000].sensing_radius_m
    assert sc.task is not None and sc.task.params.get("dock_order") == "turn"
    assert sc.task.params.get("start", "dock") == "dock"


EXPLICIT = [(1, 0.0), *((s, 0.3) for s in SEEDS)]  # without loss every seed runs alike


@pytest.mark.parametrize(("seed", "loss_p"), EXPLICIT)
def test_the_xr4000_docks_before_the_labmate_starts_docking(seed: int, loss_p: float) -> None:
    result = run(seed, loss_p)
    trans = result.bench.trace.transitions
    grasped = {t.robot: t.t_s for t in trans if t.source == "Dock" and t.target == "Docked"}
    assert grasped[XR4000] < grasped[LABMATE], f"{grasped}; {repro(result)}"
    labmate = [(t, v) for t, v, mode in result.velocities[LABMATE] if mode == "Dock"]
    before = [abs(v) for t, v in labmate if t <= grasped[XR4000]]
    after = [abs(v) for t, v in labmate if t > grasped[XR4000]]
    assert before and max(before) < 0.01, f"the Labmate moved before its turn; {repro(result)}"
    assert after and max(after) > 0.05, f"the Labmate never drove to dock; {repro(result)}"
    first = next(t for t in trans if t.target == "Lead")
    assert first.robot == LABMATE, f"the Labmate, nearer the goal, leads first; {repro(result)}"


@pytest.mark.parametrize(("seed", "loss_p"), EXPLICIT)
def test_explicit_run_requests_and_resigns_and_gets_the_lead_back(seed: int, loss_p: float) -> None:
    result = run(seed, loss_p)
    assert_completed_safely(result)
    assert result.summary["messages_by_name"].get("request", 0) >= 1, repro(result)
    requests = handed_back(result, "grant_request")
    assert any(e[:2] == (LABMATE, XR4000) for e in requests), (
        f"no request granted to the XR4000 and returned: {requests}; {repro(result)}"
    )
    requesters = {t.robot for t in result.bench.trace.transitions if t.reason == "request_lead"}
    assert requesters == {XR4000}, f"requests by {requesters}; {repro(result)}"
    resigns = handed_back(result, "resign")
    backed = [e for e in resigns if e[:2] == (LABMATE, XR4000) and drove_backwards(result, *e[1:])]
    assert backed, f"no resignation backed up and returned: {resigns}; {repro(result)}"


@pytest.mark.parametrize("loss_p", [0.0, 0.3])
@pytest.mark.parametrize("seed", SEEDS)
def test_implicit_run_resigns_and_gets_the_lead_back(seed: int, loss_p: float) -> None:
    result = run(seed, loss_p, "implicit")
    assert_completed_safely(result)
    assert result.summary["exchange_messages"] == 0, repro(result)
    resigns = handed_back(result, "resign")
    backed = [e for e in resigns if e[:2] == (LABMATE, XR4000) and drove_backwards(result, *e[1:])]
    assert backed, f"no resignation backed up and returned: {resigns}; {repro(result)}"
