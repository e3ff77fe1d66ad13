"""`rolecast bench team`: a whole team as separate processes at 10 Hz, measured.

The 20-robot search scenario (``scenarios/search/paper.toml``) runs as 21 processes (world and
robots, Zenoh peers on 127.0.0.1) for ``seconds`` of wall time, at the real-time factor that
makes the world tick (sense, and so wake every robot) at 10 Hz of wall time. Each process
measures itself over the run (CPU seconds from ``time.process_time``, which counts Zenoh's
threads too, and RSS and PSS from /proc) and reports it with its final counters; robots stamp
their state broadcasts with the wall clock and histogram the latency of every one they receive
(``wire.latency``), so the figures are the team's own, not a side channel's. The targets are
the project's.

With ``secure`` the same team then runs again secured (``wire.access``: TLS with mutual
authentication on every link, Zenoh's access control in every process; keys made for the run),
measured the same way, so the cost of security is read beside the open team of the same run.

Then, unless ``floor_s`` is None, the benchmark measures the machine without the team
(``rolecast.perf.floor``): the world's pacing loop alone, and bare Zenoh peers beating at the
team's measured heartbeat rate with its heartbeat's size, and the pacing loop again beside
them. A figure the team misses while the floor misses it too is the machine's, not the
team's; ``against_floor`` gives the team's figures as ratios to the floor's, with the targets
for this 2-core machine (``FLOOR_TARGETS``).

Where a tick's time goes (``phases``, from ``agent.timeline`` and the world): the world's wait
from a tick's publication to each command and to the last, each robot's time from an
observation's arrival to its step and to its command, peer latency by the part of the tick a
message was sent in (burst or quiet), and how many peer messages were decoded in front of an
observation or during a step.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

from agent.process import PROBE_KEY
from rolecast.perf.floor import Schedule, pacing_floor, zenoh_floor
from rolecast.team.compose import resolved
from rolecast.team.launcher import TeamFailure, TeamOptions, run_team
from wire.codec import encode
from wire.messages import State

REPO = Path(__file__).resolve().parents[2]
SEARCH = REPO / "scenarios" / "search" / "paper.toml"
FALLBACK = REPO / "scenarios" / "manipulation" / "leadership-request.toml"
TICK_WALL_S = 0.1
Say = Callable[[str], None]
TARGETS = {
    "overrun_rate_max": 0.01,
    "latency_p50_ms_max": 1.0,
    "latency_p99_ms_max": 20.0,
    "team_cores_max": 1.0,
    "robot_rss_mb_max": 60.0,
}


def measure(
    scenario: Path | None,
    seconds: float,
    say: Say,
    *,
    floor_s: float | None = 20.0,
    secure: bool = False,
) -> dict[str, Any]:
    """Run the team for `seconds` of wall time, ticking at 10 Hz; the figures (with `secure`,
    those of the same team secured too; then, unless `floor_s` is None, this machine's floor,
    measured for `floor_s` of wall time each)."""
    path = scenario or (SEARCH if SEARCH.exists() else FALLBACK)
    if scenario is None and path is FALLBACK:
        say(f"bench team: {SEARCH} does not exist; falling back to {FALLBACK}")
    sc = resolved(path, 1)
    ids = sorted(r.id for r in sc.robots)
    rtf = sc.dt_s * sc.sense_every_steps / TICK_WALL_S  # the world ticks at 10 Hz of wall time
    say(f"bench team: {len(ids) + 1} processes, rtf {rtf:g}, {seconds:g} s of wall time")
    opts = TeamOptions(path, rtf=rtf, seed=1, duration_s=seconds * rtf, probe=True)
    summary = run_team(opts, ids, seconds * rtf, say)
    result = {**figures(summary, path, len(ids)), "rtf": rtf}
    if secure:
        say(f"bench team: the same team secured (mTLS, access control), {seconds:g} s")
        secured = run_team(replace(opts, secure=True), ids, seconds * rtf, say)
        result["secured"] = figures(secured, path, len(ids))
    if floor_s is not None:
        result["floor"] = floor(result, sc.dt_s / rtf, sc.sense_every_steps, floor_s, say)
        result["against_floor"] = against_floor(result, result["floor"])
    return result


# Against the floor measured in the same run (issue 18's targets for this 2-core machine).
FLOOR_TARGETS = {
    "latency_p99_ratio_max": 3.0,
    "latency_p99_ms_max": 10.0,
    "latency_p50_ratio_max": 1.3,
    "overrun_points_max": 0.5,  # percentage points above the pacing loop alone
    "team_cores_max": 0.7,
    "robot_rss_mb_max": 45.0,
}


def against_floor(team: dict[str, Any], floor: dict[str, Any]) -> dict[str, Any] | None:
    """The team's figures as ratios to (and differences from) the floor's, and which of
    ``FLOOR_TARGETS`` they meet; None without a bare-peer floor."""
    bare = floor.get("zenoh")
    if not bare or "error" in bare or not bare["latency_p50_ms"] or not team["latency_p50_ms"]:
        return None
    p50 = team["latency_p50_ms"] / bare["latency_p50_ms"]
    p99 = team["latency_p99_ms"] / bare["latency_p99_ms"]
    points = round((team["overrun_rate"] - floor["pacing"]["overrun_rate"]) * 100, 6)
    t = FLOOR_TARGETS
    return {
        "latency_p50_ratio": round(p50, 2),
        "latency_p99_ratio": round(p99, 2),
        "overrun_points": round(points, 2),
        "cores_ratio": round(team["team_cores"] / bare["cores"], 2) if bare["cores"] else None,
        "meets": {
            "latency_p99": p99 <= t["latency_p99_ratio_max"]
            and team["latency_p99_ms"] <= t["latency_p99_ms_max"],
            "latency_p50": p50 <= t["latency_p50_ratio_max"],
            "overrun": points <= t["overrun_points_max"],
            "team_cpu": team["team_cores"] <= t["team_cores_max"],
            "robot_rss": team["robot_rss_mb_max"] <= t["robot_rss_mb_max"],
        },
    }


def floor(
    team: dict[str, Any], step_wall_s: float, sense_every: int, seconds: float, say: Say
) -> dict[str, Any]:
    """The machine without the team, on the team's schedule (``rolecast.perf.floor``)."""
    schedule = Schedule(step_wall_s, sense_every)
    say(f"bench team: the floor: the pacing loop alone for {seconds:g} s")
    pacing = pacing_floor(seconds, schedule)
    robots, samples = team["processes"] - 1, team["latency_samples"]
    if robots < 2 or not samples:
        return {"pacing": pacing, "zenoh": None}
    # Each of the robots' heartbeats reaches the robots - 1 others.
    period_s = robots * (robots - 1) * team["wall_s"] / samples
    beat = State(1, 1, 0.0, "Explore", 0, (1.0, 2.0, 0.5), (0.1, 0.2, 0.0), {PROBE_KEY: 1e9})
    say(
        f"bench team: the floor: {robots} bare Zenoh peers, a beat every {period_s:.3f} s, "
        f"and the pacing loop beside them, for {seconds:g} s"
    )
    try:
        zenoh = zenoh_floor(
            robots, seconds, period_s, len(encode(beat)), lambda _line: None, beside=schedule
        )
    except TeamFailure as exc:  # the team's figures stand without it
        say(f"bench team: the floor: {exc}")
        return {"pacing": pacing, "zenoh": {"error": str(exc)}}
    return {"pacing": pacing, "zenoh": zenoh}


