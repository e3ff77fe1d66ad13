"""Behaviour pinned across refactors: the trace hash of every shipped scenario and the relay.

``tests/data/trace_hashes.json`` holds, for every scenario in ``scenarios/`` that has a task
(and for the relay example), the trace hash of seeds 1–5 at loss 0 and 0.3, in both
communication modes where the task has them, as recorded before the code was reorganised. A
change of layout, names or tables must leave every one of them identical; a change of
behaviour shows here first and must be deliberate (re-record the file and say why). The
world-only scenarios (`world-demo.toml`, `bench-world.toml`) have no role trace to hash.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from rolecast.sim.relay_run import RelayConfig
from rolecast.sim.relay_run import run as run_relay
from rolecast.sim.world_run import RunOptions, run_file

ROOT = Path(__file__).resolve().parents[1]
HASHES: dict[str, list[list[object]]] = json.loads(
    (ROOT / "tests" / "data" / "trace_hashes.json").read_text()
)
SCENARIOS = sorted(k for k in HASHES if k.endswith(".toml"))


def _rows(key: str) -> list[tuple[int, float, str | None, str]]:
    return [(int(s), float(p), c, str(h)) for s, p, c, h in HASHES[key]]  # type: ignore[misc]


def test_every_scenario_with_a_task_is_pinned() -> None:
    assert all({r[0] for r in _rows(k)} == set(range(1, 6)) for k in HASHES)
    from scenarios.load import load_scenario

    with_task = [
        str(p.relative_to(ROOT))
        for p in sorted((ROOT / "scenarios").rglob("*.toml"))
        if (sc := load_scenario(p)).task is not None and sc.task.kind != "none"
    ]
    assert with_task == SCENARIOS


@pytest.mark.slow
@pytest.mark.parametrize("key", SCENARIOS)
@pytest.mark.parametrize("seed", range(1, 6))
def test_scenario_traces_unchanged(key: str, seed: int) -> None:
    wrong = []
    for _seed, loss, comm, expected in (r for r in _rows(key) if r[0] == seed):
        got = run_file(ROOT / key, RunOptions(seed=seed, loss_p=loss, comm=comm))
        if got.summary["trace_hash"] != expected:
            wrong.append(f"seed {seed} loss {loss} comm {comm}")
    assert not wrong, f"{key}: trace changed for " + ", ".join(wrong)


def test_relay_traces_unchanged() -> None:
    wrong = []
    for seed, loss, _comm, expected in _rows("relay"):
        _, summary = run_relay(RelayConfig(seed=seed, loss_p=loss))
        if summary["trace_hash"] != expected:
            wrong.append(f"seed {seed} loss {loss}")
    assert not wrong, "relay: trace changed for " + ", ".join(wrong)
