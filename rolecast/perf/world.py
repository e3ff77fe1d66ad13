"""`rolecast bench world`: the world's physics speed, with pymunk alone beside it as the floor.

Theory of operation
-------------------
A scene without a task (the default, ``scenarios/bench-world.toml``) is driven by `Wanderer`, a
random walk that turns away from what it nears, in timed windows (`measure`); the floor is
pymunk alone stepping the same space for as many steps afterwards.

A scene with a task (a manipulation scene, say) is run for real, as ``rolecast run`` runs it
in bench mode: its engines, links and monitors, so that arms latch and pull as they do in the
task (`measure_run`). Each ``step_to_sense`` call is timed, and so is every call of pymunk's
``space.step`` inside it (the space's own method wrapped for the run), so the world's step and
pymunk's step come from the same steps of the same run and their ratio can be read on any
machine. The wrapper's two clock reads per substep are counted in the world's time, not in
pymunk's. Runs are deterministic: `repeat` identical runs, the fastest world reported.
"""

from __future__ import annotations

import math
import os
import random
import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from wire.body import EVENT_GRASPED, Command, Observation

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


def has_task(scenario: Scenario) -> bool:
    """Whether the scene has a task to run (else the bench's driver drives it)."""
    return scenario.task is not None and scenario.task.kind != "none"


@dataclass
class _RunTimes:
    """The timed steps of one real run."""

    steps: int = 0
    observations: int = 0
    world_s: float = 0.0  # inside step_to_sense
    pymunk_s: float = 0.0  # inside pymunk's space.step, within those calls
    end_reason: str = ""
    sim_s: float = 0.0
    grasps: int = 0  # arms latched during the run


def _timed_space_step(step: Callable[[float], None], times: _RunTimes) -> Callable[[float], None]:
    clock = time.perf_counter

    def timed(dt_s: float) -> None:
        start = clock()
        step(dt_s)
        times.pymunk_s += clock() - start

    return timed


def _run_once(scenario: Scenario, seed: int, sim_s: float) -> tuple[WorldSim, _RunTimes]:
    """One real bench run of the scenario's task, its world's and pymunk's steps timed."""
    from rolecast.sim.world_run import RunOptions, setup

    world, binding, engines, bench = setup(scenario, RunOptions(seed))
    times = _RunTimes()
    space = world.space
    space.step = _timed_space_step(space.step, times)  # type: ignore[method-assign,assignment]
    clock = time.perf_counter
    obs = world.observe()
    while not world.done and world.t_s < sim_s:
        results = bench.step(obs, now_s=world.t_s)
        binding.on_tick(world, engines, obs)
        commands = {r.command.sender: r.command for r in results}
        start = clock()
        obs = world.step_to_sense(commands)
        times.world_s += clock() - start
        times.observations += len(obs)
        bench.reach.place(world.robot_ids, world.robot_xy())
    del space.step  # pymunk's own method again
    times.steps, times.sim_s = world.step_count, world.t_s
    times.end_reason = world.end_reason or "time limit"
    times.grasps = sum(e.name == EVENT_GRASPED for e in world.event_log)
    return world, times


def measure_run(
    scenario: Scenario, path: Path, seed: int, sim_s: float, repeat: int
) -> dict[str, float | int | str]:
    """Run the scenario's task `repeat` times for up to sim_s; the world's step and pymunk's
    step inside it, per step, from the fastest run; then pymunk alone on the same space."""
    runs = [_run_once(scenario, seed, sim_s) for _ in range(repeat)]
    world, best = min(runs, key=lambda run: run[1].world_s)
    ratios = sorted(t.world_s / t.pymunk_s for _, t in runs)
    start = time.perf_counter()
    world.advance_physics_only(best.steps)
    physics_s = time.perf_counter() - start
    us = 1e6 / best.steps
    return {
        "scenario": str(path),
        "seed": seed,
        "mode": f"run of its task ({world.scenario.task.kind if world.scenario.task else ''})",
        "end_reason": best.end_reason,
        "robots": len(world.robot_ids),
        "objects": len(world.object_ids),
        "obstacles": len(world.scenario.obstacles),
        "dt_s": world.scenario.dt_s,
        "substeps": world.scenario.substeps,
        "sense_every_steps": world.scenario.sense_every_steps,
        "sim_s": best.sim_s,
        "runs": repeat,
        "steps": best.steps,
        "observations": best.observations,
        "grasps": best.grasps,
        "world_us_per_step": best.world_s * us,
        "pymunk_us_per_step": best.pymunk_s * us,
        "own_us_per_step": (best.world_s - best.pymunk_s) * us,
        "world_per_pymunk": best.world_s / best.pymunk_s,
        "world_per_pymunk_median": statistics.median(ratios),
        "rtf": best.sim_s / best.world_s,
        "physics_only_us_per_step": physics_s * us,
        "cores": os.cpu_count() or 1,
    }


def report_run(r: dict[str, float | int | str]) -> str:
    """The figures of `measure_run`, for a reader."""
    return "\n".join(
        [
            f"world bench: {r['scenario']} (seed {r['seed']}): {r['robots']} robots, "
            f"{r['objects']} objects, {r['obstacles']} obstacles; a {r['mode']}",
            f"  {float(r['sim_s']):.1f} s of sim time (ended '{r['end_reason']}'): {r['steps']} "
            f"steps of {r['dt_s']} s, {r['substeps']} substep(s), sensing every "
            f"{r['sense_every_steps']} steps ({r['observations']} observations, "
            f"{r['grasps']} grasps); fastest of {r['runs']} identical runs",
            f"  world: {float(r['world_us_per_step']):.1f} µs per step (real-time factor "
            f"{float(r['rtf']):.0f}x); pymunk's space.step inside it: "
            f"{float(r['pymunk_us_per_step']):.1f} µs per step",
            f"  world / pymunk: {float(r['world_per_pymunk']):.2f} (median run "
            f"{float(r['world_per_pymunk_median']):.2f}); the world's own work beside pymunk: "
            f"{float(r['own_us_per_step']):.1f} µs per step",
            f"  physics alone afterwards (same space, no acting or sensing): "
            f"{float(r['physics_only_us_per_step']):.1f} µs per step",
            f"  machine: {r['cores']} cores; this benchmark runs on one",
        ]
    )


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