def figures(summary: dict[str, Any], path: Path, robots: int) -> dict[str, Any]:
    """The benchmark's figures from a team run's summary."""
    team = summary["team"]
    procs = team["processes"]
    robot_rows = [row for name, row in procs.items() if name != "world"]
    wall_s = float(procs["world"]["wall_s"] or team["wall_s"])
    shares = [float(r["cpu_s"] or 0.0) / wall_s for r in robot_rows]
    rss_mb = [float(r["rss_kb"] or 0) / 1024 for r in robot_rows]
    pss_mb = [float(r.get("pss_kb") or 0) / 1024 for r in robot_rows]
    world_cpu = float(procs["world"]["cpu_s"] or 0.0) / wall_s
    result: dict[str, Any] = {
        "scenario": str(path),
        "processes": robots + 1,
        "rate_hz": 10.0,
        "wall_s": round(wall_s, 2),
        "ticks": team["ticks"],
        "overrun_rate": team["overrun_rate"],
        "late_steps": team["late_steps"],
        "steps": team["steps"],
        "lag_max_ms": round(float(team["lag_max_s"]) * 1e3, 1),
        "robot_cpu_share_mean": round(sum(shares) / len(shares), 4),
        "robot_cpu_share_max": round(max(shares), 4),
        "world_cpu_share": round(world_cpu, 4),
        "team_cores": round(sum(shares) + world_cpu, 3),
        "robot_rss_mb_mean": round(sum(rss_mb) / len(rss_mb), 1),
        "robot_rss_mb_max": round(max(rss_mb), 1),
        "robot_pss_mb_mean": round(sum(pss_mb) / len(pss_mb), 1),
        "world_rss_mb": round(float(procs["world"]["rss_kb"] or 0) / 1024, 1),
        "latency_samples": team["latency"]["samples"],
        "latency_p50_ms": team["latency"]["p50_ms"],
        "latency_p99_ms": team["latency"]["p99_ms"],
        "commands_late": sum(team["commands_late"].values()),
        "phases": team["phases"],
        "cores": os.cpu_count() or 1,
        "load_avg_1m": round(os.getloadavg()[0], 2),
        "targets": TARGETS,
    }
    result["meets_targets"] = _meets(result)
    return result


