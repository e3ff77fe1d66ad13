"""Team-mode chaos: one generated scenario as a real team of processes, with process faults and a
cut link, judged on the world's summary.

Theory of operation
-------------------
*Seeds.* Run i of root seed S (a `TeamCase`) runs the scenario that bench mode's run i draws
(``child_seed(S, "chaos", i, "scenario")``, the same file), takes its faults from ``(...,
"team-faults")`` (`team_faults`) and runs with ``(..., "run")`` as the team's root seed (world,
robots, links). A replay runs the same scenario, faults and seeds again; real processes do
not keep bench mode's lockstep to the microsecond, so it reproduces a run's conditions, and
most often its trace.

*The run.* The scenario is written to a file with the run's time limit; `Team`
(`rolecast.team.launcher`) starts the world and one process per robot, Zenoh peers on
127.0.0.1 on free ports, every robot given the cut (``--cut A-B@T0:T1``) and the world the
limit (``--duration``); the children's output goes to the run's log. The harness joins as one
more Zenoh peer and follows the world's sim time on the observations of one robot that is never
killed (the world publishes them to a stopped robot too). When sim time reaches a fault's time
the harness acts: SIGSTOP of the paused robot and SIGCONT ``wall_s`` later (at once should the
world end the run meanwhile, so that the robot can still send its reports), noting when the
robot next steps (its first State stamped after its SIGCONT: it catches up first); SIGKILL
of the killed robot. The cut acts inside the robots, on sim time. Then the world ends the run (the
task completed, or the limit) and writes its summary.

*Teardown.* Whatever happens (an error, Ctrl-C, SIGTERM: the command turns it into an exit),
every robot still running is sent SIGCONT (a stopped process does not act on SIGTERM) and the
team is torn down (`Team.close`: SIGTERM to every process group, SIGKILL after a bound, every
child reaped); the outcome lists the children's pids and any that still ran (``procs_left``).

*Judgement* (bench mode's invariants, where a team summary has them): safety, the summary's
``two_leaders`` is 0 (the world's count of overlaps, in sim time, of two robots in an exclusive
role; a robot whose process died holds nothing from its death on), each overlap named and
called ``two_leaders_paused`` when the paused robot was stopped throughout it, from its
SIGSTOP to its first step awake (`invariants.classify`); and ``dropped`` (grasps broken) is
0. Liveness: the task completes by the limit, which is the last fault's healing (a kill: its
time; a pause: its start plus rtf × its wall time, the most sim time it can last) plus bench
mode's bound (`case.bound_s`), unless fewer robots than the task needs survived (exempt). A
failing run's scenario is run again without faults in bench mode (`case.baseline_verdict`):
one that fails there too is ``no-fault-fail``, a scenario the team cannot do, not a fault the
mechanism did not survive.

*Errors.* A team that could not run (a crashed world, no summary, an observer that could not
connect) or that did not end within its wall-time bound (``wall_bound_s``; its world is then
stopped) is an ``error`` outcome, not a verdict on the mechanism.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
import os
import shlex
import signal
import tempfile
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from agent.automaton.model import EdgeKind
from agent.engine import Transition
from rolecast.chaos import team_faults as tf
from rolecast.chaos.case import Case, baseline_verdict, bound_s, scenarios
from rolecast.chaos.generate import scenario_of, write
from rolecast.chaos.invariants import Pauses, Violation, overlap_violations
from rolecast.chaos.model import Generated, r2
from rolecast.sim.trace import Overlap, exclusive_overlaps
from rolecast.tasks.registry import binding_for
from rolecast.team.compose import resolved
from rolecast.team.launcher import ROBOT_LISTEN, Child, Team, TeamFailure, TeamOptions
from wire.body import Observation
from wire.bus import obs_key, state_key
from wire.messages import Event, State
from wire.team import RESULT, result_key
from wire.zenoh_bus import ZenohBus, ZenohOpenError, ZenohSettings

FAMILIES = ("manipulation", "patrol")  # run i of a mixed team batch: FAMILIES[i % 2]
RTF = 6.0
POLL_S = 0.02
OPEN_TIMEOUT_S = 15.0
STOP_WAIT_S = 30.0  # wall seconds for a world told to stop to end
Progress = Callable[[str], None]


def family_of(choice: str, index: int) -> str:
    """The family of run `index` of a team batch of `choice` ("all": the families in turn)."""
    return FAMILIES[index % len(FAMILIES)] if choice == "all" else choice


def wall_bound_s(limit_s: float, rtf: float) -> float:
    """How long a run may take in wall time: twice its limit at rtf, and the start."""
    return 2.0 * limit_s / rtf + 90.0


@dataclass(frozen=True)
class TeamCase:
    """Run `index` of root seed `root` in `family` as a team at `rtf`, less the faults in
    `drop`, with `robots` robots if given."""

    root: int
    index: int
    family: str
    drop: tuple[str, ...] = ()
    robots: int | None = None
    rtf: float = RTF

    def seed(self, part: str) -> int:
        """The child seed of one part: "scenario", "team-faults" or "run"."""
        return Case(self.root, self.index, self.family).seed(part)

    def replay(self) -> str:
        """The command that runs this case again."""
        argv = ["rolecast", "chaos", "--team", "--replay", f"{self.root}:{self.index}"]
        argv += ["--family", self.family]
        argv += ["--drop", ",".join(self.drop)] if self.drop else []
        argv += ["--robots", str(self.robots)] if self.robots is not None else []
        argv += ["--rtf", f"{self.rtf:g}"] if self.rtf != RTF else []
        return shlex.join(argv)

    def name(self) -> str:
        """A file name for the run's log."""
        return f"{self.root}-{self.index}-{self.family}-rtf{self.rtf:g}"


