"""With a limited radio: a leader nobody joins steps down (`agent.tasks.search.claims.local_free`).

A robot volunteers only to a leader near enough to hear it (`claims.recruit_reach_m`), so a
team of leaders each far from the others' objects could wait for ever, none within reach of
another. A leader that nobody has joined within ``lonely_s`` of taking the lead gives the
object up: it ignores it for ``ignore_s`` (its claim, kept by nobody else, simply ends) and
explores again, where it can join the others. With an unlimited radio this never fires.
"""

from __future__ import annotations

from agent.automaton.model import View
from agent.tasks.search.claims import Assign, give_up, without
from agent.tasks.search.flows import cfg, local_claims
from wire.body import NO_OBJECT

LONELY_S = 20.0  # shorter than the deadlock supervisor's 30 s of no change


def lonely(view: View) -> bool:
    """A leader with a limited radio whom nobody has joined for LONELY_S since it took the lead."""
    if not local_claims(cfg(view)) or view.tuple_var("committed"):
        return False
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
