"""What this machine does without the team: the floor under `rolecast bench team`'s figures.

Measured on the team's own schedule, so that a figure the team misses can be read as the
team's cost or the machine's:

* **pacing**: the world's pacing loop (``world.pacing.Pacer``: an asyncio sleep before each
  physics step, a tick every ``sense_every`` steps) with nothing else to do, the share of its
  ticks that start more than the world's tolerance late, counted as the world counts them:
  first alone, then beside the bare Zenoh team below (the middleware's load without ours).
  On a virtual machine whose host runs the virtual CPUs when it can, neither is zero.
* **zenoh**: as many bare Zenoh peers as the team has robots (``wire.zenoh_floor``: the
  team's Zenoh configuration, no codec, no event loop, no engine), at the robots' CPU
  priority, each publishing a payload of the team's heartbeat size at the team's measured
  heartbeat rate; their one-way latencies histogrammed as the team's are
  (``wire.latency``), their CPU and memory as the team's processes report theirs.
"""

from __future__ import annotations

import asyncio
import json
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rolecast.team.launcher import ROBOT_LISTEN, ROBOT_NICE, Say, Supervisor, TeamFailure, endpoint
from wire.latency import Histogram
from wire.zenoh_bus import free_port
from world.pacing import Pacer

START_S = 4.0  # from spawning the bare peers to their first beat (imports, open, the mesh)
EXIT_GRACE_S = 30.0  # beyond that and the beating, for every peer to write and end


@dataclass(frozen=True)
class Schedule:
    """The team's: a physics step every `step_wall_s`, a tick every `sense_every` steps."""

    step_wall_s: float
    sense_every: int


def pacing_floor(seconds: float, schedule: Schedule) -> dict[str, Any]:
    """The world's pacing loop alone for `seconds` of wall time: late ticks and steps."""
    return asyncio.run(_pace(seconds, schedule))


async def _pace(seconds: float, schedule: Schedule) -> dict[str, Any]:
    loop = asyncio.get_running_loop()
    pacer = Pacer(loop.time(), schedule.step_wall_s, 1.0)
    ticks = late_ticks = 0
    for step in range(1, round(seconds / schedule.step_wall_s) + 1):
        await asyncio.sleep(pacer.wait_s(step, loop.time()))
        pacer.started(step, loop.time())
        if step % schedule.sense_every == 0:  # the world publishes a tick after this step
            ticks += 1
            late_ticks += loop.time() - pacer.deadline(step) > pacer.tolerance_s
    stats = pacer.stats
    return {
        "ticks": ticks,
        "overrun_rate": round(late_ticks / ticks, 6) if ticks else 0.0,
        "late_steps": stats.late,
        "steps": stats.steps,
        "lag_max_ms": round(stats.lag_max_s * 1e3, 1),
    }


def zenoh_floor(
    peers: int,
    seconds: float,
    period_s: float,
    size: int,
    say: Say,
    *,
    beside: Schedule | None = None,
) -> dict[str, Any]:
    """`peers` bare Zenoh peers beating every `period_s` for `seconds`: latency, CPU, RSS;
    with `beside`, also the pacing loop on that schedule while they beat (``"pacing"``)."""
    if peers < 2:
        raise ValueError("the Zenoh floor needs at least two peers")
    supervisor = Supervisor(say)
    hub = endpoint(free_port())
    start = time.time() + START_S
    pacing = None
    with tempfile.TemporaryDirectory(prefix="rolecast-floor-") as tmp:
        outs = [Path(tmp) / f"peer-{i}.json" for i in range(peers)]
        try:
            for i, out in enumerate(outs):
                net = ["--listen", hub] if i == 0 else ["--listen", ROBOT_LISTEN, "--connect", hub]
                argv = [sys.executable, "-m", "wire.zenoh_floor", "--index", str(i)]
                argv += ["--peers", str(peers), *net, "--period", str(period_s)]
                argv += ["--start", repr(start), "--seconds", str(seconds)]
                argv += ["--size", str(size), "--out", str(out)]
                supervisor.spawn(f"floor peer {i}", argv, nice=ROBOT_NICE)
            if beside is not None:
                time.sleep(max(0.0, start - time.time()))
                pacing = pacing_floor(seconds, beside)
            _wait(supervisor, start - time.time() + seconds + EXIT_GRACE_S)
        finally:
            supervisor.teardown()
        figures = _figures([json.loads(out.read_text()) for out in outs], seconds)
    return figures if pacing is None else {**figures, "pacing": pacing}


def _wait(supervisor: Supervisor, timeout_s: float) -> None:
    if not supervisor.wait_ended(supervisor.children, timeout_s):
        raise TeamFailure(f"the Zenoh floor's peers did not end within {timeout_s:.0f} s")
    failed = {c.name: c.proc.returncode for c in supervisor.children if c.proc.returncode}
    if failed:
        raise TeamFailure(f"the Zenoh floor's peers failed (exit codes {failed})")


def _figures(rows: list[dict[str, Any]], seconds: float) -> dict[str, Any]:
    hist = Histogram()
    for row in rows:
        for latency_s in row["latency_s"]:
            hist.add(latency_s)
    p50, p99 = hist.percentile_s(0.5), hist.percentile_s(0.99)
    return {
        "peers": len(rows),
        "latency_samples": hist.total,
        "latency_p50_ms": None if p50 is None else round(p50 * 1e3, 4),
        "latency_p99_ms": None if p99 is None else round(p99 * 1e3, 4),
        "cores": round(sum(float(r["cpu_s"]) for r in rows) / seconds, 3),
        "rss_mb_mean": round(sum(float(r["rss_kb"]) for r in rows) / len(rows) / 1024, 1),
    }
