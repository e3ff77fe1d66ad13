"""One chaos run: a case names it (root seed, index, family, and what the shrinker took away);
running it draws the scenario and the faults from child seeds of the root, runs the team in
bench mode and judges it.

*Seeds.* Run i of root seed S draws its scenario from ``child_seed(S, "chaos", i,
"scenario")``, its faults from ``(..., "faults")`` and runs with ``(..., "run")`` as the run's
root seed (world, robots, links), so one (S, i) is one run, on every machine.

*Liveness bound.* A run's time limit is the last fault's healing time (a kill: its time) plus
``SLACK_S`` + ``FACTOR`` × the family's fault-free completion estimate (manipulation: path
length over the leader's speed, plus docking and obstacles; search: 20 s per object; patrol:
laps × loop length over the scout's speed). A run that has not completed by then fails
liveness, unless a kill left fewer robots than its task needs (exempt: infeasible after the
fault). A failing run is run again without any fault: a ``baseline`` that fails too marks a
scenario the team cannot do even fault-free, not a fault the mechanism did not survive.
"""

from __future__ import annotations

import shlex
import time
from dataclasses import dataclass, replace
from typing import Any

from netem.faults import PEER_KINDS
from rolecast.chaos import faults as fl
from rolecast.chaos.generate import generate, scenario_of
from rolecast.chaos.invariants import Violation, needed, safety, survivors
from rolecast.chaos.model import Generated
from rolecast.seeds import child_seed
from rolecast.sim.world_run import WorldRun, run
from rolecast.tasks.base import RunOptions

SLACK_S = 60.0
FACTOR = 3.0
LOSS_MAX = 0.3


@dataclass(frozen=True)
class Case:
    """Run `index` of root seed `root` in `family`, less the faults in `drop`, with `robots`
    robots if given (the shrinker's smaller team); `handover` ("confirm" | "pass") sets a
    manipulation scenario's hand-over (empty: the generated scenario's own, the default);
    `pause_max` the longest pause drawn, in sim seconds."""

    root: int
    index: int
    family: str
    drop: tuple[str, ...] = ()
    robots: int | None = None
    loss_max: float = LOSS_MAX
    handover: str = ""
    pause_max: float = fl.PAUSE_MAX_S

    def seed(self, part: str) -> int:
        """The child seed of one part of the run: "scenario", "faults" or "run"."""
        return child_seed(self.root, "chaos", self.index, part)

    def replay(self) -> str:
        """The command that runs this case again."""
        argv = ["rolecast", "chaos", "--replay", f"{self.root}:{self.index}"]
        argv += ["--family", self.family]
        argv += ["--drop", ",".join(self.drop)] if self.drop else []
        argv += ["--robots", str(self.robots)] if self.robots is not None else []
        argv += ["--loss-max", f"{self.loss_max:g}"] if self.loss_max != LOSS_MAX else []
        argv += ["--handover", self.handover] if self.handover else []
        argv += ["--pause-max", f"{self.pause_max:g}"] if self.pause_max != fl.PAUSE_MAX_S else []
        return shlex.join(argv)


@dataclass(frozen=True)
class Drawn:
    """A case's scenario and fault plan, drawn but not run."""

    gen: Generated
    plan: fl.FaultPlan
    limit_s: float


def scenarios(case: Case) -> tuple[Generated, Generated]:
    """The case's scenario as drawn (the full team), and with the case's team."""
    full = generate(case.family, case.seed("scenario"))
    gen = full if case.robots is None else generate(case.family, full.seed, case.robots)
    return _handed_over(full, case.handover), _handed_over(gen, case.handover)


def _handed_over(gen: Generated, handover: str) -> Generated:
    """The generated scenario with its manipulation hand-over set (other families: as is)."""
    if not handover or gen.family != "manipulation":
        return gen
    task = dict(gen.data["task"])
    task["params"] = {**task.get("params", {}), "handover": handover}
    return replace(gen, data={**gen.data, "task": task})


def draw(case: Case) -> Drawn:
    """The case's scenario and faults (the faults drawn for the full team, then cut to it)."""
    full, gen = scenarios(case)
    plan = fl.draw(full, case.seed("faults"), case.loss_max, case.pause_max)
    plan = fl.for_team(fl.drop(plan, case.drop), gen.team)
    return Drawn(gen, plan, round(plan.last_fault_s() + bound_s(gen), 2))


def bound_s(gen: Generated) -> float:
    """How long after the last fault healed the task must complete."""
    return SLACK_S + FACTOR * gen.estimate_s


def execute(drawn: Drawn, seed: int, limit_s: float | None = None) -> WorldRun:
    """Run the drawn scenario and faults in bench mode."""
    plan, team = drawn.plan, list(range(1, drawn.gen.team + 1))
    until_s = limit_s or drawn.limit_s
    # The network is the plan's; loss_p is its state kind's loss, which sizes the heartbeat
    # deadline and the leases (RunOptions.state_loss_p) as team mode would.
    opts = RunOptions(
        seed=seed, loss_p=fl.state_loss_p(plan), duration_s_max=until_s, loss_kinds=PEER_KINDS
    )
    sc = scenario_of(drawn.gen)  # the world's own time limit: the run's, not the file's
    return run(
        sc.model_copy(update={"duration_s_max": max(until_s, sc.duration_s_max)}),
        opts,
        record_velocity=False,
        kill={plan.kill[0]: plan.kill[1]} if plan.kill else None,
        pause={plan.pause[0]: (plan.pause[1], plan.pause[2])} if plan.pause else None,
        netem=fl.netem_config(plan, team),
    )


@dataclass(frozen=True)
class Outcome:
    """A judged run."""

    case: Case
    drawn: Drawn
    summary: dict[str, Any]
    violations: tuple[Violation, ...]
    liveness: str  # "ok" | "fail" | "exempt"
    wall_s: float
    baseline: str = ""  # a failing run's fault-free rerun: "ok" | "fail" | "unsafe"

    @property
    def failed(self) -> bool:
        """True if the run broke a safety invariant or failed liveness."""
        return bool(self.violations) or self.liveness == "fail"


def run_case(case: Case, *, limit_s: float | None = None, baseline: bool = True) -> Outcome:
    """Run a case and judge it (limit_s: stop earlier, for the shrinker's safety checks)."""
    drawn = draw(case)
    began = time.perf_counter()
    wr = execute(drawn, case.seed("run"), limit_s)
    wall_s = time.perf_counter() - began
    violations = tuple(safety(wr))
    if wr.summary["completed"]:
        liveness = "ok"
    elif survivors(wr) < needed(wr):
        liveness = "exempt"
    else:
        liveness = "fail" if limit_s is None else "ok"  # a shortened run proves no liveness
    outcome = Outcome(case, drawn, wr.summary, violations, liveness, wall_s)
    if baseline and outcome.failed:
        return _with_baseline(outcome)
    return outcome


def baseline_verdict(gen: Generated, seed: int) -> str:
    """The scenario's fault-free bench run with this seed: "ok", "fail" (did not complete
    within the bound) or "unsafe"."""
    clean = Drawn(gen, fl.FaultPlan(heal_s=0.0), round(bound_s(gen), 2))
    wr = execute(clean, seed)
    return "unsafe" if safety(wr) else ("ok" if wr.summary["completed"] else "fail")


def _with_baseline(outcome: Outcome) -> Outcome:
    return replace(outcome, baseline=baseline_verdict(outcome.drawn.gen, outcome.case.seed("run")))
