"""Patrol's flows (`agent.tasks.patrol`): a scout goes round the loop to its next waypoint,
never across the block the loop goes round, and an escort's V follows the leg the scout is on.

Team chaos ``--replay 13:51``: robot 1, an escort paused where it stood on the loop's far side,
took the Scout role for waypoint 1 on the near side; it headed straight for it, met the block
inside the loop, and stood pressed against its flat top (the obstacle's push straight up, the
waypoint's pull straight down) until the run timed out."""

from __future__ import annotations

from random import Random

import pytest

from agent.automaton.model import View
from agent.tasks import patrol
from agent.tasks.patrol.automaton import escort_flow, scout_flow
from wire.body import Observation, ObstacleSeen
from wire.messages import State

LOOP = [[1.81, 1.81], [6.54, 1.81], [11.28, 1.81], [11.28, 7.09], [6.54, 7.09], [1.81, 7.09]]
BLOCK_TOP = 5.59  # the block inside the loop (3.31..9.78 by 3.31..5.59)


def _view(robot: int, pose: tuple[float, float], wp: int, peers: dict[int, State]) -> View:
    params = {**patrol.DEFAULTS, "waypoints_m": LOOP, "team": [1, 2, 3]}
    view = View(robot, params, Random(0))
    view.vars = {**{v.name: v.initial for v in patrol.build().variables.values()}, "wp": wp}
    view.peers = peers
    x, y = pose
    seen = (ObstacleSeen(1, x, BLOCK_TOP, y - BLOCK_TOP),) if x < 9.78 and y > BLOCK_TOP else ()
    view.obs = Observation(0, 1, 80.0, robot, (x, y, 0.0), (0.0, 0.0, 0.0), obstacles=seen)
    return view


def test_a_scout_far_from_the_leg_to_its_waypoint_goes_round_the_loop_not_into_the_block() -> None:
    vx, vy, _ = scout_flow(_view(1, (6.54, 5.79), 1, {})).u
    assert vy > 0.0 and vx < 0.0, (vx, vy)  # out to the top leg, then on round it to the west


def test_a_scout_on_the_leg_to_its_waypoint_aims_a_gap_ahead_on_it() -> None:
    vx, vy, _ = scout_flow(_view(1, (4.0, 1.7), 1, {})).u
    assert vx > 0.0 and vy / vx == pytest.approx(0.11 / 0.8), (vx, vy)  # a gap ahead on the leg
    vx, vy, _ = scout_flow(_view(1, (6.45, 1.81), 2, {})).u  # just past waypoint 1
    assert vx > 0.0 and abs(vy) < 1e-9, (vx, vy)


def test_an_escort_keeps_its_v_behind_the_scout_along_the_leg_the_scout_is_on() -> None:
    scout = State(1, 1, 80.0, patrol.SCOUT, 2, pose=(4.0, 7.09, 0.0), data={"wp": 1})
    vx, vy, _ = escort_flow(_view(2, (4.0, 7.09), 2, {1: scout})).u  # at the scout: behind it
    assert vx > 0.0 and abs(vy) < abs(vx), (vx, vy)  # the scout goes west on the top leg