def _meets(r: dict[str, Any]) -> dict[str, bool]:
    p50, p99 = r["latency_p50_ms"], r["latency_p99_ms"]
    return {
        "overrun": r["overrun_rate"] < TARGETS["overrun_rate_max"],
        "latency_p50": p50 is not None and p50 < TARGETS["latency_p50_ms_max"],
        "latency_p99": p99 is not None and p99 < TARGETS["latency_p99_ms_max"],
        "team_cpu": r["team_cores"] < TARGETS["team_cores_max"],
        "robot_rss": r["robot_rss_mb_max"] < TARGETS["robot_rss_mb_max"],
    }


def report(r: dict[str, Any]) -> str:
    """The figures as a few lines of text."""
    ok = r["meets_targets"]

    def mark(key: str) -> str:
        return "ok" if ok[key] else "MISSED"

    return "\n".join(
        [
            f"team bench: {r['scenario']}: {r['processes']} processes at {r['rate_hz']:.0f} Hz "
            f"for {r['wall_s']:.0f} s of wall time ({r['ticks']} ticks)",
            f"  world tick overrun rate {r['overrun_rate']:.2%} (target < 1%: "
            f"{mark('overrun')}); late physics steps {r['late_steps']} of {r['steps']}, "
            f"worst lag {r['lag_max_ms']} ms",
            f"  robot CPU share mean {r['robot_cpu_share_mean']:.1%}, max "
            f"{r['robot_cpu_share_max']:.1%}; world {r['world_cpu_share']:.1%}; whole team "
            f"{r['team_cores']:.2f} cores (target < 1: {mark('team_cpu')})",
            f"  RSS per robot mean {r['robot_rss_mb_mean']} MB, max {r['robot_rss_mb_max']} MB "
            f"(target < 60: {mark('robot_rss')}); PSS (shared pages split among their users) "
            f"mean {r['robot_pss_mb_mean']} MB; world RSS {r['world_rss_mb']} MB",
            f"  robot-to-robot latency p50 {r['latency_p50_ms']} ms ({mark('latency_p50')}), "
            f"p99 {r['latency_p99_ms']} ms ({mark('latency_p99')}) over "
            f"{r['latency_samples']} state messages (upper bucket edges, <= 15% high)",
            *_phase_lines(r.get("phases") or {}),
            f"  machine: {r['cores']} cores, load average {r['load_avg_1m']} at the end",
            *_secured_lines(r.get("secured")),
            *_floor_lines(r.get("floor")),
            *_against_lines(r.get("against_floor")),
        ]
    )


