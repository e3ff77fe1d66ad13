"""Team mode's fault schedule: faults on real robot processes and one cut link, drawn from one
seed; and the same schedule as the pieces a replay can leave out ("atoms").

*Pause* (``pause``: robot, start_s, wall_s): the robot's process is stopped (SIGSTOP) when the
world's sim time reaches ``start_s`` and resumed (SIGCONT) ``wall_s`` seconds of wall time later
(0.5–6 s). Sim time runs on meanwhile: at real-time factor R the pause spans at most R × wall_s
of sim time (less while the world still waits for the stopped robot's commands, at most
200 ms a tick until it is silent). Its peers lose it after the heartbeat deadline, the world
stops its body, and on waking it takes in the backlog and steps the newest observation
(`agent.process`, "Stalls").

*Kill* (``kill``: robot, t_s): the robot's process is killed (SIGKILL) at sim time ``t_s``; its
token goes at once. Only in the families whose task has failover (`faults.KILL_FAMILIES`), as
in bench mode.

*Cut* (``cut``): every message between two robots, both ways, is dropped in a sim-time window
[start_s, end_s) (0.5–10 s long), by the robots' own lossy layers (``rolecast robot --cut
A-B@T0:T1``, `rolecast.team.compose`): bench mode's partition of one link.

Fault times fall in a window of the run's start drawn as bench mode draws its healing time
(0.2–0.8 × the family's completion estimate, 5–120 s). Each fault is drawn with its own
probability, and a plan with none gets one (drawn too), so every run has at least one fault.
The pause and the kill never hit the same robot. Every plan draws the same numbers in the
same order, whatever comes out.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from random import Random

from rolecast.chaos.faults import KILL_FAMILIES
from rolecast.chaos.model import Generated, r2
from rolecast.team.compose import Cut

PAUSE_P, KILL_P, CUT_P = 0.5, 0.4, 0.5
PAUSE_WALL_S = (0.5, 6.0)
CUT_S = (0.5, 10.0)
ATOMS = ("pause", "kill", "cut")
ATOM_NAMES = ("all", *ATOMS)


@dataclass(frozen=True)
class TeamPlan:
    """Everything that goes wrong in one team run."""

    window_s: float  # the faults start within this much sim time of the run's start
    pause: tuple[int, float, float] | None = None  # (robot, start_s in sim, length in wall s)
    kill: tuple[int, float] | None = None  # (robot, t_s)
    cut: Cut | None = None

    def last_fault_s(self, rtf: float) -> float:
        """The latest sim time at which a fault can still act (a kill: its time; a pause: its
        start plus rtf × its wall time, the most sim time it can last)."""
        times = [0.0]
        times += [self.pause[1] + rtf * self.pause[2]] if self.pause else []
        times += [self.kill[1]] if self.kill else []
        times += [self.cut.end_s] if self.cut else []
        return r2(max(times))


def draw(gen: Generated, seed: int) -> TeamPlan:
    """The team-mode fault schedule of seed for a generated scenario (its team, time scale
    and family)."""
    rng = Random(seed)
    team = list(range(1, gen.team + 1))
    window_s = r2(min(120.0, max(5.0, rng.uniform(0.2, 0.8) * gen.estimate_s)))
    killable = gen.family in KILL_FAMILIES
    pause_u, kill_u, cut_u = rng.random(), rng.random(), rng.random()
    want = {"pause": pause_u < PAUSE_P, "kill": killable and kill_u < KILL_P, "cut": cut_u < CUT_P}
    forced = rng.choice([a for a in ATOMS if a != "kill" or killable])
    if not any(want.values()):
        want[forced] = True
    kill = (rng.choice(team), r2(rng.uniform(1.0, window_s)))
    victim = rng.choice([r for r in team if not want["kill"] or r != kill[0]])
    pause = (victim, r2(rng.uniform(1.0, window_s)), r2(rng.uniform(*PAUSE_WALL_S)))
    a, b = sorted(rng.sample(team, 2))
    start_s = r2(rng.uniform(0.0, max(0.0, window_s - 0.5)))
    cut = Cut(a, b, start_s, r2(start_s + rng.uniform(*CUT_S)))
    return TeamPlan(
        window_s,
        pause if want["pause"] else None,
        kill if want["kill"] else None,
        cut if want["cut"] else None,
    )


def atoms(plan: TeamPlan) -> list[str]:
    """The plan's faults, by name."""
    return [a for a, f in zip(ATOMS, (plan.pause, plan.kill, plan.cut), strict=True) if f]


def kinds(plan: TeamPlan) -> list[str]:
    """The kinds of fault in the plan (one fault of each kind at most: its atoms)."""
    return atoms(plan)


def check_atoms(names: list[str]) -> None:
    """ValueError naming a fault that no team plan has."""
    for name in names:
        if name not in ATOM_NAMES:
            raise ValueError(
                f"--drop: unknown team fault {name!r}; faults: {', '.join(ATOM_NAMES)}"
            )


def drop(plan: TeamPlan, names: tuple[str, ...]) -> TeamPlan:
    """The plan without the named faults ("all": none)."""
    gone = set(ATOMS) if "all" in names else set(names)
    return replace(
        plan,
        pause=None if "pause" in gone else plan.pause,
        kill=None if "kill" in gone else plan.kill,
        cut=None if "cut" in gone else plan.cut,
    )


def for_team(plan: TeamPlan, n: int) -> TeamPlan:
    """The plan for a team of robots 1..n: faults naming other robots dropped."""
    cut = plan.cut if plan.cut and max(plan.cut.a, plan.cut.b) <= n else None
    return replace(
        plan,
        pause=plan.pause if plan.pause and plan.pause[0] <= n else None,
        kill=plan.kill if plan.kill and plan.kill[0] <= n else None,
        cut=cut,
    )


def describe(plan: TeamPlan) -> str:
    """One line: every fault of the plan."""
    parts = []
    if plan.pause:
        robot, start_s, wall_s = plan.pause
        parts.append(f"pause=robot {robot}@{start_s:g}s for {wall_s:g}s wall")
    if plan.kill:
        parts.append(f"kill=robot {plan.kill[0]}@{plan.kill[1]:g}s")
    if plan.cut:
        c = plan.cut
        parts.append(f"cut={c.a}-{c.b}@[{c.start_s:g},{c.end_s:g})s")
    return " ".join(parts) or "no faults"
