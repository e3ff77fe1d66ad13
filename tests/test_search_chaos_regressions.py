"""The search task under the simulation-testing harness's faults: the runs it found unsafe.

Each case is one chaos run (``rolecast chaos --replay S:I --family search``), drawn and run
exactly as the harness does. Most paused a robot past the heartbeat deadline while it held an
object; it used to resume with everything it held and act on it beside the robots that had
taken it over (``object_two_leaders``, ``_paused``; over-commitment and books that never
agree, ``search_safety``). Now its claims are held on a lease: on its first step after the
pause it gives them all up, dated when the lease ended (before any peer could lose it), and it
takes part again only once every peer has taken it back (`agent.tasks.search.lease`). Two
cases kill a robot: a robot granted an object its lost leader had just delivered, and a death
logged at the tick another robot took up the dead one's object. One, once pauses were safe,
deadlocked instead: a ``hold`` overtaken by the next ``go``.
"""

from __future__ import annotations

import pytest

from rolecast.chaos.case import Case, draw, execute
from rolecast.chaos.invariants import safety
from rolecast.sim.world_run import WorldRun
from rolecast.tasks.registry import binding_for
from rolecast.tasks.search import SearchLog, check_safety
from wire.body import NO_OBJECT


def _replay(root: int, index: int) -> tuple[WorldRun, tuple[int, float, float] | None]:
    """The chaos run `root`:`index` of the search family, and its pause (robot, start, end)."""
    case = Case(root, index, "search")
    drawn = draw(case)
    return execute(drawn, case.seed("run")), drawn.plan.pause


def _log(wr: WorldRun) -> SearchLog:
    log: SearchLog = binding_for(wr.world.scenario).log_of(wr.world)  # type: ignore[attr-defined]
    return log


def _unsafe(wr: WorldRun) -> list[str]:
    return [f"{v.kind}: {v.detail}" for v in safety(wr)]


# (root, index, the role the paused robot held, what went wrong before)
PAUSED_HOLDING = [
    (1, 178, "Transport", "a carrying leader led its object again beside the new leader"),
    (1, 172, "AttachLead", "a leader resumed and carried beside the new leader (one paused)"),
    (1, 122, "AttachLead", "a leader resumed and carried beside the new leader"),
    (2, 19, "Explore", "an arbiter resumed and led an object by its stale table, as did the new"),
    (1, 54, "Transport", "a carrier resumed on an object whose new team was full"),
    (1, 110, "Attach", "a waiting robot resumed on an object its leader had filled again"),
    (1, 262, "Approach", "an approaching robot resumed on an object filled again"),
    (1, 239, "Attach", "a robot resumed committed to a leader that no longer counted it"),
]


@pytest.mark.parametrize(("root", "index", "held", "before"), PAUSED_HOLDING)
def test_a_robot_paused_past_the_deadline_gives_up_all_it_held_when_it_resumes(
    root: int, index: int, held: str, before: str
) -> None:
    wr, pause = _replay(root, index)
    assert pause is not None
    robot, start_s, end_s = pause
    assert wr.summary["paused"] == [[robot, start_s, end_s, True]]  # its peers lost it
    assert _unsafe(wr) == [], before
    trace = wr.bench.trace.transitions
    lapses = [t for t in trace if t.robot == robot and t.reason == "lapsed"]
    assert len(lapses) == 1 and end_s <= lapses[0].t_s < end_s + 0.5  # its first step after
    told_s = min(t.t_s for t in trace if t.reason == "peer_lost" and t.robot != robot)
    dated = [(t_s, role) for t_s, r, role in _log(wr).roles if r == robot and t_s >= start_s]
    if held != "Explore":
        (first_s, (mode, obj, _)), *_ = dated
        assert start_s <= first_s < told_s  # let go when its lease ended, before it was lost
        assert (mode, obj) == ("Explore", NO_OBJECT)
    welcomed = [t for t in trace if t.robot == robot and t.reason == "welcomed"]
    assert len(welcomed) == len(wr.world.scenario.robots) - 1  # every peer took it back


def test_a_paused_robot_the_team_needs_takes_part_again_and_the_run_completes() -> None:
    """2:19: three robots, an object that needs all three; robot 1 is paused and lost."""
    wr, pause = _replay(2, 19)
    assert pause is not None and pause[0] == 1
    assert wr.summary["completed"]
    after = [role for t_s, r, role in _log(wr).roles if r == 1 and t_s >= pause[2]]
    assert any(obj != NO_OBJECT for _, obj, _ in after)


