"""Search and transport with a lost peer (team mode's ``peer_lost``), in bench mode.

Bench-level cases kill a robot with `rolecast.sim.world_run.run`'s ``kill``: the robot stops being
stepped, its body stops, lets go and leaves the collisions, and every survivor is told at once
(``peer_lost`` injected, the peer forgotten), as team mode's failure detector tells it. Each
case picks its victim and the time from the same seed's run without a kill (runs are
deterministic, so the two agree up to the kill), then checks the reaction, the delivery, and
the task's safety properties on the task trace (`check_safety`). Unit cases step single
engines on hand-made observations and messages.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from functools import cache
from pathlib import Path

import pytest

from agent.engine import RoleEngine
from agent.tasks import search
from rolecast.sim.lockstep import Bench
from rolecast.sim.world_run import RunOptions, WorldRun, run
from rolecast.tasks.registry import TASKS
from rolecast.tasks.search import SearchBinding, SearchLog, check_safety
from scenarios import load_scenario
from wire.body import NO_OBJECT, ObjectSeen, Observation
from wire.messages import Event, PeerMessage
from world.snapshot import Snapshot

SMALL = Path(__file__).resolve().parents[1] / "scenarios" / "search" / "small.toml"
TEAM = (1, 2, 3, 4, 5, 6)  # the small scenario's robots
LEAD, ATTACH, APPROACH, TRANSPORT = "AttachLead", "Attach", "Approach", "Transport"
TICK_S = 0.2
Role = tuple[str, int, int]


def _binding() -> SearchBinding:
    binding = TASKS["search"]
    assert isinstance(binding, SearchBinding)
    return binding


class Sampler:
    """A run's recorder that keeps, per tick, every live engine's arbiter table."""

    def __init__(self) -> None:
        self.claims: list[tuple[float, dict[int, tuple[float, ...]]]] = []

    def on_tick(
        self,
        snapshot: Snapshot,
        results: Sequence[object],
        bench: Bench,
        obs: Mapping[int, Observation],
    ) -> None:
        tables = {}
        for r, e in bench.engines.items():
            t = e.vars["claims"]
            assert isinstance(t, tuple)
            tables[r] = t
        self.claims.append((snapshot.t_s, tables))


@cache
def clean(seed: int) -> SearchLog:
    """The task trace of the small scenario's run without a kill."""
    result = run(load_scenario(SMALL), RunOptions(seed=seed), record_velocity=False)
    return _binding().log_of(result.world)


def killed(seed: int, kill: dict[int, float]) -> tuple[WorldRun, SearchLog, Sampler]:
    """The same run with `kill`, checked: safe, every message handled, one leader per object."""
    sampler = Sampler()
    result = run(
        load_scenario(SMALL),
        RunOptions(seed=seed),
        record_velocity=False,
        recorder=sampler,
        kill=kill,
    )
    log = _binding().log_of(result.world)
    assert check_safety(log) == []
    assert result.summary["safety_violations"] == []
    assert result.summary["unhandled"] == 0
    assert two_leaders(log) == []
    return result, log, sampler


def roles_at(log: SearchLog, t_s: float) -> dict[int, Role]:
    """Every robot's (role, object, leader) at t_s, from the task trace."""
    out: dict[int, Role] = {}
    for t, r, role in log.roles:
        if t > t_s + 1e-9:
            break
        out[r] = role
    return out


def books_at(log: SearchLog, t_s: float) -> dict[int, tuple[int, tuple[int, ...]]]:
    """Every leader's books (object, robots counted) at t_s, from the task trace."""
    out: dict[int, tuple[int, tuple[int, ...]]] = {}
    for t, r, books in sorted(log.books, key=lambda b: b[0]):
        if t > t_s + 1e-9:
            break
        out[r] = books
    return out


def leads(role: Role, robot: int) -> bool:
    mode, _, leader = role
    return mode == LEAD or (mode == TRANSPORT and leader == robot)