PHASE_TEXT = {
    "tick_to_cmd": "world: tick published -> a robot's command in",
    "tick_to_all": "world: tick published -> its last command in (the burst)",
    "obs_to_step": "robot: observation in -> its step starts",
    "obs_to_cmd": "robot: observation in -> its command published",
    "peer_burst": "peer latency, sent in the tick's first 30 %",
    "peer_quiet": "peer latency, sent in the rest of the tick",
}


def _phase_lines(phases: dict[str, Any]) -> list[str]:
    if not phases:
        return []
    lines = ["  where a tick's time goes (ms, p50 / p99, samples; robots' worst own p99):"]
    for name, text in PHASE_TEXT.items():
        row = phases.get(name)
        if row is None:
            continue
        worst = row.get("robot_p99_ms_max")
        tail = "" if worst is None else f"; worst robot p99 {worst}"
        lines.append(f"    {text}: {row['p50_ms']} / {row['p99_ms']} ({row['samples']}{tail})")
    peer = phases.get("peer_traffic")
    if peer:
        lines.append(
            f"    peer messages taken in {peer['peer_in']}: decoded while an observation "
            f"waited behind them {peer['peer_ahead_of_obs']}, during a step {peer['peer_in_step']}"
        )
    return lines


def _secured_lines(r: dict[str, Any] | None) -> list[str]:
    if r is None:
        return []
    return [
        f"  secured (mTLS, access control), {r['wall_s']:.0f} s: tick overrun rate "
        f"{r['overrun_rate']:.2%}; robot CPU share mean {r['robot_cpu_share_mean']:.1%}, "
        f"world {r['world_cpu_share']:.1%}, whole team {r['team_cores']:.2f} cores; RSS per "
        f"robot mean {r['robot_rss_mb_mean']} MB; latency p50 {r['latency_p50_ms']} ms, p99 "
        f"{r['latency_p99_ms']} ms over {r['latency_samples']} state messages"
    ]


def _against_lines(r: dict[str, Any] | None) -> list[str]:
    if r is None:
        return []
    met = [name for name, ok in r["meets"].items() if ok]
    missed = [name for name, ok in r["meets"].items() if not ok]
    return [
        f"  team against the floor: latency p50 {r['latency_p50_ratio']}x the bare peers', "
        f"p99 {r['latency_p99_ratio']}x; overrun {r['overrun_points']:+.2f} points above the "
        f"pacing loop alone; cores {r['cores_ratio']}x the bare peers'",
        f"  targets against the floor met: {', '.join(met) or 'none'}; missed: "
        f"{', '.join(missed) or 'none'}",
    ]


def _floor_lines(floor: dict[str, Any] | None) -> list[str]:
    if floor is None:
        return []
    pace, bare = floor["pacing"], floor["zenoh"]
    lines = [
        f"  floor, the pacing loop alone on this machine: tick overrun rate "
        f"{pace['overrun_rate']:.2%}, late physics steps {pace['late_steps']} of "
        f"{pace['steps']}, worst lag {pace['lag_max_ms']} ms"
    ]
    if bare is not None and "error" in bare:
        lines.append(f"  floor, bare Zenoh peers: not measured ({bare['error']})")
    elif bare is not None:
        beside = bare["pacing"]
        lines += [
            f"  floor, {bare['peers']} bare Zenoh peers at the team's heartbeat rate: latency "
            f"p50 {bare['latency_p50_ms']} ms, p99 {bare['latency_p99_ms']} ms over "
            f"{bare['latency_samples']} messages; {bare['cores']:.2f} cores, RSS "
            f"{bare['rss_mb_mean']} MB per peer",
            f"  floor, the pacing loop beside them: tick overrun rate "
            f"{beside['overrun_rate']:.2%}, late physics steps {beside['late_steps']} of "
            f"{beside['steps']}, worst lag {beside['lag_max_ms']} ms",
        ]
    return lines
