"""With a limited radio: a leader nobody joins steps down (`agent.tasks.search.claims.local_free`).

A robot volunteers only to a leader near enough to hear it (`claims.recruit_reach_m`), so a
team of leaders each far from the others' objects could wait for ever, none within reach of
another. A leader that nobody has joined within ``lonely_s`` of taking the lead gives the
object up: it ignores it for ``ignore_s`` (its claim, kept by nobody else, simply ends) and
explores again, where it can join the others. So does a leader with nobody in its team that
no longer sees its object: out of its sight, it may be out of range of a robot that sees the
object and claims it. With an unlimited radio this never fires.
"""

from __future__ import annotations

from agent.automaton.model import View
from agent.tasks.search.claims import Assign, give_up, without
from agent.tasks.search.flows import cfg, local_claims, seen
from wire.body import NO_OBJECT

LONELY_S = 20.0  # shorter than the deadlock supervisor's 30 s of no change


def lonely(view: View) -> bool:
    """A leader with a limited radio whom nobody has joined for LONELY_S since it took the
    lead, or who has nobody in its team and no longer sees its object.

    Only robots that see an object claim it, so the claims on one object come from within
    sensing range of it; a leader that sees its object is within range of every such claimant
    and answers it (``taken``), and a leader's team answers for it (`claims._local_claimant`).
    A lone leader out of sight of its object could answer none: it gives the object up."""
    if not local_claims(cfg(view)) or view.tuple_var("committed"):
        return False
    if seen(view, view.int_var("obj")) is None:
        return True
    return view.now_s >= view.float_var("role_t") + LONELY_S


def step_down(view: View) -> Assign:
    """AttachLead → Explore: hold nothing, count nobody, leave the object be for a while."""
    obj = view.int_var("obj")
    return {
        **give_up(view),
        "leader": NO_OBJECT,
        "missing": 0,
        "committed": (),
        "attached": (),
        "bids": (),
        "claims": without(view.tuple_var("claims"), obj, 3),
    }