@dataclass(frozen=True)
class TeamDrawn:
    """A team case's scenario and faults, drawn but not run, and its sim-time limit."""

    gen: Generated
    plan: tf.TeamPlan
    limit_s: float


def draw(case: TeamCase) -> TeamDrawn:
    """The case's scenario and faults (drawn for the full team, then cut to the case's)."""
    if case.family not in FAMILIES:
        raise ValueError(f"--family: team mode runs {' or '.join(FAMILIES)}, not {case.family!r}")
    full, gen = scenarios(Case(case.root, case.index, case.family, robots=case.robots))
    plan = tf.for_team(tf.drop(tf.draw(full, case.seed("team-faults")), case.drop), gen.team)
    return TeamDrawn(gen, plan, r2(plan.last_fault_s(case.rtf) + bound_s(gen)))


@dataclass
class Applied:
    """What the harness did to the team, at what sim time."""

    pause: tuple[int, float, float] | None = None  # (robot, stopped_s, resumed_s: SIGCONT)
    woke_s: float | None = None  # the paused robot's first step after SIGCONT (None: none)
    kill: tuple[int, float] | None = None  # (robot, t_s)
    stopped_world: bool = False  # the run outlasted its wall-time bound

    def frozen(self, end_s: float) -> list[tuple[int, float, float]]:
        """The paused robot's window, from its stop to its first step awake (or `end_s`)."""
        if self.pause is None:
            return []
        robot, stopped_s, _ = self.pause
        return [(robot, stopped_s, end_s if self.woke_s is None else self.woke_s)]


@dataclass
class _Clock:
    """The world's sim time, as its observations for one robot tell it; the run's end; and
    when the paused robot, once resumed, first steps (its first State stamped later than
    the moment it was resumed: on waking it catches up before it steps)."""

    t_s: float = 0.0
    ended: bool = False
    paused: int | None = None
    after_s: float = math.inf
    woke_s: float | None = None

    def on_obs(self, key: str, msg: Any) -> None:
        if type(msg) is Observation:
            self.t_s = max(self.t_s, msg.t_s)

    def on_result(self, key: str, msg: Any) -> None:
        if type(msg) is Event and msg.name == RESULT:
            self.ended = True

    def on_state(self, key: str, msg: Any) -> None:
        if type(msg) is State and msg.sender == self.paused and msg.t_s > self.after_s:
            self.woke_s = msg.t_s if self.woke_s is None else self.woke_s


def _signal(child: Child | None, sig: int) -> None:
    if child is not None and child.proc.poll() is None:
        with contextlib.suppress(ProcessLookupError):
            os.kill(child.pid, sig)


