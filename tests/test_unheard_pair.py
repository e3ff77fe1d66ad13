"""Implicit exchange with no message at all (`agent.tasks.manipulation.flows.unheard`): a pair
of unicycles in tandem that hears nothing of each other exchanges the lead by the arm alone.

The follower pushes on as it last did; a box that stands against its push past the longest a
leader drives a standing box (wedged, or backing up) is a resignation; the leader of a pair
resigns rather than back up itself. Beyond two robots physics cannot pick the heir: shown by
the four-robot case, where several followers feel the same stall at once.
"""

from __future__ import annotations

import copy
import math
from pathlib import Path
from random import Random
from typing import Any

import pytest

from agent.automaton.model import View
from agent.tasks.manipulation import flows as f
from netem.faults import PEER_KINDS, LinkFaults, NetemConfig
from rolecast.chaos.gen_manipulation import generate
from rolecast.sim.world_run import RunOptions, WorldRun, run, run_file
from scenarios.load import load_scenario, scenario_from_dict

REPO = Path(__file__).resolve().parents[1]
COMM = REPO / "scenarios" / "manipulation" / "comm-failure.toml"
RESIGN = REPO / "scenarios" / "manipulation" / "leadership-resign.toml"


def _silent(seed: int) -> RunOptions:
    return RunOptions(seed=seed, loss_p=1.0, loss_kinds=PEER_KINDS, comm="implicit")


def _assert_exchanged(result: WorldRun) -> None:
    s = result.summary
    assert s["completed"], s["end_reason"]
    assert s["two_leaders"] == 0 and s["dropped"] == 0, s
    assert s["leader_changes"] >= 2, s["role_changes"]  # a resignation, and the lead back
    assert s["exchange_messages"] == 0


@pytest.mark.parametrize("seed", range(1, 11))
def test_every_message_lost_the_pair_still_exchanges_the_lead(seed: int) -> None:
    _assert_exchanged(run_file(COMM, _silent(seed)))


@pytest.mark.slow
@pytest.mark.timeout(600)  # about 90 s on one core: this catches a hang, not a slow machine
def test_every_message_lost_seeds_1_to_200() -> None:
    for seed in range(1, 201):
        _assert_exchanged(run_file(COMM, _silent(seed)))


def test_every_message_lost_after_the_first_five_seconds() -> None:
    """Heard at first (the follower has its leader's state, stale from then on), then nothing
    on any link: the stale 'Lead' must not hold the follower back for good."""
    cut = NetemConfig(default=LinkFaults(partitions=((5.0, math.inf),)))
    result = run(load_scenario(COMM), RunOptions(seed=1, comm="implicit"), netem=cut)
    _assert_exchanged(result)


def _pair(seed: int) -> dict[str, Any] | None:
    data = copy.deepcopy(generate(seed, robots=2).data)
    if any(t.get("drive") != "unicycle" for t in data["robot_types"].values()):
        return None
    data["task"]["params"]["comm"] = "implicit"
    return data


def test_generated_unicycle_pairs_with_every_message_lost_never_lead_twice() -> None:
    """Generated layouts (obstacles, box sizes, turning radii): safe on every one, and most
    complete — the rest stand still, safe (a leader that cannot turn its box on the spot)."""
    pairs = [d for d in (_pair(s) for s in range(60)) if d is not None][:20]
    assert len(pairs) == 20
    done = 0
    for i, data in enumerate(pairs):
        opts = RunOptions(seed=i, loss_p=1.0, loss_kinds=PEER_KINDS, duration_s_max=300.0)
        s = run(scenario_from_dict(data, f"pair {i}"), opts, record_velocity=False).summary
        assert s["two_leaders"] == 0 and s["dropped"] == 0, (i, s["role_changes"])
        done += bool(s["completed"])
    assert done >= 17, done


def test_beyond_a_pair_nobody_takes_the_lead_unheard() -> None:
    """Four unicycles, every message lost: every follower's arm would feel a resignation alike
    and could not say which of them is to lead, so an unheard team of more than two never
    takes the lead by the arm (safe; it does not finish: the README says so)."""
    opts = RunOptions(
        seed=1, loss_p=1.0, loss_kinds=PEER_KINDS, comm="implicit", duration_s_max=120.0
    )
    s = run(load_scenario(RESIGN), opts, record_velocity=False).summary
    assert s["two_leaders"] == 0 and s["dropped"] == 0
    assert s["leader_changes"] == 0 and not s["completed"]
    heard = run(load_scenario(RESIGN), RunOptions(seed=1, comm="implicit")).summary
    assert heard["completed"] and heard["leader_changes"] >= 2  # with broadcasts it does


def _view(offsets: dict[int, tuple[float, float]], holonomic: bool = False) -> View:
    team = sorted(offsets)
    params = {
        **f.DEFAULTS,
        "comm": "implicit",
        "team": team,
        "offsets": offsets,
        "holonomic": dict.fromkeys(team, holonomic),
        "heading0_rad": 0.0,
    }
    return View(team[0], params, Random(0))


@pytest.mark.parametrize(
    ("offsets", "holonomic", "pair"),
    [
        ({1: (0.6, 0.0), 2: (-0.6, 0.0)}, False, True),  # tandem: the paper's Labmates
        ({1: (0.0, 0.5), 2: (0.0, -0.5)}, False, False),  # beside each other
        ({1: (0.6, 0.0), 2: (-0.6, 0.0)}, True, False),  # holonomic: drives the box any way
        ({1: (0.6, 0.0), 2: (-0.6, 0.0), 3: (-0.6, 0.4)}, False, False),  # three
    ],
)
def test_only_a_tandem_pair_of_unicycles_exchanges_unheard(
    offsets: dict[int, tuple[float, float]], holonomic: bool, pair: bool
) -> None:
    view = _view(offsets, holonomic)
    assert (f.partner(view) is not None) == pair
    assert f.unheard(view) == pair  # nothing heard yet
