"""Shrinking a failing case to a smaller one that still fails, as property-based testing does.

First the faults, one at a time in `rolecast.chaos.faults.atoms`' order (process faults, then
partitions, bursts, losses, delay, duplication, reordering): a fault whose removal keeps the
failure stays removed. Then the team, one robot at a time, while the scenario stays feasible
(no fewer robots than its task needs, every remaining process fault's robot still in it).

"Still fails" means a violation of one of the original's safety kinds; for a liveness failure,
a liveness failure again (and, for a smaller team, one whose fault-free baseline completes, so
the smaller scenario is one the team can do). A safety check stops each run shortly after the
original's violation began (runs are deterministic: a violation within the shortened run is
one in the full run too). The search is greedy and bounded by ``runs_max`` runs.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from rolecast.chaos import faults as fl
from rolecast.chaos.case import Case, Outcome, run_case

HORIZON_S = 15.0  # a safety check runs this long past the original violation's start


@dataclass(frozen=True)
class Shrunk:
    """The smallest failing case found, its outcome, and the runs it took."""

    case: Case
    outcome: Outcome
    runs: int


def _still_fails(original: Outcome, candidate: Outcome) -> bool:
    if original.violations:
        kinds = {v.kind for v in original.violations}
        return any(v.kind in kinds for v in candidate.violations)
    return candidate.liveness == "fail"


def _horizon_s(original: Outcome) -> float | None:
    times = [v.t_s for v in original.violations]
    if not times or any(t is None for t in times):
        return None
    return min(t for t in times if t is not None) + HORIZON_S


def shrink(original: Outcome, runs_max: int = 40) -> Shrunk:
    """The smallest case found that fails as `original` does (itself, if none is smaller)."""
    horizon = _horizon_s(original)
    liveness = not original.violations
    best, runs = original, 0
    for atom in fl.atoms(original.drawn.plan):
        if runs >= runs_max:
            break
        trial = replace(best.case, drop=(*best.case.drop, atom))
        candidate = run_case(trial, limit_s=horizon, baseline=False)
        runs += 1
        if _still_fails(original, candidate):
            best = candidate
    while runs < runs_max:
        n = best.drawn.gen.team - 1
        if n < best.drawn.gen.team_min or any(r > n for r in fl.robots_named(best.drawn.plan)):
            break
        candidate = run_case(replace(best.case, robots=n), limit_s=horizon, baseline=liveness)
        runs += 1 + (liveness and candidate.failed)
        if not _still_fails(original, candidate) or (liveness and candidate.baseline != "ok"):
            break
        best = candidate
    return Shrunk(best.case, best, runs)
