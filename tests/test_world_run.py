"""The bench loop with a world: lockstep order, a custom task binding, determinism."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import pytest

from agent.automaton import Actuation, Automaton, Edge, EdgeKind, Mode, View, timer
from agent.engine import RoleEngine
from rolecast.sim.world_run import run, run_file
from rolecast.tasks import registry
from rolecast.tasks.base import RunOptions
from scenarios import load_scenario
from wire.body import Observation
from world.sim import WorldSim

DEMO = Path(__file__).resolve().parents[1] / "scenarios" / "world-demo.toml"
COMM = Path(__file__).resolve().parents[1] / "scenarios" / "manipulation" / "comm-failure.toml"


def _after_half_second(v: View) -> bool:
    t = v.vars["t"]
    assert isinstance(t, float)
    return t >= 0.5 - 1e-9


def _drive(v: View) -> Actuation:
    return Actuation((0.4, 0.0, 0.0))


class DriveBinding:
    """A task that drives every robot along +x once 0.5 s have passed."""

    name = "drive"
    exclusive: tuple[str, ...] = ()

    def engines(self, sc: Any, opts: RunOptions) -> dict[int, RoleEngine]:
        a = Automaton(
            "drive",
            [Mode("Idle"), Mode("Go", flow=_drive, terminal=True)],
            [Edge("Idle", "Go", EdgeKind.ALLOCATION, guard=_after_half_second)],
            [timer("t")],
        )
        team = [r.id for r in sc.robots]
        return {r: RoleEngine(a, r, team, state_period_s=None) for r in team}

    def attach(self, world: WorldSim, engines: Mapping[int, RoleEngine]) -> None:
        world.add_monitor(lambda view: "completed" if view.t_s >= 1.5 - 1e-9 else None)

    def on_tick(self, world: WorldSim, engines: Any, obs: Mapping[int, Observation]) -> None:
        return None

    def summary(self, world: WorldSim, engines: Any) -> dict[str, Any]:
        return {}


@pytest.fixture
def drive_task(monkeypatch: pytest.MonkeyPatch) -> Any:
    monkeypatch.setitem(registry.TASKS, "drive", DriveBinding())
    sc = load_scenario(DEMO)
    return sc.model_copy(update={"task": sc.task.model_copy(update={"kind": "drive"})})


def test_a_command_given_at_tick_t_acts_from_the_next_world_step(drive_task: Any) -> None:
    result = run(drive_task, RunOptions(seed=1))
    assert result.summary["completed"]
    robot = result.world.robot_ids[0]
    rows = result.velocities[robot]
    go = next(i for i, (_, _, mode) in enumerate(rows) if mode == "Go")
    t_go, v_go, _ = rows[go]
    assert t_go == pytest.approx(0.5)
    assert abs(v_go) < 1e-9  # the command chosen at t acts only after t
    assert rows[go + 1][1] > 0.05  # ...and it has acted by the next sensing tick


def test_unknown_task_kind_names_the_known_ones() -> None:
    with pytest.raises(ValueError, match=r"unknown task 'none'; known: .*manipulation"):
        run_file(DEMO, RunOptions())


def test_same_seed_same_trace_and_world() -> None:
    a = run_file(COMM, RunOptions(seed=3, loss_p=0.5))
    b = run_file(COMM, RunOptions(seed=3, loss_p=0.5))
    assert a.summary["trace_hash"] == b.summary["trace_hash"]
    assert a.world.snapshot() == b.world.snapshot()
    c = run_file(COMM, RunOptions(seed=4, loss_p=0.5))
    assert c.summary["trace_hash"] != a.summary["trace_hash"]
