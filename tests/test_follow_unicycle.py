"""Eqs. 7-8 (`agent.controllers.follow_unicycle`): the follower turns towards the leader's
heading whichever way the leader drives, so a formation backed up after a resignation does not
jackknife (read as a passive rear wheel, eq. 8 turns away from it in reverse)."""

from __future__ import annotations

import math

import pytest

from agent.controllers import follow_unicycle
from rolecast.chaos.case import Case, draw
from rolecast.chaos.generate import scenario_of
from rolecast.sim.world_run import RunOptions, run

ARM0 = (0.0, 0.0, 0.0, 0.0)


@pytest.mark.parametrize("leader_v", [0.3, -0.15], ids=["forward", "reverse"])
@pytest.mark.parametrize("off", [0.3, -0.3])
def test_the_follower_turns_towards_the_leaders_heading(leader_v: float, off: float) -> None:
    v, _, omega = follow_unicycle((0.0, 0.0, off), 0.0, leader_v, 1.0, ARM0, 1.0, 1.0)
    assert omega * off < 0.0, omega  # back towards heading 0
    assert v == pytest.approx(leader_v * math.cos(off))  # eq. 7 unchanged


def test_the_arm_terms_still_add() -> None:
    v, _, omega = follow_unicycle((0.0, 0.0, 0.0), 0.0, -0.15, 1.0, (0.02, 0.01, 0, 0), 2.0, 3.0)
    assert (v, omega) == pytest.approx((-0.15 + 0.04, 0.03))


def test_four_unicycles_backed_up_after_a_resignation_drive_on_and_finish() -> None:
    """`rolecast chaos --replay 27:285` without its faults: four unicycles carry a box that
    needs three; each backup after a resignation jackknifed the followers ahead of the leader
    backing up, and the run timed out at 182 s with the leader resigning at the same place."""
    drawn = draw(Case(27, 285, "manipulation"))
    done = run(scenario_of(drawn.gen), RunOptions(seed=Case(27, 285, "manipulation").seed("run")))
    assert done.summary["completed"], done.summary["end_reason"]
    assert done.summary["two_leaders"] == 0 and done.summary["dropped"] == 0
