"""What kind of deadlock ended a search run, judged from its final state.

The paper counts a run that reaches its timeout as deadlocked. Not every such run is the
mechanism's deadlock: a team carrying an object can be boxed in by other robots and objects,
and keeps moving, so the supervisor's state-unchanged monitor never fires either. Whatever
ended the run (the supervisor or the timeout) hands its final roles to `deadlock_kind`:

* ``mechanism`` — the paper's deadlock: some robots hold objects and every one of them is in
  AttachLead or Attach, waiting for robots that will not come (the rest explore: with τ too
  high nobody volunteers, or everyone is committed to objects that each lack robots);
* ``navigation`` — a carrying team (Transport) or an approaching robot (Approach) that did not
  get its object home or reach it: a failure to move, not of the role assignment;
* ``other`` — anything else (nobody holds an object, yet objects are left).

Claim counts with Explore: a claiming robot holds no object yet and its utility is Explore's
(`agent.tasks.search.flows`).
"""

from __future__ import annotations

from collections.abc import Mapping

from agent.tasks.search.flows import APPROACH, ATTACH, CLAIM, EXPLORE, LEAD, TRANSPORT

MECHANISM = "mechanism"
NAVIGATION = "navigation"
OTHER = "other"
KINDS = (MECHANISM, NAVIGATION, OTHER)
MOVING = (TRANSPORT, APPROACH)  # roles that must move to make progress
WAITING = (LEAD, ATTACH)  # roles that wait for robots to come
FREE = (EXPLORE, CLAIM)  # roles that hold no object


def deadlock_kind(modes: Mapping[int, str]) -> str:
    """The kind of deadlock of a run whose robots ended in these modes (robot -> mode)."""
    held = [mode for mode in modes.values() if mode not in FREE]
    if any(mode in MOVING for mode in held):
        return NAVIGATION
    if held and all(mode in WAITING for mode in held):
        return MECHANISM
    return OTHER
