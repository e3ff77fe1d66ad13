"""The holonomic follower's control law, eqs. 9–11 (paper §5.1), as `agent.controllers` writes it.

u1 = k1((x_l + D cos th_l) - x) + f(x_a), u2 = k2((y_l + D sin th_l) - y) + g(x_a),
u3 = k3(th_l - th) + h(x_a): the place is held in the leader's frame, the heading follows the
leader's, and the leader's arm estimate moves the follower.
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from agent.controllers import follow_holonomic
from rolecast.sim.world_run import RunOptions, run
from scenarios.load import load_scenario

GAINS = (1.5, 1.5, 2.0)
STILL = (0.0, 0.0, 0.0)


def _law(pose, leader_pose, place, leader_arm=(0.0, 0.0), k_la=0.0, leader_vel=STILL):  # type: ignore[no-untyped-def]
    return follow_holonomic(
        pose, leader_pose, leader_vel, place, GAINS, (0.0, 0.0), 2.0, leader_arm, k_la
    )


def test_at_its_place_with_the_leader_still_the_follower_stays_still() -> None:
    # Behind the leader by D = 1 m in the leader's frame, the leader heading 90 degrees.
    u = _law((0.0, -1.0, math.pi / 2), (0.0, 0.0, math.pi / 2), (-1.0, 0.0, 0.0))
    assert u == pytest.approx((0.0, 0.0, 0.0), abs=1e-12)


@pytest.mark.parametrize("error", [-0.6, -0.2, 0.3, 1.0])
def test_the_turn_rate_follows_the_heading_error(error: float) -> None:
    """Eq. 11: u3 = k3 (th_l - th), the same sign as the error and proportional to it."""
    leader = (0.0, 0.0, 0.4)
    place = (-1.0, 0.0, 0.0)
    c, s = math.cos(leader[2]), math.sin(leader[2])
    at = (-c, -s, leader[2] - error)  # at its place, its heading off by `error`
    u = _law(at, leader, place)
    assert u[2] == pytest.approx(GAINS[2] * error)
    assert u[0] == pytest.approx(0.0, abs=1e-12) and u[1] == pytest.approx(0.0, abs=1e-12)


def test_a_robot_docked_at_another_heading_keeps_that_difference() -> None:
    """A place's heading difference (a follower docked facing the leader) is held, not undone."""
    leader = (0.0, 0.0, 0.0)
    u = _law((1.0, 0.0, math.pi), leader, (1.0, 0.0, math.pi))
    assert u[2] == pytest.approx(0.0, abs=1e-12)


def test_the_place_turns_with_the_leader() -> None:
    """Eqs. 9-10: the offset is D (cos th_l, sin th_l), not fixed in the world."""
    place = (-1.0, 0.0, 0.0)
    here = (-1.0, 0.0, 0.0)  # behind a leader heading east
    assert _law(here, (0.0, 0.0, 0.0), place)[:2] == pytest.approx((0.0, 0.0), abs=1e-12)
    # The leader turned to face north: the place is now 1 m south of it.
    ux, uy, _ = _law(here, (0.0, 0.0, math.pi / 2), place)
    assert ux == pytest.approx(GAINS[0] * 1.0) and uy == pytest.approx(GAINS[1] * -1.0)


def test_the_output_changes_with_the_leaders_arm_estimate() -> None:
    """f, g: the follower moves the box against the leader's deflection (relaxing that arm)."""
    pose, leader, place = (-1.0, 0.0, 0.0), (0.0, 0.0, 0.0), (-1.0, 0.0, 0.0)
    relaxed = _law(pose, leader, place, (0.0, 0.0), 1.0)
    pulled = _law(pose, leader, place, (-0.04, 0.01), 1.0)  # the box lags behind the leader
    assert relaxed[:2] == pytest.approx((0.0, 0.0), abs=1e-12)
    assert pulled[0] == pytest.approx(0.04) and pulled[1] == pytest.approx(-0.01)
    assert _law(pose, leader, place, (-0.04, 0.01), 0.0)[:2] == pytest.approx((0.0, 0.0))


def test_the_leaders_velocity_is_fed_forward_as_the_formations() -> None:
    """At its place, the follower moves with the rigid formation: v_l + w_l x r."""
    u = _law((-1.0, 0.0, 0.0), (0.0, 0.0, 0.0), (-1.0, 0.0, 0.0), leader_vel=(0.2, 0.0, 0.5))
    assert u == pytest.approx((0.2, -0.5, 0.5))


TURNING = Path(__file__).resolve().parents[1] / "scenarios" / "manipulation" / "turning-box.toml"


@pytest.mark.parametrize("comm", ["explicit", "implicit"])
@pytest.mark.parametrize("seed", range(1, 11))
def test_holonomic_robots_turn_the_box_a_quarter_turn_and_more_and_deliver_it(
    comm: str, seed: int
) -> None:
    """`turning-box.toml`: the box lies east-west, the goal is north-north-west, and the box is
    carried lengthwise: the formation turns it by more than 90 degrees about its centre, the
    follower on eqs. 9–11, and delivers it, with one leader at a time, at 30% loss."""
    turned = [0.0]

    class Turn:
        def on_tick(self, snapshot, results, bench, obs):  # type: ignore[no-untyped-def]
            turned[0] = max(turned[0], snapshot.objects[0].pose[2])

    sc = load_scenario(TURNING)
    summary = run(sc, RunOptions(seed=seed, loss_p=0.3, comm=comm), recorder=Turn()).summary
    assert summary["completed"] and summary["two_leaders"] == 0
    assert math.degrees(turned[0]) > 90.0
    assert summary["dropped"] == 0