@dataclass
class _Faults:
    """The plan's process faults, acted on as sim time reaches them."""

    team: Team
    plan: tf.TeamPlan
    applied: Applied = field(default_factory=Applied)
    resume_at: float | None = None  # monotonic wall time of the pending SIGCONT

    def act(self, clock: _Clock) -> None:
        pause, kill, now_s = self.plan.pause, self.plan.kill, clock.t_s
        if pause and self.applied.pause is None and now_s >= pause[1]:
            _signal(self.team.robots.get(pause[0]), signal.SIGSTOP)
            self.team.say(f"SIGSTOP robot {pause[0]} at t={now_s:.2f} s")
            self.applied.pause = (pause[0], now_s, now_s)
            self.resume_at = time.monotonic() + pause[2]
        if self.resume_at is not None and (time.monotonic() >= self.resume_at or clock.ended):
            self.resume(clock)
        if kill and self.applied.kill is None and now_s >= kill[1]:
            _signal(self.team.robots.get(kill[0]), signal.SIGKILL)
            self.team.say(f"SIGKILL robot {kill[0]} at t={now_s:.2f} s")
            self.applied.kill = (kill[0], now_s)

    def resume(self, clock: _Clock) -> None:
        if self.resume_at is None or self.applied.pause is None:
            return
        robot, stopped_s, _ = self.applied.pause
        clock.after_s = clock.t_s
        _signal(self.team.robots.get(robot), signal.SIGCONT)
        self.team.say(f"SIGCONT robot {robot} at t={clock.t_s:.2f} s")
        self.applied.pause = (robot, stopped_s, clock.t_s)
        self.resume_at = None


async def _watch(
    team: Team, drawn: TeamDrawn, rtf: float, progress: Progress, applied: Applied
) -> None:
    """Follow sim time, act out the faults (noting them in `applied`), wait (bounded) for the
    world to end the run."""
    plan, name = drawn.plan, str(drawn.gen.data["team"])
    killed = plan.kill[0] if plan.kill else None
    watched = min(r for r in team.ids if r != killed)
    settings = ZenohSettings(listen=(ROBOT_LISTEN,), connect=(team.endpoint,))
    bus = await asyncio.wait_for(ZenohBus.open(settings), OPEN_TIMEOUT_S)
    clock = _Clock(paused=plan.pause[0] if plan.pause else None)
    faults = _Faults(team, plan, applied)
    try:
        bus.subscribe(obs_key(name, watched), clock.on_obs)
        bus.subscribe(result_key(name), clock.on_result)
        if clock.paused is not None:
            bus.subscribe(state_key(name, clock.paused), clock.on_state)
        deadline = time.monotonic() + wall_bound_s(drawn.limit_s, rtf)
        shown = 0.0
        while not team.poll():
            faults.act(clock)
            now = time.monotonic()
            if now > deadline and faults.applied.stopped_world:
                raise TeamFailure(f"the world did not stop within {STOP_WAIT_S:.0f} s")
            if now > deadline:
                faults.applied.stopped_world = True
                _signal(team.world, signal.SIGTERM)
                deadline = now + STOP_WAIT_S
            if now - shown >= 0.5:
                shown = now
                progress(f"t={clock.t_s:.0f}/{drawn.limit_s:.0f} s")
            await asyncio.sleep(POLL_S)
    finally:
        faults.resume(clock)
        applied.woke_s = clock.woke_s
        await bus.close()


@dataclass(frozen=True)
class TeamOutcome:
    """A judged team run."""

    case: TeamCase
    drawn: TeamDrawn
    summary: dict[str, Any]  # {} when the team could not run
    applied: Applied
    violations: tuple[Violation, ...]
    liveness: str  # "ok" | "fail" | "exempt" ("" when the team could not run)
    wall_s: float
    pids: tuple[int, ...] = ()
    procs_left: tuple[str, ...] = ()
    error: str = ""
    log: str = ""
    baseline: str = ""  # a failing run's fault-free bench rerun: "ok" | "fail" | "unsafe"

    @property
    def failed(self) -> bool:
        """True if the run broke a safety invariant, failed liveness or could not run."""
        return bool(self.violations) or self.liveness == "fail" or bool(self.error)


def _say_to(log: Path | None) -> Callable[[str], None]:
    def say(line: str) -> None:
        if log is not None:
            with log.open("a", encoding="utf-8") as f:
                f.write(f"team: {line}\n")

    return say


