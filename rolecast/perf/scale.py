"""`rolecast bench scale`: the search task at growing team sizes, in bench mode, with its floor.

For each team size the benchmark makes a search scenario at the paper's density (§6.2: 20
robots and 30 objects in 30 x 30 m, so 45 m² per robot and 1.5 objects per robot; the arena's
side grows as the square root of the team; a 4 x 4 m goal in the middle), with every robot's
radio range set to ``range_m`` (None: unlimited, the paper's case), and runs it for ``sim_s``
of sim time at τ = 0. Each size runs in its own process, so that its peak RSS is its own.

Figures, timed over the run's loop (engines, links, world; not the setup, which is printed
beside it): ``rtf`` (sim seconds per wall second), µs per robot per tick, copies delivered per
tick, peak RSS. Then, in the same process, the floor: pymunk alone stepping the same space for
as many steps (``WorldSim.advance_physics_only``), as ``rolecast bench world`` measures it.
"""

from __future__ import annotations

import json
import math
import os
import resource
import subprocess
import sys
import time
from typing import Any

from scenarios.load import scenario_from_dict
from scenarios.schema import Scenario

AREA_M2_PER_ROBOT = 45.0
OBJECTS_PER_ROBOT = 1.5
GROUP_MAX = 1000  # robots or objects per [[random...]] group (the schema's bound)


def _groups(count: int) -> list[int]:
    full, rest = divmod(count, GROUP_MAX)
    return [GROUP_MAX] * full + ([rest] if rest else [])


def objects_of(robots: int) -> int:
    """How many objects a team of `robots` searches for, at the paper's density."""
    return round(OBJECTS_PER_ROBOT * robots)


def scenario(robots: int, range_m: float | None, sim_s: float) -> Scenario:
    """A search scenario of `robots` robots at the paper's density (see the module docstring)."""
    side_m = math.sqrt(AREA_M2_PER_ROBOT * robots)
    mid = side_m / 2
    rtype: dict[str, Any] = {"drive": "holonomic", "diameter_m": 0.30, "speed_mps_max": 0.5}
    rtype["sensing_radius_m"] = 3.0
    if range_m is not None:
        rtype["comm_range_m"] = range_m
    objects = {"shape": "disc", "radius_m": 0.4, "mass_kg": 10.0, "k_min": 2, "k_max": 5}
    objects |= {"v_min": 1, "v_max": 5, "region_m": [1.0, 1.0, side_m - 1.0, side_m - 1.0]}
    data = {
        "team": "search",
        "dt_s": 0.05,
        "substeps": 2,
        "sense_every_steps": 4,
        "duration_s_max": sim_s,
        "arena": {"width_m": side_m, "height_m": side_m},
        "goal": {"min_m": [mid - 2.0, mid - 2.0], "max_m": [mid + 2.0, mid + 2.0]},
        "robot_types": {"xr4000": rtype},
        "random": {
            "clearance_m": 0.5,
            "robots": [{"type": "xr4000", "count": c} for c in _groups(robots)],
            "objects": [{**objects, "count": c} for c in _groups(objects_of(robots))],
        },
        "task": {"kind": "search", "params": {"tau": 0.0, "v_max": 5.0}},
    }
    return scenario_from_dict(data, f"<scale {robots} robots>")


def measure_one(robots: int, range_m: float | None, sim_s: float, seed: int) -> dict[str, Any]:
    """Run one size in this process: the figures of the module docstring."""
    from rolecast.sim.world_run import RunOptions, setup, setup_frozen

    clock = time.perf_counter
    start = clock()
    world, binding, engines, bench = setup(scenario(robots, range_m, sim_s), RunOptions(seed))
    setup_s = clock() - start
    start = clock()
    obs = world.observe()
    with setup_frozen():  # as `world_run.run` steps a run
        while not world.done and world.t_s < sim_s:
            results = bench.step(obs, now_s=world.t_s)
            binding.on_tick(world, engines, obs)
            obs = world.step_to_sense({r.command.sender: r.command for r in results})
            bench.reach.place(world.robot_ids, world.robot_xy())
    loop_s = clock() - start
    steps, ticks, run_s, reason = world.step_count, bench.tick, world.t_s, world.end_reason
    start = clock()
    world.advance_physics_only(steps)
    physics_s = clock() - start
    return {
        "robots": robots,
        "objects": len(world.object_ids),
        "range_m": range_m,
        "seed": seed,
        "sim_s": round(run_s, 6),
        "end_reason": reason or "time limit",
        "ticks": ticks,
        "setup_s": round(setup_s, 3),
        "loop_s": round(loop_s, 3),
        "rtf": round(run_s / loop_s, 3),
        "us_per_robot_tick": round(loop_s / (ticks * robots) * 1e6, 2),
        "deliveries_per_tick": round(bench.deliveries / ticks, 1),
        "messages_sent": sum(e.counters["sent"] for e in bench.engines.values()),
        "rss_mb_peak": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1),
        "physics_rtf": round(run_s / physics_s, 3),
        "physics_us_per_robot_tick": round(physics_s / (ticks * robots) * 1e6, 2),
    }


def measure(sizes: list[int], range_m: float | None, sim_s: float, seed: int) -> dict[str, Any]:
    """Every size, each in a fresh process (its own peak RSS); one row per size."""
    rows = []
    for robots in sizes:
        argv = [sys.executable, "-m", "rolecast.perf.scale", str(robots), repr(range_m)]
        argv += [repr(sim_s), str(seed)]
        done = subprocess.run(argv, check=False, capture_output=True, text=True)
        if done.returncode != 0:  # a scenario the task refuses (too short a radio, say)
            last = (done.stderr.strip().splitlines() or ["no output"])[-1]
            raise ValueError(f"{robots} robots: {last.partition(': ')[2] or last}")
        rows.append(json.loads(done.stdout))
    return {"rows": rows, "cores": os.cpu_count() or 1, "load_avg_1m": os.getloadavg()[0]}


def report(r: dict[str, Any]) -> str:
    """The figures of `measure`, one line per size, for a reader."""
    lines = []
    for row in r["rows"]:
        reach = "unlimited" if row["range_m"] is None else f"{row['range_m']:g} m"
        lines += [
            f"scale bench: {row['robots']} robots, {row['objects']} objects, radio range "
            f"{reach}, {row['sim_s']:g} s sim (seed {row['seed']}, ended '{row['end_reason']}')",
            f"  rtf {row['rtf']:.2f}x; {row['us_per_robot_tick']:.0f} µs per robot per tick; "
            f"{row['deliveries_per_tick']:.0f} deliveries per tick; peak RSS "
            f"{row['rss_mb_peak']:.0f} MB; setup {row['setup_s']:.1f} s",
            f"  floor, pymunk alone on the same space: rtf {row['physics_rtf']:.2f}x, "
            f"{row['physics_us_per_robot_tick']:.0f} µs per robot per tick",
        ]
    lines.append(
        f"  machine: {r['cores']} cores, load average {r['load_avg_1m']:.1f}; "
        "each size runs on one core"
    )
    return "\n".join(lines)


def _main(argv: list[str]) -> None:
    robots, range_m, sim_s, seed = argv
    reach = None if range_m == "None" else float(range_m)
    print(json.dumps(measure_one(int(robots), reach, float(sim_s), int(seed))))


if __name__ == "__main__":
    _main(sys.argv[1:])
