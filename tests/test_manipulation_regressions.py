"""Cases that once broke the manipulation task's promises, kept as regression tests.

* Implicit resignation in a team of four: every follower felt the box stall and took the lead
  in the same tick (two leaders, seed 1011 at loss 0.6). The resigning leader now names one
  heir in its broadcast; only that robot may take the lead.
* Implicit resignation under loss did not finish (9 of 25 seeds at loss 0.3, 5 of 25 at 0.6):
  a leader that had taken the lead back was pressed against the obstacle and kept driving.
  A leader that drives without moving for ``wedge_s_max`` now resigns.
* Generated layouts that nobody tuned timed out without any fault (``rolecast chaos``,
  root seed 1): the planner went round the arena's walls as if they were obstacles and led
  detours into them; a formation lagging behind a holonomic leader held it still for good;
  unicycles abreast of the leader steered apart under eqs. 7-8, which are for tandems; a
  holonomic follower read a unicycle leader's forward speed as a world-frame velocity; a
  unicycle leader turning on the spot inside the formation never counted as wedged; a
  holonomic robot's heading was free, so contact torques turned its arm away.
* Chaos runs that kept enough robots but did not finish once the faults healed, or had two
  leaders: a killed leader's last States, still in flight, made it look alive for good; the
  team kept waiting for a robot killed before it docked; a resignation waited for the answer
  of a dead robot, then offered the backup to it, and resigned again at once; a leader paused
  while the others elected a new one still led when it woke (now: leases, `agent.engine`); a
  robot paused for 5 s counted the pause as 5 s of being wedged (evidence timers now count
  at most `flows.EVIDENCE_DT_S` a step); a lone survivor resigned with nobody to take over
  (it now backs up itself); docking in turn waited for a robot killed before its turn.
* Grasps broken in unicycle and mixed teams (``rolecast chaos``, root seeds 1 and 2): a
  unicycle at the box's front, beside the leader, relaxed its arm by turning the way eqs.
  7-8's g turns a tandem follower, and jackknifed; a unicycle leader turning towards a
  detour swung its latch point off the box. Now a robot beside the leader turns by where its
  latch is (`flows.lateral_gain`), and every robot that holds the box gives way to it before
  its arm's limit (`agent.tasks.manipulation.arm`).
* A grasp broken in a holonomic team of six under loss alone (root seed 6): the leader, pinned
  by the box against an obstacle, commanded its arm's reflex (move with the box), and the
  followers drove that command as the formation's velocity. A robot now passes on less of its
  command the more its own arm strains (`flows.own_throttle`).
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from random import Random
from typing import Any

import pytest

from agent.automaton.model import View
from agent.tasks import manipulation
from agent.tasks.manipulation import failover, flows
from agent.tasks.manipulation.automaton import _implicit_take, state_data
from agent.tasks.manipulation.flows import ACCEPT, FOLLOW, LEAD, WAIT
from netem.faults import PEER_KINDS
from rolecast.chaos import faults as fl
from rolecast.chaos.case import Case, Drawn, bound_s, draw, execute, run_case
from rolecast.chaos.generate import generate, scenario_of
from rolecast.sim.world_run import RunOptions, run, run_file
from wire.body import Observation
from wire.messages import Event, State

RESIGN = (
    Path(__file__).resolve().parents[1] / "scenarios" / "manipulation" / "leadership-resign.toml"
)


def _run(seed: int, loss: float, comm: str) -> dict[str, Any]:
    """A run as these cases were found: every kind of message lost, state broadcasts too."""
    opts = RunOptions(seed=seed, loss_p=loss, comm=comm, loss_kinds=PEER_KINDS)
    return run_file(RESIGN, opts).summary


def _repro(s: dict[str, Any]) -> str:
    return (
        f"rolecast run {RESIGN.relative_to(RESIGN.parents[2])} --seed {s['seed']} "
        f"--loss {s['loss']} --loss-kinds {s['loss_kinds']} --comm {s['comm']}"
    )


def test_seed_1011_implicit_at_loss_06_has_one_leader_and_completes() -> None:
    s = _run(1011, 0.6, "implicit")
    assert s["two_leaders"] == 0, _repro(s)
    assert s["completed"], _repro(s)


@pytest.mark.slow
@pytest.mark.parametrize("loss", [0.3, 0.6])
@pytest.mark.parametrize("comm", ["implicit"])
def test_resignation_completes_on_every_seed_under_loss(comm: str, loss: float) -> None:
    failed = []
    for seed in range(1001, 1026):
        s = _run(seed, loss, comm)
        if s["two_leaders"] or s["dropped"] or not s["completed"]:
            failed.append(_repro(s))
    assert not failed, "\n".join(failed)


def _follower(robot: int, peers: dict[int, State], stall_s: float = 2.0) -> View:
    """Robot `robot` in Follow, implicit communication, feeling the box stall for stall_s."""
    view = View(robot, {"comm": "implicit", "team": [1, 2, 3, 4]}, Random(0))
    variables = {v.name: v.initial for v in manipulation.build().variables.values()}
    view.vars = {**variables, "term": 1, "stall_s": stall_s, "follow_s": 10.0}
    view.peers = peers
    return view


def _state(robot: int, role: str, term: int, heir: int = -1) -> State:
    return State(robot, 1, 5.0, role, term, data={"heir": heir, "heir_for": "resign"})


def test_of_the_followers_that_feel_a_resignation_only_the_named_heir_takes_the_lead() -> None:
    peers_of = {  # robot 1 resigned (Wait, term 1) naming robot 4
        r: {p: _state(p, WAIT if p == 1 else FOLLOW, 1, 4 if p == 1 else -1) for p in (1, 2, 3, 4)
            if p != r}
        for r in (2, 3, 4)
    }  # fmt: skip
    takes = {r: _implicit_take(_follower(r, peers)) for r, peers in peers_of.items()}
    assert takes == {2: False, 3: False, 4: True}
    # nobody takes while a peer still says it leads, and a naming from a passed term is stale
    leading = {**peers_of[4], 2: _state(2, LEAD, 2)}
    assert not _implicit_take(_follower(4, leading))
    stale = _follower(4, peers_of[4])
    stale.vars = {**stale.vars, "term": 3}
    assert not _implicit_take(stale)


def test_the_heir_takes_over_without_a_felt_stall_once_the_resigner_has_given_up() -> None:
    waiting = {p: _state(p, WAIT if p == 1 else FOLLOW, 1, 4 if p == 1 else -1) for p in (1, 2, 3)}
    assert not _implicit_take(_follower(4, waiting, stall_s=0.0)), "a wait in progress: feel it"
    given_up = {**waiting, 1: _state(1, FOLLOW, 2, 4)}  # back_s over, nobody took the lead
    assert _implicit_take(_follower(4, given_up, stall_s=0.0))


# Chaos batches, manipulation: each timed out fault-free before (the cause in brackets).
UNTUNED = {
    (1, 5): "5 unicycles, box by the wall (walls as obstacles; a pivot the formation blocks)",
    (1, 16): "3 mixed, holonomic leader held back by its lagging formation",
    (1, 23): "6 mixed, a detour led into the wall",
    (1, 94): "3 mixed, two unicycles abreast at the front steered apart",
    (1, 102): "6 unicycles abreast",
    (1, 136): "3 mixed, implicit",
    (1, 82): "5 holonomic: contact torques turned a robot's heading and it stopped pulling",
    (23, 24): "6 holonomic, the plan flipped between two ways round an obstacle by a wall",
    (23, 333): "4 unicycles, wedged again and again on the way round it kept",
    (23, 1023): "3 holonomic, k = 3: wedged on both ways round, the box within the clearance",
}


@pytest.mark.parametrize(("root", "index"), sorted(UNTUNED))
def test_generated_layouts_complete_without_faults(root: int, index: int) -> None:
    case = Case(root, index, "manipulation")
    drawn = draw(case)
    clean = Drawn(drawn.gen, fl.FaultPlan(heal_s=0.0), round(bound_s(drawn.gen), 2))
    summary = execute(clean, case.seed("run")).summary
    what = (
        f"{UNTUNED[root, index]}: rolecast chaos --replay {root}:{index} --family manipulation "
        "--drop all"
    )
    assert summary["completed"], f"{summary['end_reason']} at {summary['sim_time_s']} s; {what}"
    assert summary["two_leaders"] == 0, what


CHAOS = {
    (1, 33): "a paused leader woke still leading",
    (1, 63): "a killed leader's last States kept the lapsed leader from leading again",
    (1, 140): "pause and partition: the woken leader led beside the new one",
    (1, 165): "a robot killed before docking: the others waited for it",
    (2, 38): "a lone survivor, back from a pause, resigned to its dead teammate and waited",
    (2, 109): "a robot killed before its turn to dock: the next in turn waited for it",
    (2, 750): "a robot paused while docked woke and was elected beside the leader",
    (3, 891): "a resigner that learnt of a loss elected itself while its heir took over",
    (4, 6834): "an implicit resigner took a teammate's loss for the last pass beside its heir",
    (4, 9081): "a robot paused between its accept and the confirm led beside the one elected",
    (4, 2088): "a paused leader's lapsed claim came back beside the heir of its replacement",
    (4, 2700): "a front follower caught on an obstacle the leader could not sense: dragged off",
    (4, 3774): "a rear follower pinned at an obstacle while the leader pulled the box away",
    (4, 8238): "a follower held back at an obstacle while the leader pulled: its grasp broke",
    (6, 1200): "a loss while the first leader was still Docked: its lowest follower led beside it",
    (6, 7230): "a leader pinned by the box at an obstacle: followers drove its reflex's command",
    (15, 2820): "a leader paused past the run's end held Lead to the end beside its successor",
    (22, 7533): "a holonomic leader twisted by the box swung its followers round: a grasp broke",
    (23, 1470): "a leader lapsed in a partition pushed on blind into an obstacle: a grasp broke",
    (25, 1182): "a box led round an obstacle within its clearance: a pinned follower's grasp broke",
    (25, 1320): "a leader that had confirmed its requester elected itself on another's loss",
    (25, 6018): "a unicycle leader turned on the spot: its followers swung round it, one broke",
    (27, 1308): "a claim lapsed as it was taken was dropped on its predecessor's old Lead",
    (27, 447): "a leader that resigned wedged, led again on a request, resigned at once: a loop",
    (27, 7884): "a lone survivor pushing from behind backed up from what it could not see, again",
}


SAFE_ONLY = {  # safe now, not all finishing: (1, 90), (2, 60), (4, 2025), (21, 7839) time out
    # fault-free (4, 2025: the leader's plan flips between two ways round an obstacle by a wall);
    # (4, 6954), (15, 852) exempt; (21, 8100) a unicycle pair's resign-back-up loop (open)
    (4, 2025): "the first leader killed at once: one elected by lowest id, one by the first rule",
    (15, 852): "a resigner killed just after giving the lead: a follower led beside its heir",
    (21, 8100): "a follower lost in an implicit hand-over: the lowest survivor led beside the heir",
    (21, 7839): "a robot back from a pause took the lead on a naming since overtaken",
    (4, 6954): "survivors that disagreed on who had docked both took the lead (k = 3 left 2)",
    (1, 86): "a unicycle at the box's front, beside the leader, jackknifed",
    (1, 90): "a unicycle leader turning towards a detour swung its latch off the box",
    (2, 31): "a grasp broke in a mixed team of six",
    (2, 60): "a grasp broke in a unicycle team of four carrying a box that needs three",
    (2, 279): "a grasp broke in a unicycle team of six",
}


@pytest.mark.parametrize(("root", "index"), sorted({**CHAOS, **SAFE_ONLY}))
def test_chaos_cases_are_safe_and_finish_once_the_faults_heal(root: int, index: int) -> None:
    outcome = run_case(Case(root, index, "manipulation"), baseline=False)
    what = f"{CHAOS.get((root, index)) or SAFE_ONLY[root, index]}: {outcome.case.replay()}"
    assert not outcome.violations, (outcome.violations, what)
    if (root, index) in CHAOS:
        assert outcome.liveness == "ok", what


def test_a_leader_slows_then_stops_as_a_followers_arm_nears_its_limit() -> None:
    """`flows.team_throttle`: full speed below LEAD_SLOW of a follower's breaking deflection,
    none from ARM_SOFT (where the follower's own reflex begins); read from the peers' states."""
    arm_max = {1: 0.1, 2: 0.1, 3: 0.2}

    def keep(deflections: dict[int, float]) -> float:
        view = View(1, {"arm_max_m": arm_max}, Random(0))
        view.peers = {
            p: State(p, 1, 5.0, FOLLOW, 1, data={"ax": d, "ay": 0.0})
            for p, d in deflections.items()
        }
        return flows.team_throttle(view)

    assert keep({2: 0.03, 3: 0.05}) == 1.0  # 0.3 and 0.25 of their limits
    assert keep({2: 0.03, 3: 0.15}) == pytest.approx(0.0)  # robot 3 at 0.75 of its 0.2 m
    half = (flows.LEAD_SLOW + flows.ARM_SOFT) / 2
    assert keep({2: half * 0.1, 3: 0.0}) == pytest.approx(0.5)
    assert keep({}) == 1.0 and keep({2: 0.2}) == 0.0


def test_a_leader_passes_on_less_of_its_command_as_its_own_arm_strains() -> None:
    """`flows.own_throttle`, in the broadcast followers take the formation's velocity from: the
    whole command below ARM_SOFT of the leader's breaking deflection, none from ARM_HARD, where
    its command is its arm's reflex alone (6:7230: pinned by the box against an obstacle)."""

    def broadcast(deflection: float, box: int = 7) -> tuple[float, float]:
        view = View(2, {"arm_max_m": {2: 0.1}, "box": 7}, Random(0))
        view.obs = Observation(0, 1, 5.0, 2, (1.0, 1.0, 0.0), (0.0, 0.0, 0.0),
                               (deflection, 0.0, 0.0, 0.0), box)  # fmt: skip
        view.vars = {"heir": -1, "heir_for": "", "lapsed": False, "heading_ref": 0.0}
        view.cmd = (0.4, -0.2, 0.1)
        d = state_data(view)
        return float(d["ux"]), float(d["uy"])

    assert broadcast(0.03) == broadcast(0.07) == (0.4, -0.2)  # a follower's leader slows here
    assert broadcast(0.096) == (0.0, 0.0)  # 0.96 of its limit: the reflex alone drives
    half = (flows.ARM_SOFT + flows.ARM_HARD) / 2 * 0.1
    assert broadcast(half) == pytest.approx((0.2, -0.1))
    assert broadcast(0.096, box=-1) == (0.4, -0.2)  # not holding: no strain


def test_a_loss_the_lost_leader_came_back_from_elects_nobody() -> None:
    """Team-mode chaos `--replay 7:74`: robot 3 lost leader 1 in a cut, its entry into Lead
    waited while robot 4 still heard robot 1 (`agent.engine`), the cut healed, and the waiting
    loss then made robot 3 leader beside robot 1, whose lease had come back. A lost robot heard
    again (its state back in the view) holds the lead by its state, and the loss elects nobody."""
    view = _follower(3, {4: _state(4, FOLLOW, 1)})
    view.msg = Event(1, 1, 23.1, 3, failover.PEER_LOST, data={"peer": 1, "reason": "heartbeat"})
    assert failover._elect_me(view)  # robot 1 gone, robot 3 the lowest survivor
    lapsed = State(1, 9, 23.4, FOLLOW, 1, data={"lapsed": True})
    view.peers = {**view.peers, 1: lapsed}  # heard again before the loss was handled
    assert not failover._elect_me(view) and not failover._elect_other(view)


def test_the_heir_a_lost_resigner_named_is_the_one_elected() -> None:
    """Chaos `--replay 15:852`: robot 1 gave the lead away naming robot 3 and was killed;
    robot 3 took the lead by the arm, but its States were lost, and robot 2, the lowest
    survivor, elected itself beside it. The lost robot's last State names the heir: the heir
    is elected, the others are not; a naming older than a term heard since counts no more."""
    gave = State(1, 9, 6.5, FOLLOW, 2, data={"heir": 3, "heir_for": "resign"})
    lost = Event(1, 1, 6.8, 0, failover.PEER_LOST, data={"peer": 1, "reason": "killed"})
    views = {r: _follower(r, {p: _state(p, FOLLOW, 1) for p in (2, 3) if p != r}) for r in (2, 3)}
    for view in views.values():
        view.gone, view.msg = {1: gave}, lost
    assert failover.named_heir(views[2]) == failover.named_heir(views[3]) == 3
    assert not failover._elect_me(views[2]) and failover._elect_other(views[2])
    assert failover._elect_me(views[3])
    views[2].peers = {3: _state(3, FOLLOW, 3)}  # a later term than the naming's
    assert failover.named_heir(views[2]) is None and failover._elect_me(views[2])
    views[2].peers, views[2].gone = {4: _state(4, FOLLOW, 1)}, {1: gave, 3: _state(3, LEAD, 2)}
    assert failover.named_heir(views[2]) is None  # the heir is lost too: the lowest survivor
    assert failover._elect_me(views[2])


def test_a_heard_resigners_naming_elects_its_heir_when_another_robot_is_lost() -> None:
    """Chaos `--replay 21:8100`: robot 2 gave the lead away by the arm naming robot 5; as
    robot 5 was taking it, robot 3 (a follower) was lost, and robot 1, the lowest survivor,
    hearing nobody lead, elected itself beside the heir. A naming heard from a live peer
    counts as a lost one's does: the heir is the successor."""
    gave = State(2, 9, 11.2, FOLLOW, 2, data={"heir": 5, "heir_for": "resign"})
    lost = Event(3, 1, 11.4, 0, failover.PEER_LOST, data={"peer": 3, "reason": "paused"})
    views = {
        r: _follower(r, {2: gave, **{p: _state(p, FOLLOW, 2) for p in (1, 4, 5) if p != r}})
        for r in (1, 4, 5)
    }
    for view in views.values():
        view.gone, view.msg = {3: _state(3, FOLLOW, 2)}, lost
    assert {r: failover.named_heir(v) for r, v in views.items()} == {1: 5, 4: 5, 5: 5}
    assert [r for r, v in views.items() if failover._elect_me(v)] == [5]


def test_a_leader_that_confirmed_its_requester_counts_its_own_naming_on_another_loss() -> None:
    """Chaos `--replay 25:1320` (found on the escape planner's trajectories): robot 2 granted
    robot 5's request, got its accept and confirmed it (Follow, naming robot 5, term 3); the
    confirm was still in flight when robot 1 (a follower, paused) was lost. Nobody led: robot
    2, the lowest survivor, elected itself, and robot 5, the heir robot 2's State names, took
    the lead too. The naming robot counts its own naming, as its peers do from its State."""
    lost = Event(1, 1, 19.9, 0, failover.PEER_LOST, data={"peer": 1, "reason": "paused"})
    confirmed = _follower(2, {5: _state(5, "Accept", 3), 3: _state(3, FOLLOW, 3)})
    confirmed.vars = {**confirmed.vars, "term": 3, "heir": 5, "heir_for": "request"}
    confirmed.gone, confirmed.msg = {1: _state(1, FOLLOW, 2)}, lost
    assert failover.named_heir(confirmed) == 5
    assert not failover._elect_me(confirmed) and failover._elect_other(confirmed)
    heir = _follower(5, {2: _state(2, FOLLOW, 3, heir=5), 3: _state(3, FOLLOW, 3)})
    heir.vars = {**heir.vars, "term": 3}
    heir.gone, heir.msg = {1: _state(1, FOLLOW, 2)}, lost
    assert failover.named_heir(heir) == 5 and failover._elect_me(heir)
    confirmed.peers = {**confirmed.peers, 5: _state(5, LEAD, 4)}  # the heir led on since
    assert failover.named_heir(confirmed) is None


def test_a_robot_back_from_a_pause_does_not_take_the_lead_on_a_naming_since_overtaken() -> None:
    """Chaos `--replay 21:7839`: robot 3 returned the lead naming robot 2 (term 4), robot 2 was
    paused and lost, robot 1 led (term 5) and resigned naming robot 3, and was killed. Robot 2,
    back, still heard robot 3's naming of term 4 and took the lead by the arm beside robot 3,
    the heir robot 1 named. The last naming is the one of the highest term, lost or heard."""
    peers = {3: _state(3, FOLLOW, 4, heir=2), 4: _state(4, FOLLOW, 1)}
    back = _follower(2, peers, stall_s=2.0)
    back.vars = {**back.vars, "term": 2}
    assert _implicit_take(back)  # without robot 1's last State, robot 3's naming stands
    back.gone = {1: _state(1, WAIT, 5, heir=3)}
    assert not _implicit_take(back)
    heir = _follower(3, {2: _state(2, FOLLOW, 2), 4: _state(4, FOLLOW, 1)}, stall_s=2.0)
    heir.gone, heir.vars = {1: _state(1, WAIT, 5, heir=3)}, {**heir.vars, "term": 4}
    assert _implicit_take(heir)


def test_an_implicit_team_pushes_on_for_a_resigner_but_not_for_a_lapsed_or_lost_leader() -> None:
    """`flows.steerless`: nobody leads. A resigner waiting (or just out of its wait) is backing
    off, and its heir feels that only if the followers push on; a leader whose lease lapsed,
    or one lost while leading, steers no more, and the followers hold (`--replay 23:1470`)."""
    resigning = _follower(2, {1: _state(1, WAIT, 3, heir=2), 3: _state(3, FOLLOW, 3)})
    assert not flows.steerless(resigning)
    gave = _follower(2, {1: _state(1, FOLLOW, 3, heir=2), 3: _state(3, FOLLOW, 3)})
    assert not flows.steerless(gave)
    lapsed = State(1, 9, 5.0, FOLLOW, 3, data={"lapsed": True, "heir": -1})
    assert flows.steerless(_follower(2, {1: lapsed, 3: _state(3, FOLLOW, 3)}))
    me_lapsed = _follower(1, {2: _state(2, FOLLOW, 3)})
    me_lapsed.vars = {**me_lapsed.vars, "lapsed": True}
    assert flows.steerless(me_lapsed)
    lost = _follower(2, {3: _state(3, FOLLOW, 3)})
    lost.gone = {1: _state(1, LEAD, 3)}
    assert flows.steerless(lost)
    lost.gone = {1: _state(1, LEAD, 2)}  # a leader lost long ago: the team led on since
    assert not flows.steerless(lost)


def test_followers_feed_forward_the_leaders_frame_turning_not_its_bodys() -> None:
    """`flows.leader_frame_rate`: a unicycle leader turning on the spot (or a holonomic one
    keeping its heading) turns its body, not the frame its followers' places are in; fed its
    body's rate, holonomic followers swung round it until a grasp broke (`--replay 25:6018`)."""
    spinning = State(2, 1, 5.0, LEAD, 3, data={"href": 0.6, "uw": -1.0, "ux": 0.0})
    assert flows.leader_frame_rate(spinning) == 0.0
    turning_the_box = State(2, 1, 5.0, LEAD, 3, data={"href": 0.6, "uw": -0.4, "wf": 0.25})
    assert flows.leader_frame_rate(turning_the_box) == 0.25
    no_reference = State(2, 1, 5.0, LEAD, 3, data={"uw": -1.0})  # its frame is its body's
    assert flows.leader_frame_rate(no_reference) == -1.0
    assert flows.leader_frame(no_reference) == no_reference.pose[2]


def test_a_lapsed_claim_ends_on_a_leader_heard_since_the_lapse_not_on_an_older_state() -> None:
    """`failover._superseded`: robot 4 took the lead (term 2) from robot 2, whose last state it
    heard (lost broadcasts since) still said Lead, term 1, sent before the hand-over; robot 4's
    lease lapsed at once, it dropped its claim on that old state, and nobody led again
    (`--replay 27:1308`). A state sent since the lapse, or a higher term, still ends it."""
    old_lead = State(2, 1, 27.1, LEAD, 1)
    lapsed = _follower(4, {2: old_lead, 3: _state(3, FOLLOW, 1)})
    lapsed.vars = {**lapsed.vars, "term": 2, "lapsed": True, "lapsed_at_s": 27.8}
    assert not failover._superseded(lapsed)
    lapsed.peers = {2: State(2, 9, 27.9, LEAD, 1), 3: _state(3, FOLLOW, 1)}
    assert failover._superseded(lapsed)  # led since: the team replaced it
    lapsed.peers = {2: State(2, 1, 27.1, FOLLOW, 3), 3: _state(3, FOLLOW, 1)}
    assert failover._superseded(lapsed)  # a higher term, however old the state


def test_a_leader_whose_requester_is_lost_leads_on_rather_than_offering_the_lead_to_it() -> None:
    """Chaos `--team --replay 9:70` (found in team mode, replayed here in bench mode): robot 1
    took the lead on robot 2's request, robot 2 was killed, and once the obstacle was passed
    robot 1 returned the lead to it and waited in Wait for its answer to the end of the run."""
    scenario = scenario_of(generate("manipulation", 8029280797071937183, robots=5))
    done = run(scenario, RunOptions(seed=1, comm="explicit"), kill={2: 21.4},
               pause={3: (10.3, 17.8)})  # fmt: skip
    waits = [c for c in done.summary["role_changes"] if c[0] > 21.4 and c[3] == WAIT]
    assert done.summary["completed"], (done.summary["end_reason"], waits)
    assert done.summary["two_leaders"] == 0


def _answer(mode: str, view: View) -> str:
    """The name of the edge out of `mode` that takes the view's message (engine order)."""
    assert view.msg is not None
    edges = [e for e in manipulation.build().edges if e.source == mode]
    for edge in sorted(edges, key=lambda e: -e.priority):
        if edge.receive == view.msg.name and (edge.guard is None or edge.guard(view)):
            return edge.name
    return "unhandled"


def test_an_accept_of_a_settled_offer_is_declined_in_every_mode() -> None:
    """Chaos `--team --replay 10:36`: robot 3, paused through four hand-overs, woke and
    accepted the oldest offer in its queue; its sender had offered newer terms since, took the
    accept for none of its own and did not answer, and robot 3 waited in Accept for good."""
    view = _follower(1, {})
    view.vars = {**view.vars, "term": 5, "offered": 6}
    view.msg = Event(3, 1, 40.0, 1, "accept", 2)
    for mode in (LEAD, FOLLOW, ACCEPT, WAIT):
        assert _answer(mode, view).startswith("decline_late"), mode
    view.msg = replace(view.msg, term=6)  # the offer this robot waits on: taken
    assert _answer(WAIT, view) == "accepted"


def test_an_offer_newer_than_the_one_accepted_is_answered_from_accept() -> None:
    """The offer a robot in Accept waits on is settled once a newer one is made (someone led
    since); the newer one is answered (the sender waits on it), an older one ignored."""
    view = _follower(3, {})
    view.vars = {**view.vars, "term": 1, "offered": 2}
    view.msg = Event(2, 1, 40.0, 3, "offer", 8, data={"reason": "return"})
    assert _answer(ACCEPT, view) == "take_newer_offer"
    for term in (1, 2):
        view.msg = replace(view.msg, term=term)
        assert _answer(ACCEPT, view) == "stale_offer_accept"


def test_a_robot_paused_through_hand_overs_is_declined_the_offer_it_accepts_on_waking() -> None:
    """`--team --replay 10:36` in bench mode: paused from 8.9 s to 39.4 s, robot 3 accepts an
    offer of term 2 on waking; declined, it follows, and takes the next offer made to it."""
    scenario = scenario_of(generate("manipulation", 3255460933422600621, robots=3))
    done = run(scenario, RunOptions(seed=1, comm="explicit"), pause={3: (8.9, 39.4)})
    woke = [c for c in done.summary["role_changes"] if c[0] >= 39.4 and c[1] == 3]
    assert done.summary["completed"], woke
    assert woke[:2] == [[39.4, 3, FOLLOW, ACCEPT], [39.7, 3, ACCEPT, FOLLOW]]
    assert done.summary["two_leaders"] == 0


def test_a_leader_whose_follower_is_held_out_of_its_sight_finds_the_box_stuck_and_passes() -> None:
    """`--team --replay 11:16` in bench mode: six holonomic robots, implicit communication,
    the leader at the box's front killed as it took the lead; the next, at the front's end,
    drove the box until the front follower on the other end was held at an obstacle 1.03 m
    from the leader, past its sensing. Its body rocked in its arm's give, so it never found
    itself wedged and drove for 250 s (in team mode it resigned, but led back to the same place
    after each backup). The box's own speed tells it is stuck; resigning, it records where the
    follower is held, and plans round that place once it leads again."""
    scenario = scenario_of(generate("manipulation", 1998580663537379333, robots=6))
    done = run(scenario, RunOptions(seed=1), kill={2: 3.2})
    changes = [c for c in done.summary["role_changes"] if c[0] > 3.2 and c[3] in (LEAD, WAIT)]
    assert done.summary["completed"], changes
    assert done.summary["two_leaders"] == 0 and done.summary["leader_changes"] <= 4, changes


def test_a_holonomic_team_crawling_with_a_heavy_box_does_not_resign_it_over_and_over() -> None:
    """`--team --replay 11:24`, and fault-free in bench mode: three holonomic robots carry a
    box that needs all three (k = 3), no obstacle; the box moves at a fifth of the leader's
    command, its body with it, and the leader, wedged by its body's speed, resigned every 3 s
    to the end of the run (38 leader changes)."""
    scenario = scenario_of(generate("manipulation", 1815251713172486884, robots=3))
    done = run(scenario, RunOptions(seed=1))
    assert done.summary["completed"], done.summary["end_reason"]
    assert done.summary["leader_changes"] == 0


def test_a_lone_robot_pushing_blind_remembers_every_side_it_felt_the_obstacle_on() -> None:
    """`--team --replay 12:70` in bench mode: two unicycles, implicit communication, the one at
    the box's front killed at 6.6 s. The survivor, pushing from behind, cannot see the obstacle
    its box meets; it felt it on one side, went round, felt it on the other, forgot the first
    and went back, for 220 s. It now plans round the last points it felt."""
    scenario = scenario_of(generate("manipulation", 2542595896818295802, robots=2))
    done = run(scenario, RunOptions(seed=1), kill={1: 6.6})
    assert done.summary["completed"], done.summary["end_reason"]
    assert done.summary["two_leaders"] == 0


def test_a_leader_paused_past_its_lease_takes_the_lead_left_by_a_robot_killed_meanwhile() -> None:
    """`--team --replay 13:92` in bench mode: three holonomic robots; the leader, robot 1, is
    paused from 2.95 s to 31.9 s; robot 2, leading since, is killed at 15.7 s, and robot 3
    alone may not lead (no majority). Robot 1 woke in Lead to the loss of robot 2, took it in
    Lead, stepped down as its lease had lapsed, and nobody led again: its loss was spent, and
    robot 3's election waited on robot 1, the lower id."""
    scenario = scenario_of(generate("manipulation", 4134488447089079308, robots=3))
    done = run(scenario, RunOptions(seed=1), pause={1: (2.95, 31.9)}, kill={2: 15.7})
    woke = [c for c in done.summary["role_changes"] if c[0] >= 31.9]
    assert done.summary["completed"], done.summary["end_reason"]
    assert woke[:1] == [[32.1, 1, FOLLOW, LEAD]] and done.summary["two_leaders"] == 0
