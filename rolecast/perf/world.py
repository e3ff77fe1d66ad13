"""`rolecast bench world`: the world's physics speed, with pymunk alone beside it as the floor."""

from __future__ import annotations

import math
import os
import random
import statistics
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from wire.body import Command, Observation

if TYPE_CHECKING:
    from scenarios import Scenario
    from world import WorldSim

BENCH_WORLD = Path(__file__).resolve().parents[2] / "scenarios" / "bench-world.toml"
WARMUP_S = 2.0
NEAR_M = 0.6


class Wanderer:
    """Bench driver: each robot cruises on a heading, turning away from whatever it nears.

    It sends a command only when a robot changes its mind, as a reactive controller would.
    """

    def __init__(self, robot_ids: list[int], speed_mps: float, seed: int) -> None:
        self._rng = random.Random(seed)
        self._speed = speed_mps
        self._heading = {rid: self._rng.uniform(-math.pi, math.pi) for rid in robot_ids}
        self._turn_at_s = {rid: self._rng.uniform(2.0, 8.0) for rid in robot_ids}
        self._seq = 0

    def _near(self, obs: Observation) -> tuple[float, float] | None:
        x, y = obs.pose[0], obs.pose[1]
        points = [(o.x, o.y) for o in obs.obstacles if o.distance_m < NEAR_M]
        points += [(r.pose[0], r.pose[1]) for r in obs.robots]
        points += [(o.x, o.y) for o in obs.objects]
        near = [(px, py) for px, py in points if math.hypot(px - x, py - y) < NEAR_M + 0.4]
        return min(near, key=lambda p: math.hypot(p[0] - x, p[1] - y)) if near else None

    def _decide(self, rid: int, obs: Observation) -> float | None:
        x, y, heading = obs.pose[0], obs.pose[1], self._heading[rid]
        near = self._near(obs)
        if near is not None:
            dx, dy = near[0] - x, near[1] - y
            if dx * math.cos(heading) + dy * math.sin(heading) > 0:  # heading into it
                return math.atan2(-dy, -dx) + self._rng.uniform(-0.8, 0.8)
            return None
        if obs.t_s >= self._turn_at_s[rid]:
            self._turn_at_s[rid] = obs.t_s + self._rng.uniform(2.0, 8.0)
            return heading + self._rng.uniform(-1.5, 1.5)
        return None

    def commands(self, observations: dict[int, Observation], t_s: float) -> dict[int, Command]:
        """New commands for the robots that change heading (all of them at t = 0)."""
        out: dict[int, Command] = {}
        for rid, obs in observations.items():
            heading = self._decide(rid, obs) if t_s > 0 else self._heading[rid]
            if heading is None:
                continue
            self._heading[rid] = heading
            self._seq += 1
            u = (self._speed * math.cos(heading), self._speed * math.sin(heading), 0.0)
            out[rid] = Command(sender=rid, seq=self._seq, t_s=t_s, u=u)
        return out


@dataclass
class _Window:
    """One timed stretch of sim time."""

    steps: int = 0
    observations: int = 0
    world_s: float = 0.0  # wall time inside the world's step calls
    loop_s: float = 0.0  # wall time including the driver


def _drive(sim: WorldSim, driver: Wanderer, sim_s: float) -> _Window:
    """Run the world with the driver for sim_s of sim time, timing the world's calls."""
    clock = time.perf_counter
    window, start_step, loop_start = _Window(), sim.step_count, clock()
    end_step = start_step + round(sim_s / sim.scenario.dt_s)
    obs = sim.observe()
    while sim.step_count < end_step:
        commands = driver.commands(obs, sim.t_s)
        start = clock()
        obs = sim.step_to_sense(commands)
        window.world_s += clock() - start
        window.observations += len(obs)
    window.loop_s = clock() - loop_start
    window.steps = sim.step_count - start_step
    return window


def measure(
    scenario: Scenario, path: Path, seed: int, sim_s: float, repeat: int
) -> dict[str, float | int | str]:
    """Drive the world for sim_s seconds in `repeat` windows; time each, and physics alone."""
    from world import WorldSim

    sim = WorldSim(scenario, seed)
    dt_s = sim.scenario.dt_s
    rtype = next(iter(sim.scenario.robot_types.values()))
    driver = Wanderer(sim.robot_ids, 0.8 * rtype.speed_mps_max, seed)
    _drive(sim, driver, WARMUP_S)
    windows = [_drive(sim, driver, sim_s / repeat) for _ in range(repeat)]
    rtfs = sorted(w.steps * dt_s / w.world_s for w in windows)
    best = max(windows, key=lambda w: w.steps / w.world_s)
    steps = sum(w.steps for w in windows)
    start = time.perf_counter()
    sim.advance_physics_only(best.steps)
    physics_s = time.perf_counter() - start
    return {
        "scenario": str(path),
        "seed": seed,
        "robots": len(sim.robot_ids),
        "objects": len(sim.object_ids),
        "obstacles": len(sim.scenario.obstacles),
        "dt_s": dt_s,
        "substeps": sim.scenario.substeps,
        "sense_every_steps": sim.scenario.sense_every_steps,
        "sim_s": steps * dt_s,
        "windows": repeat,
        "steps": steps,
        "observations": sum(w.observations for w in windows),
        "steps_per_s": best.steps / best.world_s,
        "rtf": rtfs[-1],
        "rtf_median": statistics.median(rtfs),
        "rtf_with_driver": steps * dt_s / sum(w.loop_s for w in windows),
        "physics_only_rtf": best.steps * dt_s / physics_s,
        "cores": os.cpu_count() or 1,
    }


def report(r: dict[str, float | int | str]) -> str:
    """The figures of `measure`, for a reader."""

    def x(key: str) -> str:
        return f"{float(r[key]):.0f}x"

    return "\n".join(
        [
            f"world bench: {r['scenario']} (seed {r['seed']}): {r['robots']} robots, "
            f"{r['objects']} objects, {r['obstacles']} obstacles",
            f"  {float(r['sim_s']):.0f} s of sim time in {r['windows']} windows: {r['steps']} "
            f"steps of {r['dt_s']} s, {r['substeps']} substep(s), sensing every "
            f"{r['sense_every_steps']} steps ({r['observations']} observations)",
            f"  world: {float(r['steps_per_s']):,.0f} steps/s, real-time factor {x('rtf')} "
            f"(best window; median window {x('rtf_median')})",
            f"  with the bench's driver: {x('rtf_with_driver')}; physics alone (same space, "
            f"no acting or sensing): {x('physics_only_rtf')}",
            f"  machine: {r['cores']} cores; this benchmark runs on one",
        ]
    )