def two_leaders(log: SearchLog) -> list[str]:
    """Every time two robots led one object at once (as the trace stood after each tick: a
    robot killed at a tick is logged at that tick, maybe after the robot that took over)."""
    led: dict[int, int] = {}
    problems = []
    roles = log.roles
    for i, (t, r, role) in enumerate(roles):
        led.pop(r, None)
        if leads(role, r):
            led[r] = role[1]
        if i + 1 < len(roles) and roles[i + 1][0] == t:
            continue
        objects = list(led.values())
        if len(objects) != len(set(objects)):
            problems.append(f"t={t:.1f} s: {led}")
    return problems


def arbiter(obj: int) -> int:
    return TEAM[obj % len(TEAM)]


def delivered(log: SearchLog) -> list[int]:
    return [obj for _, obj in log.deliveries]


def after(t_s: float, log: SearchLog, robot: int) -> list[tuple[float, Role]]:
    return [(t, role) for t, r, role in log.roles if r == robot and t >= t_s - 1e-9]


# -- the bench cases --------------------------------------------------------------------------


def _first_leader_with_attached(
    seed: int, committed: int = 1
) -> tuple[float, int, int, list[int]] | None:
    """The first time a leader has a robot in Attach with it, on an object it does not
    arbitrate (with `committed` > 1: has that many robots committed to it, on any object):
    (time, leader, object, robots committed to it)."""
    log = clean(seed)
    for t, _, _ in log.roles:
        roles = roles_at(log, t)
        for leader, (mode, obj, _) in sorted(roles.items()):
            if mode != LEAD or (committed == 1 and arbiter(obj) == leader):
                continue
            team = [r for r, role in roles.items() if role[2] == leader and r != leader]
            attached = any(roles[r][0] == ATTACH for r in team)
            if len(team) >= committed and (attached or committed > 1):
                return t, leader, obj, team
    return None


@pytest.mark.parametrize("committed", [1, 2])
def test_a_lost_leader_releases_its_team_and_its_object_is_led_again_and_delivered(
    committed: int,
) -> None:
    """With 2: the leader of an object of three, which it also arbitrates, and two robots
    approaching it; the arbitration passes on too (the grace delays the new lead)."""
    seed = 3
    found = _first_leader_with_attached(seed, committed)
    assert found is not None
    t0, leader, obj, team = found
    assert len(team) >= committed
    kill_s = t0 + TICK_S
    result, log, sampler = killed(seed, {leader: kill_s})
    assert [r for r, _ in result.summary["killed"]] == [leader]
    for r in team:  # released at once, and none is with the dead leader again
        assert roles_at(log, kill_s)[r] == ("Explore", NO_OBJECT, NO_OBJECT), r
        assert all(role[2] != leader for _, role in after(kill_s, log, r)), r
    holder = arbiter(obj) if arbiter(obj) != leader else _successor(leader)
    table = next(tables for t, tables in sampler.claims if t > kill_s)[holder]
    assert all(int(table[i + 1]) != leader for i in range(0, len(table), 3))  # claim released
    new = [(t, r) for t, r, role in log.roles if t > kill_s and role[0] == LEAD and role[1] == obj]
    assert new, "nobody took the lead of the dead leader's object"
    t_new, new_leader = new[0]
    assert new_leader != leader
    offers = [
        t.t_s
        for t in result.bench.trace.transitions
        if t.robot == new_leader and t.reason == "offer" and t.t_s >= t_new
    ]
    assert offers, "the object was not offered again"
    assert obj in delivered(log)
    assert result.summary["completed"]


def _first_attached_robot(seed: int) -> tuple[float, int, int, int] | None:
    """The first time a robot is in Attach with a leader: (time, robot, leader, object)."""
    log = clean(seed)
    for t, r, (mode, obj, leader) in log.roles:
        if mode == ATTACH and leader != r:
            return t, r, leader, obj
    return None


