"""A leader finds the box stuck by the box, not by its own body, and remembers where a
follower was held (`flows.box_speed`, `flows.wedged`, `flows.held`).

Chaos ``--team --replay 11:16``: six holonomic robots, implicit communication, the leader at the
box's front killed as it took the lead. The next leader, at the front's end, drove until the
follower at the other end was held at an obstacle past the leader's sensing; its body rocked
in its arm's give (a second one way, a second back), so its speed never said it was wedged.
"""

from __future__ import annotations

import math
from random import Random

from agent.automaton.model import View
from agent.tasks.manipulation import flows
from wire.body import ObjectSeen, Observation, ObstacleSeen
from wire.messages import State

BOX = (4.0, 3.0)


def _leader(
    *,
    cmd: tuple[float, float, float] = (0.3, 0.0, 0.0),
    vel: tuple[float, float, float] = (0.0, 0.0, 0.0),
    smoothed: tuple[float, float] = BOX,
    lead_s: float = 10.0,
    wedged_s: float = 0.0,
    follower_arm: tuple[float, float] = (0.0, 0.0),
    follower_holonomic: bool = True,
    leader_holonomic: bool = True,
    obstacle: tuple[float, float] | None = None,
) -> View:
    """Robot 1 leading from the box's front (box at BOX, goal to the east), robot 2 following
    at the box's back with its arm deflected by `follower_arm` (limit 0.08 m)."""
    params = {
        "box": 9, "team": [1, 2], "offsets": {1: (0.5, 0.0), 2: (-0.5, 0.0)},
        "goal": (10.0, 2.0, 12.0, 4.0), "arena": (0.0, 0.0, 14.0, 8.0),
        "holonomic": {1: leader_holonomic, 2: follower_holonomic}, "arm_max_m": {1: 0.08, 2: 0.08},
    }  # fmt: skip
    view = View(1, params, Random(0))
    seen = () if obstacle is None else (ObstacleSeen(1, obstacle[0], obstacle[1], 1.0),)
    box = (ObjectSeen(9, BOX[0], BOX[1], 1, 1.0),)
    pose = (BOX[0] + 0.5, BOX[1], 0.0)
    view.obs = Observation(0, 1, 20.0, 1, pose, vel, grasping=9, objects=box, obstacles=seen)
    view.cmd = cmd
    view.vars = {
        "lead_s": lead_s, "wedged_s": wedged_s, "box_fx": smoothed[0], "box_fy": smoothed[1],
        "side": 0.0, "side_x": math.inf, "side_y": math.inf,
        "felt": (),
    }  # fmt: skip
    arm = {"ax": follower_arm[0], "ay": follower_arm[1]}
    view.peers = {2: State(2, 1, 20.0, flows.FOLLOW, 1, pose=(BOX[0] - 0.5, BOX[1], 0.0), data=arm)}
    return view


def test_a_rocking_leader_is_wedged_when_the_box_stands() -> None:
    rocking = (0.25, 0.0, 0.3)  # its body swings in its arm's give at most of its command
    stuck = _leader(vel=rocking, smoothed=(BOX[0] - 0.005, BOX[1]))
    speed = flows.box_speed(stuck)
    assert speed is not None and speed < 0.03
    assert flows.wedged(stuck)
    moving = _leader(vel=rocking, smoothed=(BOX[0] - 0.25, BOX[1]))  # the box at 0.25 m/s
    assert flows.box_speed(moving) == 0.25 and not flows.wedged(moving)
    slow = _leader(vel=rocking, smoothed=(BOX[0] - 0.05, BOX[1]))  # a slow push goes on
    assert not flows.wedged(slow)


def test_a_heavy_box_crawling_with_its_team_is_progress_for_a_holonomic_leader() -> None:
    """`--team --replay 11:24`, fault-free: three robots move a box that needs all three at a
    fifth of their command, their bodies with it; the leader resigned every 3 s."""
    crawl = {"vel": (0.06, 0.0, 0.0), "smoothed": (BOX[0] - 0.06, BOX[1])}
    assert not flows.wedged(_leader(**crawl))
    # A unicycle leader still reads its body: as before, wedged.
    assert flows.wedged(_leader(**crawl, leader_holonomic=False))
    assert flows.wedged(_leader(vel=(0.25, 0.0, 0.0), smoothed=(BOX[0] - 0.005, BOX[1]),
                                leader_holonomic=False))  # fmt: skip


def test_the_box_speed_is_not_read_while_its_smoothing_settles() -> None:
    fresh = _leader(vel=(0.25, 0.0, 0.0), lead_s=1.0)  # the smoothing starts at the box
    assert flows.box_speed(fresh) is None and not flows.wedged(fresh)


def test_a_leader_resigning_wedged_records_where_a_holonomic_follower_is_held() -> None:
    held = _leader(wedged_s=3.0, follower_arm=(0.05, 0.0))  # 0.62 of its limit
    point = flows.held(held)
    felt_x, felt_y = point["felt"]
    assert felt_y == BOX[1] and felt_x > BOX[0] - 0.5  # ahead of it
    assert flows.held(_leader(wedged_s=3.0, follower_arm=(0.02, 0.0))) == {}  # not strained
    assert flows.held(_leader(wedged_s=1.0, follower_arm=(0.05, 0.0))) == {}  # not wedged
    # A unicycle follower's arm strains in turns: no evidence of an obstacle.
    turning = _leader(wedged_s=3.0, follower_arm=(0.05, 0.0), follower_holonomic=False)
    assert flows.held(turning) == {}
    # An obstacle in the leader's own sight: the wedge may be its, nothing is recorded.
    seen = _leader(wedged_s=3.0, follower_arm=(0.05, 0.0), obstacle=(5.5, 3.1))
    assert flows.held(seen) == {}


def test_a_follower_state_with_a_malformed_arm_counts_as_no_strain() -> None:
    view = _leader(wedged_s=3.0)
    view.peers = {2: State(2, 1, 20.0, flows.FOLLOW, 1, data={"ax": "x", "ay": 0.0})}
    assert flows.peer_strain(view, 2) == 0.0 and flows.held(view) == {}