def test_a_pause_past_the_lease_but_not_the_deadline_is_a_loss_for_every_peer() -> None:
    """1:1: robot 5 is paused for less than the deadline (nobody noticed) but longer than its
    lease: it gives up its claims all the same, and each peer loses it on its ``back`` (so
    all agree it arbitrates nothing again) before taking it back."""
    wr, pause = _replay(1, 1)
    assert pause is not None
    robot = pause[0]
    assert wr.summary["paused"] == [[robot, pause[1], pause[2], False]]
    assert _unsafe(wr) == [] and wr.summary["completed"]
    trace = wr.bench.trace.transitions
    assert [t.reason for t in trace if t.robot == robot and t.reason == "lapsed"] == ["lapsed"]
    peers = {r.id for r in wr.world.scenario.robots} - {robot}
    assert {t.robot for t in trace if t.reason == "hear_back"} == peers
    assert {t.robot for t in trace if t.reason == "take_back"} == peers
    assert not [t for t in trace if t.reason == "peer_lost"]  # no detector told anyone


def test_a_claim_on_an_object_its_lost_leader_had_delivered_is_not_taken() -> None:
    """7:223: robot 3 delivers object 0 and is killed; robot 4, told "taken by 3", claims it
    again, and the arbiter, having dropped the lost leader's claim, grants it. The grant of an
    arbiter that knows of a loss asks for the object in sight, and object 0 is gone."""
    wr, _ = _replay(7, 223)
    assert _unsafe(wr) == []
    delivered = {j: t_s for t_s, j in _log(wr).deliveries}
    taken = [(t_s, r) for t_s, r, (_, obj, _) in _log(wr).roles if obj == 0]
    assert 0 in delivered and all(t_s <= delivered[0] for t_s, _ in taken)


def test_a_death_at_the_tick_another_robot_takes_its_object_is_no_over_commitment() -> None:
    """4:155: robot 5, leading object 0 (k = 1), dies at the tick robot 1 takes the object up:
    the changes of one tick are simultaneous, so one robot is on it at a time."""
    wr, _ = _replay(4, 155)
    assert _unsafe(wr) == []
    log = SearchLog(need={0: 1}, value={0: 1.0})
    log.roles += [(1.0, 5, ("AttachLead", 0, 5)), (2.0, 1, ("AttachLead", 0, 1))]
    log.roles.append((2.0, 5, ("Explore", NO_OBJECT, NO_OBJECT)))
    log.end_s = 3.0
    assert check_safety(log) == []
    log.roles.append((2.5, 2, ("Approach", 0, 1)))  # one more on an object of one
    assert check_safety(log) == ["t=2.5 s: 2 robots on object 0"]


def test_a_hold_overtaken_by_the_next_go_does_not_stop_a_carrier() -> None:
    """3:274: robot 1, carrying object 0 (k = 3) with 2 and 3, is paused and lost; leader 3
    tells the carriers ``hold``, recruits robot 5 and carries again (``go``, the next term).
    Robot 2, cut off meanwhile, gets both at once: the newer go while it still carries, then
    the older hold. The newest term wins, so it keeps carrying instead of waiting in Attach
    for a go that never comes while the others pull (the run used to deadlock)."""
    wr, _ = _replay(3, 274)
    assert _unsafe(wr) == [] and wr.summary["completed"]
    trace = wr.bench.trace.transitions
    assert not [t for t in trace if t.robot == 2 and t.reason == "hold" and t.t_s > 68.0]


def test_a_leader_whose_reclaim_a_partition_held_back_lets_go_before_a_new_grant() -> None:
    """4:8905: robot 2, the arbiter of object 1, is paused and lost; robot 1 leads object 1
    and re-registers with the new arbiter, robot 3, but a partition of everyone holds the
    ``reclaim`` back past robot 3's grace. Robot 2, back, claimed object 1 and robot 3, its
    table empty, granted it: two leaders, deadlocked (robot 1's offers, heard once the
    partition heals, later restored the row first). Now robot 1, its reclaim unacknowledged
    at half the grace, gives up all it held and rejoins; object 1 is granted afresh, once."""
    wr, _ = _replay(4, 8905)
    assert _unsafe(wr) == [] and wr.summary["completed"]
    trace = wr.bench.trace.transitions
    told_s = min(t.t_s for t in trace if t.robot == 1 and t.reason == "peer_lost")
    (gave_up,) = [t for t in trace if t.robot == 1 and t.reason == "unregistered"]
    assert gave_up.source == "AttachLead"
    roles = _log(wr).roles
    led = [(t_s, r) for t_s, r, (mode, obj, _) in roles if (mode, obj) == ("AttachLead", 1)]
    after = [(t_s, r) for t_s, r in led if t_s > told_s]
    assert len(after) == 1 and after[0][0] > gave_up.t_s  # led afresh, once, after it let go


