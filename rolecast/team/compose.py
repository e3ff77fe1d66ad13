"""Team mode's composition: one robot process or the world process, built from a scenario.

The same scenario file, seed and options give every process the same resolved scenario (random
placements are resolved with the world's child seed, as bench mode's WorldSim does), the same
engines (each robot keeps its own) and the same lossy-link streams, so a team-mode run is
bench mode's run on a real network.

With ``record`` a process also writes its part of the run's recording through the shell's
hook (``rolecast.recording.team``); without it nothing of rerun is imported.

*Link cuts* (``rolecast robot --cut A-B@T0:T1``, repeatable; ``rolecast team up`` gives each
robot the same): every message between robots A and B, both ways and of every kind, is dropped
when it reaches the receiver in the sim-time window [T0, T1), and delivered again from T1 on.
It is bench mode's partition (``netem.faults.LinkFaults.partitions`` on the links (A, B) and
(B, A), the rest of their faults those of every other link), applied by each receiver's own
lossy layer at its own sim time: the time of the receiver's latest step, as in bench mode. In
team mode a message sent on tick k can reach a receiver that has not stepped tick k yet, so at
the window's edges the message of one tick may fall on the other side. Every link keeps its
seeded stream: outside the window a cut link drops exactly what it drops without the cut.
"""

from __future__ import annotations

import asyncio
import json
import logging
import math
import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from agent.liveness import heartbeat_deadline_s
from agent.main import RobotLaunch, exec_robot
from agent.process import HEARTBEAT_PERIOD_S, RobotConfig, run_robot
from netem.faults import DEFAULT_LOSS_KINDS, PEER_KINDS, FaultsKey, LinkFaults, NetemConfig
from netem.net import Netem
from rolecast.recording.team import default_recording_id, recorder_for, robot_hook
from rolecast.seeds import child_seed
from rolecast.tasks.base import Binding, RunOptions
from rolecast.tasks.registry import binding_for
from rolecast.team.summary import Collector, summarize
from scenarios import load_scenario, resolve_scenario
from scenarios.schema import Scenario
from wire.access import check_team
from wire.zenoh_bus import ZenohSettings, robot_runtime
from world.process import TickHook, WorldConfig, run_world
from world.sim import WorldSim

if TYPE_CHECKING:
    from agent.engine import RoleEngine
    from rolecast.recording.recorder import Recorder
    from wire.body import Observation


class TeamError(ValueError):
    """A user error in a team-mode command (an unknown robot id, say): one line, exit 2."""


@dataclass(frozen=True)
class WorldRunOptions:
    """What the world command may change beyond RunOptions."""

    rtf: float = 1.0
    robots: tuple[int, ...] | None = None  # expected robots; default: every robot
    start_timeout_s: float = 60.0
    scene_period_s: float = 1.0
    record: Path | None = None  # this process's part of the run's recording
    recording_id: str | None = None  # default: the same for one team and seed everywhere
    rerun_url: str | None = None  # stream this process's part to a running rerun viewer


@dataclass(frozen=True)
class Cut:
    """The link between robots `a` and `b` cut both ways over [start_s, end_s) of sim time."""

    a: int
    b: int
    start_s: float
    end_s: float

    def arg(self) -> str:
        """The command-line form, ``A-B@T0:T1``."""
        return f"{self.a}-{self.b}@{_number(self.start_s)}:{_number(self.end_s)}"


CUT_FORM = re.compile(r"^(\d+)-(\d+)@([^:]+):([^:]+)$")


def _number(x: float) -> str:
    short = f"{x:g}"
    return short if float(short) == x else repr(x)