def test_a_lost_committed_robot_frees_its_slot_and_the_object_is_still_delivered() -> None:
    seed = 3
    found = _first_attached_robot(seed)
    assert found is not None
    t0, victim, leader, obj = found
    kill_s = t0 + TICK_S
    assert victim in books_at(clean(seed), kill_s)[leader][1]
    result, log, _ = killed(seed, {victim: kill_s})
    books = books_at(log, kill_s)[leader]
    assert books[0] == obj and victim not in books[1]  # the slot is free at once
    reacted = [
        t.reason
        for t in result.bench.trace.transitions
        if t.robot == leader and kill_s - 1e-9 <= t.t_s <= kill_s + 1.0
    ]
    assert "member_lost" in reacted and "offer" in reacted, reacted  # and offered again
    before = set(books_at(clean(seed), kill_s)[leader][1])
    later = {r for _, lead, (o, team) in log.books if lead == leader and o == obj for r in team}
    assert later - before, "the leader recruited nobody new"
    assert obj in delivered(log)
    assert result.summary["completed"]


def _held_object_of_idle_arbiter(seed: int) -> tuple[float, int, int, int] | None:
    """The first time an object is led by a robot other than its arbiter while the arbiter
    explores: (time, arbiter, object, leader)."""
    log = clean(seed)
    for t, _, _ in log.roles:
        if t < 1.0:
            continue
        roles = roles_at(log, t)
        for leader, role in sorted(roles.items()):
            obj = role[1]
            idle = roles.get(arbiter(obj), ("", 0, 0))[0] == "Explore"
            if leads(role, leader) and arbiter(obj) != leader and idle:
                return t, arbiter(obj), obj, leader
    return None


def _successor(lost: int) -> int:
    return TEAM[(TEAM.index(lost) + 1) % len(TEAM)]


def test_a_lost_arbiter_hands_over_to_the_next_robot_without_two_leaders() -> None:
    seed = 3
    found = _held_object_of_idle_arbiter(seed)
    assert found is not None
    t0, victim, obj, leader = found
    kill_s = t0 + TICK_S
    result, log, sampler = killed(seed, {victim: kill_s})  # `killed` checks for two leaders
    heir = _successor(victim)

    def registered(tables: dict[int, tuple[float, ...]]) -> bool:
        t = tables.get(heir, ())
        return any(int(t[i]) == obj and int(t[i + 1]) == leader for i in range(0, len(t), 3))

    soon = [tables for t, tables in sampler.claims if kill_s < t <= kill_s + 1.0]
    assert soon and registered(soon[-1]), "the leader did not re-register with the new arbiter"
    assert not registered([tables for t, tables in sampler.claims if t < kill_s][-1])  # new
    assert obj in delivered(log)
    assert result.summary["completed"]


def test_two_losses_at_once_stay_safe() -> None:
    """A leader and the arbiter of another held object die together."""
    seed = 3
    found_a = _first_leader_with_attached(seed)
    found_c = _held_object_of_idle_arbiter(seed)
    assert found_a is not None and found_c is not None
    kill_s = max(found_a[0], found_c[0]) + TICK_S
    result, _, _ = killed(seed, {found_a[1]: kill_s, found_c[1]: kill_s})
    assert len(result.summary["killed"]) == 2
    assert result.summary["objects_delivered"] >= 1


# -- unit cases: single engines, hand-made messages ---------------------------------------------

OBJ = 3  # arbitrated by robot 4 (TEAM[3 % 6]); robot 5 takes over when 4 is lost


@cache
def _params() -> Mapping[str, object]:
    from world.sim import WorldSim

    sc = WorldSim(load_scenario(SMALL), 1).scenario
    engine = SearchBinding().engines(sc, RunOptions())[1]
    return engine.params


def engine(robot: int, mode: str = "Explore", **init: object) -> RoleEngine:
    return RoleEngine(
        search.build(),
        robot,
        TEAM,
        _params(),
        initial=mode,
        initial_vars={"heading": 0.0, **init},  # type: ignore[dict-item]
        state_period_s=None,
    )


