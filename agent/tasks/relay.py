"""Relay: a leader role handed around a ring by role exchange (the example task).

Theory of operation
-------------------
Lead is exclusive and carries a term. The leader holds the role for ``hold_s`` sim seconds,
then hands it to the next robot of the ring with a three-message exchange, every message sent
through the reliable layer (retransmitted until acknowledged):

    leader    Lead --offer(t+1)--> Wait          (stops leading *before* it offers)
    next      Follow --accept(t+1)--> Accept     (does not lead yet)
    leader    Wait --confirm(t+1)--> Follow
    next      Accept --(confirm)--> Lead          (term t+1)

Only the holder of term t can offer term t+1 and it offers once, so only one confirm for a term
ever exists, and a robot leads only on that confirm: never two leaders at one sim time, whatever
the network loses, duplicates or reorders. An offer, accept or confirm of a term the receiver has
already passed is consumed and ignored, so handling is idempotent. After ``terms_max`` terms the
last leader keeps the role.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from agent.automaton.model import (
    Automaton,
    Edge,
    EdgeKind,
    Effect,
    Mode,
    Outgoing,
    Value,
    Variable,
    View,
    timer,
)

NAME = "relay"
DEFAULTS: Mapping[str, Any] = {"hold_s": 1.0, "terms_max": 8}


def _int(view: View, name: str) -> int:
    value = view.vars[name]
    assert isinstance(value, int)
    return value


def _next_in_ring(view: View) -> int:
    ring: Sequence[int] = view.params["ring"]
    return ring[(ring.index(view.robot) + 1) % len(ring)]


def _held_long_enough(view: View) -> bool:
    held = view.vars["held_s"]
    assert isinstance(held, float)
    hold_s = float(view.params["hold_s"])
    return held >= hold_s and _int(view, "term") < int(view.params["terms_max"])


def _offer(view: View) -> list[Outgoing]:
    term = _int(view, "term") + 1
    return [Outgoing("offer", _next_in_ring(view), term, reliable=True)]


def _offered(view: View) -> Mapping[str, Value]:
    return {"offered": _int(view, "term") + 1}


def _msg_term(view: View) -> int:
    assert view.msg is not None
    return view.msg.term


def _matches_offered(view: View) -> bool:
    return _msg_term(view) == _int(view, "offered")


def _confirm(view: View) -> list[Outgoing]:
    assert view.msg is not None
    return [Outgoing("confirm", view.msg.sender, _msg_term(view), reliable=True)]


def _newer_than_known(view: View) -> bool:
    return _msg_term(view) > _int(view, "term")


def _stale(view: View) -> bool:
    return not _newer_than_known(view)


def _accept(view: View) -> list[Outgoing]:
    assert view.msg is not None
    return [Outgoing("accept", view.msg.sender, _msg_term(view), reliable=True)]


def _take_msg_term(view: View) -> Mapping[str, Value]:
    return {"term": _msg_term(view)}


def _matches_pending(view: View) -> bool:
    return _msg_term(view) == _int(view, "term")


def _restart_hold(view: View) -> Effect:
    return Effect({"held_s": 0.0})


def build() -> Automaton:
    """The relay automaton: Follow, Lead (exclusive), Wait and Accept."""
    modes = [
        Mode("Follow", doc="not leading; waits for an offer"),
        Mode("Lead", on_entry=_restart_hold, exclusive=True, doc="holds the term"),
        Mode("Wait", doc="offered the lead; waits for the accept (paper's Wait)"),
        Mode("Accept", doc="accepted an offer; waits for the confirm"),
    ]
    ignore = [
        Edge(
            m,
            m,
            EdgeKind.SELF,
            priority=10 + i,
            guard=_stale,
            receive="offer",
            name=f"stale_offer_{m}",
        )
        for i, m in enumerate(("Follow", "Lead", "Wait", "Accept"))
    ]
    edges = [
        Edge(
            "Lead",
            "Wait",
            EdgeKind.EXCHANGE,
            priority=1,
            guard=_held_long_enough,
            reset=_offered,
            send=_offer,
            emits=("offer",),
            name="hand_over",
        ),
        Edge(
            "Wait",
            "Follow",
            EdgeKind.EXCHANGE,
            priority=1,
            guard=_matches_offered,
            receive="accept",
            reset=lambda v: {"term": _msg_term(v)},
            send=_confirm,
            emits=("confirm",),
            name="accepted",
        ),
        Edge(
            "Follow",
            "Accept",
            EdgeKind.EXCHANGE,
            priority=1,
            guard=_newer_than_known,
            receive="offer",
            reset=_take_msg_term,
            send=_accept,
            emits=("accept",),
            name="take_offer",
        ),
        Edge(
            "Accept",
            "Lead",
            EdgeKind.EXCHANGE,
            priority=1,
            guard=_matches_pending,
            receive="confirm",
            name="confirmed",
        ),
        *ignore,
    ]
    variables = [
        Variable("term", 0),
        Variable("offered", 0),
        timer("held_s"),
    ]
    return Automaton(NAME, modes, edges, variables, initial="Follow", doc=__doc__ or "")


def initial_mode(robot: int, ring: Sequence[int]) -> tuple[str, Mapping[str, Value]]:
    """The first robot of the ring starts leading term 1; the others follow."""
    if robot == ring[0]:
        return "Lead", {"term": 1}
    return "Follow", {}


def finished(modes: Mapping[int, str], terms: Mapping[int, Value], terms_max: int) -> bool:
    """True once the last term is led and no exchange is in flight."""
    settled = all(m in ("Lead", "Follow") for m in modes.values())
    return settled and any(modes[r] == "Lead" and terms[r] == terms_max for r in modes)