def parse_cut(text: str) -> Cut:
    """``A-B@T0:T1`` as a Cut (ValueError, one line naming the option, on anything else):
    two different robot ids and sim seconds 0 <= T0 < T1 (T1 may be ``inf``)."""
    form = CUT_FORM.match(text.strip())
    problem = f"--cut: expected A-B@T0:T1 (robot ids, sim seconds T0 < T1), not {text!r}"
    if form is None:
        raise ValueError(problem)
    a, b = int(form.group(1)), int(form.group(2))
    try:
        start_s, end_s = float(form.group(3)), float(form.group(4))
    except ValueError:
        raise ValueError(problem) from None
    if a == b:
        raise ValueError(f"--cut: {text!r} cuts robot {a} from itself; name two robots")
    if not (math.isfinite(start_s) and 0.0 <= start_s < end_s):
        raise ValueError(f"--cut: {text!r} needs 0 <= T0 < T1 (sim seconds)")
    return Cut(a, b, start_s, end_s)


def check_cuts(cuts: Iterable[Cut], team: Iterable[int], source: object) -> None:
    """TeamError naming a cut whose robots are not in the team."""
    ids = sorted(team)
    for cut in cuts:
        if cut.a not in ids or cut.b not in ids:
            raise TeamError(f"--cut: {cut.arg()}: robots must be in {source} (robots: {ids})")


def robot_netem(
    loss_p: float, cuts: Iterable[Cut] = (), kinds: tuple[str, ...] = DEFAULT_LOSS_KINDS
) -> NetemConfig:
    """A robot's lossy layer: independent loss on every link for the message kinds named, and
    the cut links' windows (every kind)."""
    base = NetemConfig.lossy_kinds(loss_p, kinds)
    windows: dict[tuple[int, int], list[tuple[float, float]]] = {}
    for cut in cuts:
        for link in ((cut.a, cut.b), (cut.b, cut.a)):
            windows.setdefault(link, []).append((cut.start_s, cut.end_s))
    per_link: dict[FaultsKey, LinkFaults] = {
        (src, dst, kind): replace(base.faults_for(src, dst, kind), partitions=tuple(w))
        for (src, dst), w in windows.items()
        for kind in PEER_KINDS
    }
    return NetemConfig(base.default, base.per_kind, per_link)


def resolved(path: Path, seed: int) -> Scenario:
    """The scenario as every process of a run with this seed builds it."""
    return resolve_scenario(load_scenario(path), child_seed(seed, "world"), str(path))


def _check_keys(settings: ZenohSettings, sc: Scenario, path: Path) -> None:
    """KeysError (one line) if the process holds keys made for another team."""
    if settings.credentials is not None:
        check_team(settings.credentials, sc.team, path)


def team_ids(path: Path, seed: int) -> list[int]:
    """The robot ids of the scenario, in order."""
    return sorted(r.id for r in resolved(path, seed).robots)


def robot(
    path: Path,
    robot_id: int,
    opts: RunOptions,
    settings: ZenohSettings,
    *,
    expect: tuple[int, ...] | None = None,
    deadline_s: float | None = None,
    probe: bool = False,
    start_timeout_s: float = 60.0,
    record: Path | None = None,
    recording_id: str | None = None,
    cuts: tuple[Cut, ...] = (),
    rtf: float | None = None,
    rerun_url: str | None = None,
) -> int:
    """Run one robot process to the end (recording its part in `record`, streaming it to the
    viewer at `rerun_url`); its exit code.

    Without a recording the process then becomes the lean robot process (``agent.main``,
    same pid): it never returns, and the robot runs without the scenario loader in memory.
    """
    sc = resolved(path, opts.seed)
    _check_keys(settings, sc, path)
    binding = binding_for(sc)
    specs = binding.specs(sc, opts)
    if robot_id not in specs:
        raise TeamError(f"--id: robot {robot_id} is not in {path} (robots: {sorted(specs)})")
    check_cuts(cuts, specs, path)
    spec = specs[robot_id]
    period_s = spec.state_period_s or HEARTBEAT_PERIOD_S
    cfg = RobotConfig(
        team=sc.team,
        robot=robot_id,
        expect=tuple(p for p in (expect or spec.team) if p != robot_id),
        deadline_s=deadline_s or heartbeat_deadline_s(period_s, opts.state_loss_p),
        start_timeout_wall_s=start_timeout_s,
        probe=probe,
        mirror=binding.mirrored,  # what the world's replica of this engine must see
        rtf=rtf,
        comm_range_m=comm_ranges(sc),
    )
    net = robot_netem(opts.loss_p, cuts, opts.loss_kinds)
    launch = RobotLaunch(cfg, settings, spec, net, child_seed(opts.seed, "net"), log_level())
    if record is None and rerun_url is None:
        exec_robot(launch)  # does not return
    engine, netem = spec.build(), Netem(net, launch.netem_seed)
    robot_runtime()
    rec_id = recording_id or default_recording_id(sc.team, opts.seed)
    with recorder_for(record, rec_id, sc, rerun_url) as recorder:
        hook = None if recorder is None else robot_hook(recorder, engine, netem)
        return asyncio.run(run_robot(settings, cfg, engine, netem, on_step=hook))