def obs(robot: int, t_s: float, *objects: ObjectSeen) -> Observation:
    """Robot `robot` at (1, 1), still, seeing `objects`."""
    return Observation(0, 1 + round(t_s * 10), t_s, robot, (1.0, 1.0, 0.0), (0.0, 0.0, 0.0),
                       objects=objects)  # fmt: skip


def ev(sender: int, dest: int, name: str, t_s: float, **data: int | float) -> Event:
    return Event(sender, 1000 + round(t_s * 100), t_s, dest, name, data=data)


def lost(e: RoleEngine, peer: int, t_s: float) -> None:
    e.inject(Event(peer, 1, t_s, e.robot, "peer_lost", data={"peer": peer, "reason": "test"}))
    e.forget_peer(peer)


def sent(results: Sequence[Sequence[PeerMessage]], name: str) -> list[Event]:
    """The events named `name` in these outboxes, retransmissions left out."""
    seen: set[tuple[int, int]] = set()
    out = []
    for box in results:
        for m in box:
            if isinstance(m, Event) and m.name == name:
                if m.rseq and (m.dest, m.rseq) in seen:
                    continue
                seen.add((m.dest, m.rseq))
                out.append(m)
    return out


def test_a_lost_peers_later_volunteer_is_ignored() -> None:
    far = ObjectSeen(OBJ, 9.0, 9.0, 3, 4.0)  # a leader of an object of three, far away
    init = {"obj": OBJ, "ox": 9.0, "oy": 9.0, "ok": 3, "ov": 4.0, "missing": 2, "leader": 1}
    leader = engine(1, LEAD, role=LEAD, **init)
    leader.step(0.0, obs(1, 0.0, far), ())
    lost(leader, 2, 0.0)
    out = [leader.step(0.2, obs(1, 0.2, far), ()).outbox]
    for i, t_s in enumerate((0.4, 0.6, 0.8, 1.0, 1.2)):
        inbox = [ev(2, 1, "volunteer", t_s, j=OBJ, mu=0.9)] if i == 0 else []
        if i == 1:
            inbox.append(ev(3, 1, "volunteer", t_s, j=OBJ, mu=0.1))  # a live robot, lower bid
        out.append(leader.step(t_s, obs(1, t_s, far), inbox).outbox)
    assert [m.dest for m in sent(out, "recruit")] == [3]  # robot 3 only, not the lost robot 2
    assert leader.vars["committed"] == (3.0,)
    assert leader.vars["lost"] == (2.0,)
    assert leader.counters["unhandled"] == 0


def test_the_volunteer_of_a_live_peer_is_recruited_as_before() -> None:
    """The control for the test above: the same volunteer from robot 2, not lost."""
    far = ObjectSeen(OBJ, 9.0, 9.0, 3, 4.0)
    init = {"obj": OBJ, "ox": 9.0, "oy": 9.0, "ok": 3, "ov": 4.0, "missing": 2, "leader": 1}
    leader = engine(1, LEAD, role=LEAD, **init)
    leader.step(0.0, obs(1, 0.0, far), ())
    out = [leader.step(0.4, obs(1, 0.4, far), [ev(2, 1, "volunteer", 0.4, j=OBJ, mu=0.9)]).outbox]
    for t_s in (0.6, 0.8, 1.0):
        out.append(leader.step(t_s, obs(1, t_s, far), ()).outbox)
    assert [m.dest for m in sent(out, "recruit")] == [2]


