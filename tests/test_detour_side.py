"""A leader keeps the side it passes an obstacle on (`flows.detour_side`, `controllers.plan`).

Chaos ``--replay 23:24`` (fault-free): the box came to an obstacle near the arena's bottom wall.
Planned afresh each tick, the way round flipped between the side the wall squeezes and the
far side as the box moved; pulled half one way and half the other, the box went straight on
into the obstacle and the leader resigned at it 21 times until the run timed out. A leader
now keeps the side it chose for an obstacle while that way is at most 1.5 times the other.
"""

from __future__ import annotations

import math
from random import Random

from agent.automaton.model import View
from agent.controllers import path_length, plan
from agent.tasks.manipulation import flows
from wire.body import ObjectSeen, Observation, ObstacleSeen

GOAL = (10.0, 0.0)


def test_a_forced_side_puts_the_first_detour_on_that_side() -> None:
    points = [(5.0, 0.1)]  # a little left of the straight way: the right side is the default
    default = plan((0.0, 0.0), GOAL, points, 1.0)
    left = plan((0.0, 0.0), GOAL, points, 1.0, side=1.0)
    right = plan((0.0, 0.0), GOAL, points, 1.0, side=-1.0)
    assert default[0][1] < 0.0 and right == default
    assert left[0][1] > 0.0 and left[-1] == right[-1] == GOAL


def _leader(
    box: tuple[float, float], obstacle: tuple[float, float], side: float, reach: float = 0.0
) -> View:
    """Robot 1 leading a lone robot's box at `box` (its place `reach` from the box centre),
    an obstacle point in sight, a wall along y = 0 (the arena 0..12 x 0..8)."""
    params = {
        "box": 9, "team": [1], "offsets": {1: (reach, 0.0)}, "goal": (11.0, 1.0, 12.0, 2.0),
        "arena": (0.0, 0.0, 12.0, 8.0), "robot_clearance_m": 0.5, "holonomic": {1: True},
    }  # fmt: skip
    view = View(1, params, Random(0))
    seen = ObstacleSeen(1, obstacle[0], obstacle[1], 1.0)
    view.obs = Observation(0, 1, 5.0, 1, (box[0], box[1], 0.0), (0.0, 0.0, 0.0),
                           objects=(ObjectSeen(9, box[0], box[1], 1, 1.0),),
                           obstacles=(seen,))  # fmt: skip
    view.vars = {
        "side": side, "side_x": obstacle[0], "side_y": obstacle[1],
        "felt": (),  # nothing felt (`flows.felt`)
    }  # fmt: skip
    return view


def test_the_side_kept_for_an_obstacle_holds_while_its_way_is_not_much_longer() -> None:
    # The goal is low on the right, the obstacle in the way just above the straight line:
    # passing below (right, -1) is shorter, above (left, +1) a little longer.
    fresh = flows.detour_side(_leader((3.0, 2.5), (7.0, 2.2), 0.0))
    assert fresh is not None and fresh[0] == -1.0  # nothing kept: the shorter way
    kept = flows.detour_side(_leader((3.0, 2.5), (7.0, 2.2), 1.0))
    assert kept is not None and kept[0] == 1.0  # kept: still within 1.5 times the other
    start, goal = (3.0, 2.5), flows.goal_center(_leader((3.0, 2.5), (7.0, 2.2), 0.0))
    ways = {s: path_length(start, plan(start, goal, [(7.0, 2.2)], 1.0, side=s)) for s in (1, -1)}
    assert ways[1.0] > ways[-1.0]


def test_a_kept_side_is_given_up_when_its_way_gets_much_longer_or_the_obstacle_is_another() -> None:
    # A formation 1 m in radius, an obstacle by the bottom wall: the way below it is squeezed.
    near = flows.detour_side(_leader((4.0, 1.8), (7.0, 1.2), -1.0, reach=1.0))
    assert near is not None and near[0] == -1.0  # below: 9.8 m, above: 8.3 m, kept
    assert flows.detour_side(_leader((4.0, 1.8), (7.0, 1.2), 0.0, reach=1.0)) == (1.0, 7.0, 1.2)
    squeezed = flows.detour_side(_leader((6.0, 2.6), (7.0, 1.9), -1.0, reach=1.0))
    assert squeezed is not None and squeezed[0] == 1.0  # below: 11.4 m (no room), above: 7.0 m
    other = _leader((3.0, 2.5), (7.0, 2.2), 1.0)
    other.vars = {**other.vars, "side_x": 2.0, "side_y": 7.0}  # kept for another obstacle
    choice = flows.detour_side(other)
    assert choice is not None and choice[0] == -1.0
    assert flows.side_changed(other)
    assert not flows.side_changed(_leader((3.0, 2.5), (7.0, 2.2), -1.0))


def test_a_box_already_too_near_an_obstacle_heads_out_before_it_goes_round() -> None:
    """Chaos ``--replay 25:1182``: the box 0.77 m from an obstacle point, with 1.2 m of
    clearance, headed straight for its detour, cutting inside the clearance, and a follower
    pinned at the obstacle was stretched until its grasp broke. The first waypoint is now on
    the clearance circle, part of the way round towards the detour."""
    point, start = (5.0, 0.0), (4.5, 0.4)  # 0.64 m from the point, clearance 1 m
    path = plan(start, GOAL, [point], 1.0, side=1.0)
    out, detour = path[0], path[1]
    assert math.hypot(out[0] - point[0], out[1] - point[1]) >= 1.0
    here = math.atan2(start[1] - point[1], start[0] - point[0])
    went = math.atan2(out[1] - point[1], out[0] - point[0])
    assert 0.0 < abs(math.remainder(went - here, 2.0 * math.pi)) <= 0.6 + 1e-9
    assert detour[1] > 0.0 and path[-1] == GOAL  # then round the left, as the side says
    far = plan((0.0, 0.0), GOAL, [point], 1.0, side=1.0)  # from outside: no escape point
    assert math.hypot(far[0][0] - point[0], far[0][1] - point[1]) >= 1.5 - 1e-9