def world(
    path: Path, opts: RunOptions, wopts: WorldRunOptions, settings: ZenohSettings
) -> dict[str, Any]:
    """Run the world process to the end; the run's summary (as `rolecast run` prints it)."""
    sim = WorldSim(load_scenario(path), child_seed(opts.seed, "world"))
    sc = sim.scenario
    _check_keys(settings, sc, path)
    binding = binding_for(sc)
    # Never stepped: they mirror each robot's reported mode and binding.mirrored variables.
    replicas = binding.engines(sc, opts)
    binding.attach(sim, replicas)
    ids = tuple(sorted(replicas))
    expected = wopts.robots or ids
    unknown = sorted(set(expected) - set(ids))
    if unknown:
        raise TeamError(f"--robots: {unknown} are not in {path} (robots: {list(ids)})")
    cfg = WorldConfig(
        team=sc.team,
        robots=tuple(expected),
        rtf=wopts.rtf,
        limit_s=opts.duration_s_max or sc.duration_s_max,
        scene_period_s=wopts.scene_period_s,
        start_timeout_wall_s=wopts.start_timeout_s,
    )
    collector = Collector(replicas)
    rec_id = wopts.recording_id or default_recording_id(sc.team, opts.seed)
    with recorder_for(wopts.record, rec_id, sc, wopts.rerun_url) as recorder:
        on_tick = _tick_hook(binding, replicas, recorder)
        outcome = asyncio.run(
            run_world(
                settings, cfg, sim, on_tick=on_tick, on_report=collector.add, on_gone=collector.gone
            )
        )
    if not outcome.ticks:
        raise RuntimeError(outcome.end_reason or "the run did not start")
    return summarize(binding, sim, replicas, opts, cfg, outcome, collector)


def _tick_hook(
    binding: Binding, replicas: dict[int, RoleEngine], recorder: Recorder | None
) -> TickHook:
    """The world's tick hook: the recording's world frame (if asked), then the task's hook."""

    def on_tick(w: WorldSim, obs: Mapping[int, Observation]) -> None:
        if recorder is not None:  # before the task's bookkeeping, as bench mode records
            recorder.world_frame(w.snapshot())
        binding.on_tick(w, replicas, obs)

    return on_tick


def write_summary(summary: dict[str, Any], path: Path) -> None:
    """Write the summary as JSON, atomically (a reader never sees half a file)."""
    tmp = path.with_suffix(path.suffix + ".part")
    tmp.write_text(json.dumps(summary))
    tmp.replace(path)


def log_level() -> int:
    """The level the root logger runs at (what the command line set)."""
    return logging.getLogger().getEffectiveLevel()


def comm_ranges(sc: Scenario) -> tuple[tuple[int, float], ...]:
    """(robot, radio range) of every robot whose type's radio is limited (``comm_range_m``)."""
    ranges = ((r.id, sc.robot_type(r).comm_range_m) for r in sc.robots)
    return tuple((r, v) for r, v in ranges if v is not None)