def test_an_object_whose_leader_was_lost_is_granted_again_once_its_team_let_go() -> None:
    """6:979: robot 3, carrying object 0 (k = 2) with robot 8, is killed while robot 8 is
    paused (not long enough to be lost). The arbiter granted object 0 to robot 4 at once, which
    hired robot 2: with robot 8 still committed (its lease ran until its first step), three
    robots on it. The object of a lost leader is now granted again only once a stopped member's
    lease has ended and running members have learnt of the loss (`claims.quiet`)."""
    wr, pause = _replay(6, 979)
    assert pause is not None and pause[0] == 8
    assert _unsafe(wr) == [] and wr.summary["completed"]
    killed_s = 22.95
    granted = [
        t.t_s for t in wr.bench.trace.transitions if t.reason == "granted" and t.t_s > killed_s
    ]
    roles = _log(wr).roles
    dropped_s = min(t_s for t_s, r, (_, obj, _) in roles if r == 8 and t_s > killed_s)
    on_0 = [t_s for t_s, r, (mode, obj, _) in roles if obj == 0 and r != 8 and t_s > killed_s]
    assert on_0 and min(on_0) >= dropped_s  # nobody took object 0 up before robot 8 let go
    assert granted


def test_a_leader_cut_off_across_its_arbiters_failover_gives_up_before_the_grace_ends() -> None:
    """6:9070: robot 8 leads object 2 when a partition cuts it off from everyone, and robot 3,
    object 2's arbiter, is killed. Robot 8's ``reclaim`` to the new arbiter, robot 4, waits for
    the partition to heal; robot 4's grace ended first and it granted object 2 to robot 1: two
    leaders until the end. A leader whose reclaim is not acknowledged within half the grace now
    gives up all it held and rejoins as a lapsed robot does (`claims.unregistered`)."""
    wr, _ = _replay(6, 9070)
    assert _unsafe(wr) == [] and wr.summary["completed"]
    trace = wr.bench.trace.transitions
    told_s = min(t.t_s for t in trace if t.robot == 8 and t.reason == "peer_lost")
    (gave_up,) = [t for t in trace if t.robot == 8 and t.reason == "unregistered"]
    assert gave_up.source == "AttachLead" and gave_up.t_s < told_s + 5.0  # within the grace
    led = [t_s for t_s, r, (mode, obj, _) in _log(wr).roles if (mode, obj) == ("AttachLead", 2)]
    others = [t_s for t_s in led if t_s > told_s]
    assert others and min(others) > gave_up.t_s  # led again only once robot 8 had let go
    welcomed = [t for t in trace if t.robot == 8 and t.reason == "welcomed"]
    assert len(welcomed) == len(wr.world.scenario.robots) - 2  # every survivor took it back


def test_a_carrier_lost_at_the_tick_of_the_delivery_leaves_the_object_delivered() -> None:
    """22:9919: robot 3 carries object 2 (k = 2) with robot 1, which is killed 0.2 s before
    the object reaches the goal. At the tick of the delivery robot 3 still saw the object and
    lost a carrier, so it went back to AttachLead on it; the object was then gone, AttachLead
    had no way out, and 19 s later it recruited robot 2 for an object delivered long before.
    A carrier now takes the delivery at the tick it sees its object in the goal, before any
    edge that would hold the object again."""
    wr, _ = _replay(22, 9919)
    assert _unsafe(wr) == [] and wr.summary["completed"]
    delivered = {j: t_s for t_s, j in _log(wr).deliveries}
    trace = wr.bench.trace.transitions
    assert not [t for t in trace if t.robot == 3 and t.reason == "carrier_lost"]
    (done,) = [t for t in trace if t.robot == 3 and t.reason == "delivered" and t.t_s < 20.0]
    assert done.t_s == delivered[2]
    assert not [r for t_s, r, (_, obj, _) in _log(wr).roles if obj == 2 and t_s > done.t_s]


def test_a_leader_whose_carrier_was_lost_just_before_the_delivery_sees_it_delivered() -> None:
    """33:9028: robots 1 and 2 carry object 1 (k = 2); robot 2 is killed at 16.64 s and robot
    1 goes back to AttachLead at 16.8 s, two ticks before the box, still sliding, reaches the
    goal (17.0 s). AttachLead had no way out for an object delivered, and at 31.0 s robot 1
    hired robot 3 for it. A leader in AttachLead now leaves it when its object is delivered."""
    wr, _ = _replay(33, 9028)
    assert _unsafe(wr) == [] and wr.summary["completed"]
    delivered = {j: t_s for t_s, j in _log(wr).deliveries}
    (done,) = [t for t in wr.bench.trace.transitions if t.reason == "lead_delivered"]
    assert (done.robot, done.t_s) == (1, delivered[1])
    assert not [r for t_s, r, (_, obj, _) in _log(wr).roles if obj == 1 and t_s > done.t_s]
