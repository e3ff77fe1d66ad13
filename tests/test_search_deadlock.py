"""The kind of a search run's deadlock (`rolecast.tasks.search_deadlock`): the mechanism's
(robots waiting at objects for robots that will not come) or a team that could not move.
The classifier from constructed final states, then real runs of the paper's scenario."""

from __future__ import annotations

from pathlib import Path

import pytest

from rolecast.sim.world_run import RunOptions, run_file
from rolecast.tasks.search_deadlock import MECHANISM, NAVIGATION, OTHER, deadlock_kind

PAPER = Path(__file__).resolve().parents[1] / "scenarios" / "search" / "paper.toml"

FINAL_STATES = [
    # the paper's deadlock: leaders and their attached robots wait; the rest explore or claim
    ({1: "AttachLead", 2: "Attach", 3: "AttachLead", 4: "Explore", 5: "Claim"}, MECHANISM),
    ({1: "AttachLead", 2: "AttachLead", 3: "AttachLead"}, MECHANISM),
    # a carrying team boxed in, whatever the others do
    ({1: "Transport", 2: "Transport", 3: "AttachLead", 4: "Attach", 5: "Explore"}, NAVIGATION),
    ({1: "Transport", 2: "Transport", 3: "Explore"}, NAVIGATION),
    # a robot that never reaches the object it committed to
    ({1: "AttachLead", 2: "Approach", 3: "Explore"}, NAVIGATION),
    # nobody holds an object, yet objects are left
    ({1: "Explore", 2: "Explore", 3: "Claim"}, OTHER),
    ({}, OTHER),
    # a mode the task does not have holds no object the mechanism waits on
    ({1: "AttachLead", 2: "Lost"}, OTHER),
]


@pytest.mark.parametrize(("modes", "kind"), FINAL_STATES)
def test_a_final_state_gives_its_kind(modes: dict[int, str], kind: str) -> None:
    assert deadlock_kind(modes) == kind


# Seeds of the paper's scenario at τ = 0.2 that reach the 2,400 s timeout with a carrying team
# boxed in (found by `rolecast sweep tau scenarios/search/paper.toml --taus 0.2 --runs 50`:
# 12, 22, 44 and 49 since carriers let go at the tick they see their object in the goal;
# 11 and 12 before).
NAVIGATION_SEEDS = (12, 22)


@pytest.mark.slow
@pytest.mark.parametrize("seed", NAVIGATION_SEEDS)
def test_a_carrying_team_boxed_in_until_the_timeout_is_a_navigation_failure(seed: int) -> None:
    summary = run_file(PAPER, RunOptions(seed=seed, tau=0.2)).summary
    assert summary["deadlocked"] and summary["deadlock_by"] == "timeout", summary["end_reason"]
    assert summary["deadlock_kind"] == NAVIGATION
    roles = [role for held in summary["waiting"].values() for role in held["robots"].values()]
    assert "Transport" in roles  # the team that never got its object home
    assert summary["safety_violations"] == [] and summary["two_leaders"] == 0
