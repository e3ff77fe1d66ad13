"""`rolecast bench search`: one paper-size search run in bench mode, timed."""

from __future__ import annotations

import os
import statistics
import time
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from scenarios import Scenario

BENCH_SEARCH = Path(__file__).resolve().parents[2] / "scenarios" / "search" / "paper.toml"


def measure(
    sc: Scenario, path: Path, seed: int, tau: float, repeat: int
) -> dict[str, float | int | str]:
    """Run one seeded search run `repeat` times (same work each time); time each."""
    from rolecast.sim.world_run import RunOptions, run

    walls, cpus = [], []
    summary: dict[str, object] = {}
    steps = 0
    for _ in range(repeat):
        cpu, wall = time.process_time(), time.perf_counter()
        result = run(sc, RunOptions(seed=seed, tau=tau), record_velocity=False)
        walls.append(time.perf_counter() - wall)
        cpus.append(time.process_time() - cpu)
        summary, steps = result.summary, result.world.step_count
    sim_s = float(summary["sim_time_s"])  # type: ignore[arg-type]
    best = min(walls)
    return {
        "scenario": str(path),
        "seed": seed,
        "tau": tau,
        "robots": len(result.world.robot_ids),
        "end_reason": str(summary["end_reason"]),
        "sim_s": sim_s,
        "world_steps": steps,
        "runs": repeat,
        "steps_per_s": steps / best,
        "rtf": sim_s / best,
        "rtf_median": sim_s / statistics.median(walls),
        "rtf_cpu": sim_s / min(cpus),
        "messages_sent": int(summary["messages_sent"]),  # type: ignore[call-overload]
        "cores": os.cpu_count() or 1,
    }


def report(r: dict[str, float | int | str]) -> str:
    """The figures of `measure`, for a reader."""
    return "\n".join(
        [
            f"search bench: {r['scenario']} (seed {r['seed']}, τ = {r['tau']}): "
            f"{r['robots']} robots, ended '{r['end_reason']}' at {float(r['sim_s']):.0f} s sim",
            f"  {r['world_steps']} world steps, {r['messages_sent']} messages; best of "
            f"{r['runs']} identical runs: {float(r['steps_per_s']):,.0f} steps/s, real-time "
            f"factor {float(r['rtf']):.0f}x (median {float(r['rtf_median']):.0f}x; "
            f"CPU time alone {float(r['rtf_cpu']):.0f}x)",
            f"  machine: {r['cores']} cores; this benchmark runs on one",
        ]
    )