def run_case(
    case: TeamCase, *, logs: Path | None = None, progress: Progress = lambda text: None
) -> TeamOutcome:
    """Run a team case and judge it; its log (and summary) in `logs` if given."""
    drawn = draw(case)
    gen, plan = drawn.gen, drawn.plan
    log = None if logs is None else logs / f"{case.name()}.log"
    if log is not None:
        log.parent.mkdir(parents=True, exist_ok=True)
        log.write_text(f"{case.replay()}\nfaults: {tf.describe(plan)}\n", encoding="utf-8")
    began = time.perf_counter()
    summary: dict[str, Any] = {}
    applied, error = Applied(), ""
    with tempfile.TemporaryDirectory(prefix="rolecast-chaos-") as tmp:
        # The world's own limit a moment later, so the run's limit ends it ("time limit").
        duration_s = max(drawn.limit_s + 1.0, float(gen.data["duration_s_max"]))
        path = write(
            replace(gen, data={**gen.data, "duration_s_max": duration_s}), Path(tmp) / "s.toml"
        )
        seed = case.seed("run")
        ids = sorted(r.id for r in resolved(path, seed).robots)
        cuts = (plan.cut,) if plan.cut else ()
        opts = TeamOptions(
            path, rtf=case.rtf, seed=seed, duration_s=drawn.limit_s, cuts=cuts, log=log
        )
        team = Team(opts, ids, drawn.limit_s, _say_to(log))
        try:
            team.start()
            asyncio.run(_watch(team, drawn, case.rtf, progress, applied))
            summary = team.result()
        except (TeamFailure, ZenohOpenError, TimeoutError) as exc:
            error = str(exc) or type(exc).__name__
        finally:
            for child in team.robots.values():  # a stopped process ignores SIGTERM
                _signal(child, signal.SIGCONT)
            team.close()
    wall_s = time.perf_counter() - began
    children = team.supervisor.children
    left = tuple(c.name for c in children if c.proc.poll() is None)
    if applied.stopped_world and not error:
        error = (
            f"the run did not end within {wall_bound_s(drawn.limit_s, case.rtf):.0f} s of wall time"
        )
    if left:
        error = "; ".join(filter(None, (error, f"still running after the teardown: {left}")))
    if log is not None and summary:
        log.with_suffix(".json").write_text(json.dumps(summary), encoding="utf-8")
    violations, liveness = judge(summary, drawn, applied) if summary else ((), "")
    outcome = TeamOutcome(
        case,
        drawn,
        summary,
        applied,
        tuple(violations),
        liveness,
        wall_s,
        tuple(c.pid for c in children),
        left,
        error,
        "" if log is None else str(log),
    )
    if summary and (violations or liveness == "fail"):
        return replace(outcome, baseline=baseline_verdict(gen, seed))
    return outcome


def overlaps(summary: Mapping[str, Any], modes: tuple[str, ...]) -> list[Overlap]:
    """The overlaps in exclusive modes that the summary's role changes show (each robot's
    initial mode: the one its first change left)."""
    initial: dict[int, str] = {}
    changes = []
    for t_s, robot, source, target in summary["role_changes"]:
        initial.setdefault(int(robot), str(source))
        kind = EdgeKind.REALLOCATION
        changes.append(Transition(float(t_s), int(robot), str(source), str(target), kind, ""))
    return exclusive_overlaps(initial, changes, modes, float(summary["sim_time_s"]))


def judge(
    summary: Mapping[str, Any], drawn: TeamDrawn, applied: Applied
) -> tuple[list[Violation], str]:
    """The run's safety violations and its liveness: "ok", "fail" or "exempt"."""
    gen = drawn.gen
    found: list[Violation] = []
    count = int(summary["two_leaders"])
    if count:
        tick_s = float(gen.data["dt_s"]) * int(gen.data["sense_every_steps"])
        paused = applied.frozen(float(summary["sim_time_s"]))
        modes = binding_for(scenario_of(gen)).exclusive
        named = overlap_violations(overlaps(summary, modes), {}, Pauses(tick_s, paused))
        found += named or [Violation("two_leaders", f"{count} overlap(s) in the summary")]
    drops = int(summary.get("dropped", 0))
    if drops:
        found.append(Violation("dropped", f"{drops} grasp(s) broken"))
    if summary["completed"]:
        return found, "ok"
    gone = [r for r, why in summary["team"]["robots_lost"].items() if why == "token"]
    return found, ("exempt" if gen.team - len(gone) < gen.needs else "fail")