def test_the_new_arbiter_defers_new_claims_until_its_grace_is_over() -> None:
    """Robot 4 arbitrated object 3 and is lost; robot 5 takes over. A claim robot 6 sends
    before robot 5 has heard of the loss is deferred too; robot 2, which leads the object,
    re-registers; once the grace is over robot 6 is told the object is taken, by robot 2."""
    heir = engine(5)
    heir.step(0.0, obs(5, 0.0), ())
    early = heir.step(0.2, obs(5, 0.2), [ev(6, 5, "claim", 0.2, j=OBJ, t=1)]).outbox
    assert not sent([early], "granted") and not sent([early], "taken")
    assert heir.vars["deferred"] == (float(OBJ), 6.0, 1.0)
    lost(heir, 4, 0.2)
    out = [heir.step(0.4, obs(5, 0.4), [ev(2, 5, "reclaim", 0.4, j=OBJ, t=7)]).outbox]
    assert heir.vars["claims"] == (float(OBJ), 2.0, 7.0)
    grace_s = _params()["cfg"].handover_s  # type: ignore[attr-defined]
    t_s = 0.4
    while t_s < 0.2 + grace_s - 0.3:
        t_s = round(t_s + 0.2, 6)
        out.append(heir.step(t_s, obs(5, t_s), ()).outbox)
    assert not sent(out, "taken") and not sent(out, "granted")  # still in the grace
    for _ in range(3):
        t_s = round(t_s + 0.2, 6)
        out.append(heir.step(t_s, obs(5, t_s), ()).outbox)
    answers = sent(out, "taken")
    assert [(m.dest, m.data["l"]) for m in answers] == [(6, 2)]
    assert not sent(out, "granted") and heir.vars["deferred"] == ()


def test_after_the_grace_a_claim_on_a_free_object_is_granted_to_the_first_claimer() -> None:
    heir = engine(5)
    heir.step(0.0, obs(5, 0.0), ())
    lost(heir, 4, 0.0)
    heir.step(0.2, obs(5, 0.2), [ev(6, 5, "claim", 0.2, j=OBJ, t=1)])
    heir.step(0.4, obs(5, 0.4), [ev(1, 5, "claim", 0.4, j=OBJ, t=2)])
    out = []
    t_s = 0.4
    while t_s < 6.0:
        t_s = round(t_s + 0.2, 6)
        out.append(heir.step(t_s, obs(5, t_s), ()).outbox)
    assert [(m.dest, m.name) for m in sent(out, "granted") + sent(out, "taken")] == [
        (6, "granted"),
        (1, "taken"),
    ]
    assert heir.vars["claims"] == (float(OBJ), 6.0, 1.0)
    # object 4 is robot 5's own (TEAM[4 % 6]): no grace for it
    fresh = heir.step(6.2, obs(5, 6.2), [ev(6, 5, "claim", 6.2, j=4, t=3)]).outbox
    assert [m.dest for m in sent([fresh], "granted") if m.data["j"] == 4] == [6]


def test_a_robot_committed_to_a_lost_leader_goes_back_to_explore_and_remembers() -> None:
    near = ObjectSeen(OBJ, 3.0, 1.0, 2, 4.0)
    init = {"obj": OBJ, "ox": 3.0, "oy": 1.0, "ok": 2, "ov": 4.0, "leader": 2, "missing": 0}
    follower = engine(1, APPROACH, role=APPROACH, **init)
    follower.step(0.0, obs(1, 0.0, near), ())
    lost(follower, 2, 0.0)
    follower.step(0.2, obs(1, 0.2, near), ())
    assert follower.mode == "Explore"
    assert follower.vars["obj"] == NO_OBJECT and follower.vars["leader"] == NO_OBJECT
    assert follower.vars["mem_obj"] == OBJ


def test_a_taken_naming_a_lost_leader_is_answered_by_claiming_again() -> None:
    """The arbiter has not heard of the loss yet: the claimer asks again, next term."""
    near = ObjectSeen(OBJ, 3.0, 1.0, 2, 4.0)
    claimer = engine(1)
    claimer.step(0.0, obs(1, 0.0, near), ())
    assert claimer.mode == "Claim" and claimer.vars["claim_obj"] == OBJ
    term = claimer.vars["claim_term"]
    assert isinstance(term, int)
    lost(claimer, 2, 0.0)
    taken = ev(4, 1, "taken", 0.2, j=OBJ, t=term, l=2)
    out = claimer.step(0.2, obs(1, 0.2, near), [taken]).outbox
    claims = sent([out], "claim")
    assert [(m.dest, m.data["t"]) for m in claims] == [(4, term + 1)]
    assert claimer.mode == "Claim" and claimer.vars["vol_obj"] == NO_OBJECT
