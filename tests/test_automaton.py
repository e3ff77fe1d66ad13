"""The automaton model: validation errors, drawing and parallel composition."""

from __future__ import annotations

import re

import pytest

from agent.automaton import Automaton, AutomatonError, Edge, EdgeKind, Mode, Variable
from agent.automaton.compose import compose
from agent.automaton.draw import to_dot, to_mermaid, to_text
from agent.spec import automaton_of
from agent.tasks import relay
from rolecast.tasks.registry import automata

A, R, X, S = EdgeKind.ALLOCATION, EdgeKind.REALLOCATION, EdgeKind.EXCHANGE, EdgeKind.SELF


def two_roles(**over: object) -> Automaton:
    modes = over.pop("modes", [Mode("Explore"), Mode("Done", terminal=True)])
    edges = over.pop("edges", [Edge("Explore", "Done", A, name="found")])
    return Automaton("t", modes, edges, **over)  # type: ignore[arg-type]


def test_a_valid_two_role_automaton_builds() -> None:
    a = two_roles()
    assert a.initial == "Explore"
    assert [e.label for e in a.out_edges["Explore"]] == ["found"]


@pytest.mark.parametrize(
    ("modes", "edges", "initial", "message"),
    [
        (
            [Mode("A"), Mode("B", terminal=True)],
            [Edge("A", "C", A)],
            "",
            "edge 'A->C': unknown mode 'C'",
        ),
        (
            [Mode("A"), Mode("B", terminal=True), Mode("Lost", terminal=True)],
            [Edge("A", "B", A)],
            "",
            "mode 'Lost': unreachable",
        ),
        (
            [Mode("A"), Mode("B")],
            [Edge("A", "B", A)],
            "",
            "mode 'B': not terminal and has no edge out",
        ),
        (
            [Mode("A"), Mode("B", terminal=True), Mode("C", terminal=True)],
            [Edge("A", "B", A, priority=1, name="e1"), Edge("A", "C", R, priority=1, name="e2")],
            "",
            "edge 'e2': priority 1 duplicates edge 'e1' out of mode 'A'",
        ),
        ([Mode("A"), Mode("B", terminal=True)], [Edge("A", "B", A)], "Z", "initial mode 'Z'"),
        ([Mode("A"), Mode("A")], [], "", "mode 'A': declared twice"),
        (
            [Mode("A"), Mode("B", terminal=True, parent="P")],
            [Edge("A", "B", A)],
            "",
            "mode 'B': unknown parent mode 'P'",
        ),
        (
            [Mode("A"), Mode("T"), Mode("L", parent="T", terminal=True)],
            [Edge("A", "T", A)],
            "",
            "mode 'T': composite mode needs an initial sub-mode",
        ),
        (
            [Mode("A"), Mode("B", terminal=True)],
            [Edge("A", "B", S)],
            "",
            "a self-transition must keep its mode",
        ),
        (
            [Mode("A"), Mode("B", terminal=True)],
            [Edge("A", "A", X), Edge("A", "B", A, priority=1)],
            "",
            "declare it kind=EdgeKind.SELF",
        ),
        (
            [Mode("A", rates={"nope": 1.0}), Mode("B", terminal=True)],
            [Edge("A", "B", A)],
            "",
            "rate for unknown variable 'nope'",
        ),
        (
            [Mode("A"), Mode("B", terminal=True)],
            [Edge("A", "B", A, send=lambda v: [])],
            "",
            "sends messages but declares no emits",
        ),
        ([Mode("my role")], [], "", "name must be an identifier"),
    ],
)
def test_validation_names_the_culprit(
    modes: list[Mode], edges: list[Edge], initial: str, message: str
) -> None:
    with pytest.raises(AutomatonError, match=re.escape(message)):
        Automaton("t", modes, edges, initial=initial)


