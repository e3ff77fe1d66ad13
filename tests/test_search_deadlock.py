"""The kind of a search run's deadlock (`rolecast.tasks.search_deadlock`): the mechanism's
(robots waiting at objects for robots that will not come) or a team that could not move."""

from __future__ import annotations

import pytest

from rolecast.tasks.search_deadlock import MECHANISM, NAVIGATION, OTHER, deadlock_kind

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