def test_hierarchy_enters_the_initial_submode_and_outer_edges_apply() -> None:
    modes = [
        Mode("Dock"),
        Mode("Transport", initial="Follow"),
        Mode("Lead", parent="Transport", exclusive=True),
        Mode("Follow", parent="Transport"),
        Mode("Done", terminal=True),
    ]
    edges = [
        Edge("Dock", "Transport", A),
        Edge("Follow", "Lead", X),
        Edge("Lead", "Follow", X),
        Edge("Transport", "Done", A),
    ]
    a = Automaton("m", modes, edges)
    assert a.leaf_of("Transport") == "Follow"
    assert a.chain("Lead") == ("Transport", "Lead")
    assert a.exclusive_modes() == ("Lead",)


def test_variables_declared_twice_is_an_error() -> None:
    with pytest.raises(AutomatonError, match="variable 'x' declared twice"):
        two_roles(variables=[Variable("x"), Variable("x")])


def test_registry_lists_relay_and_builds_it() -> None:
    assert automata()["relay"] is relay
    assert automaton_of("agent.tasks.relay").exclusive_modes() == ("Lead",)
    with pytest.raises(ImportError):
        automaton_of("agent.tasks.nope")


MERMAID_LINE = re.compile(
    r"^(stateDiagram-v2"
    r"|\s+state [A-Za-z_]\w* \{"
    r"|\s+[A-Za-z_]\w* : [A-Za-z_]\w*"
    r"|\s+\}"
    r"|\s+(\[\*\]|[A-Za-z_]\w*) --> (\[\*\]|[A-Za-z_]\w*)( : [\w ?!,.-]+)?)$"
)


def test_mermaid_is_well_formed() -> None:
    text = to_mermaid(relay.build())
    lines = text.splitlines()
    assert lines[0] == "stateDiagram-v2"
    bad = [ln for ln in lines if not MERMAID_LINE.match(ln)]
    assert bad == []
    assert text.count("{") == text.count("}")
    assert "Lead --> Wait : exchange hand_over !offer" in text


def test_mermaid_nests_composite_modes() -> None:
    modes = [Mode("T", initial="L"), Mode("L", parent="T"), Mode("F", parent="T", terminal=True)]
    text = to_mermaid(Automaton("c", modes, [Edge("L", "F", X)]))
    assert "state T {" in text and "[*] --> L" in text
    assert all(MERMAID_LINE.match(ln) for ln in text.splitlines())


def test_dot_and_text_name_every_mode_and_edge() -> None:
    a = relay.build()
    dot, text = to_dot(a), to_text(a)
    assert dot.startswith('digraph "relay"') and dot.rstrip().endswith("}")
    for name in a.modes:
        assert f'"{name}"' in dot and name in text
    assert dot.count("->") == len(a.edges) + 1


@pytest.mark.parametrize("n", [2, 4])
def test_relay_product_never_has_two_leaders(n: int) -> None:
    a = relay.build()
    ring = list(range(n))
    team = [(a, relay.initial_mode(r, ring)[0]) for r in ring]
    product = compose(team, max_states=50_000)
    assert not product.truncated
    assert product.conflicts == []
    leaders = {leaves.count("Lead") for leaves, _ in product.states}
    assert leaders == {0, 1}
    assert len(product.states) > n  # the exchange is explored, not just the start


def test_product_finds_two_leaders_in_an_unsafe_handover() -> None:
    # The leader offers the role while it keeps leading: the product must see two leaders.
    leaky = Automaton(
        "leaky",
        [Mode("Lead", exclusive=True), Mode("Follow"), Mode("Idle")],
        [
            Edge("Lead", "Lead", S, emits=("offer",), send=lambda v: []),
            Edge("Follow", "Lead", X, receive="offer"),
            Edge("Lead", "Idle", A, priority=1),
            Edge("Idle", "Follow", A),
        ],
    )
    product = compose([(leaky, "Lead"), (leaky, "Follow")])
    assert (("Lead", "Lead"), ()) in product.conflicts


def test_to_text_lists_edges_by_priority() -> None:
    text = to_text(relay.build())
    follow = [ln for ln in text.splitlines() if ln.strip().startswith("Follow ->")]
    assert follow[0].split("p=")[1].split()[0] == "10"
