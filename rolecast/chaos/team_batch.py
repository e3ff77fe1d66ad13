"""A batch of team-mode chaos runs: one CSV row per run, resumable, one team at a time.

The rows go through bench mode's machinery (`batch.run_batch`: rows already in the CSV, by
seed, index, family and rtf, are not run again; each row is appended and flushed as its run
ends), but the runs are not fanned out: a team is a world and a process per robot, and takes
the machine's cores by itself. Each row has the columns `report` reads (a team row has no
shrunk case) and the team's own: what the harness did (``applied``), the processes lost, late
ticks, the children's pids and whether any outlived the teardown, and the run's log.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rolecast.chaos import team_faults as tf
from rolecast.chaos.batch import run_batch, status
from rolecast.chaos.team import RTF, Progress, TeamCase, TeamOutcome, family_of, run_case
from rolecast.experiments.sweep import LocalPool

KEY_FIELDS = ("seed", "index", "family", "rtf")
ROW_FIELDS = (
    "status",  # ok | unsafe | liveness | no-fault-fail | exempt | error
    "safety",
    "safety_detail",
    "liveness",
    "baseline",
    "team",
    "needs",
    "completed",
    "end_reason",
    "sim_time_s",
    "limit_s",
    "last_fault_s",  # when the last fault the harness applied healed (sim s)
    "fault_kinds",
    "faults",  # as drawn
    "applied",  # as done, in sim time
    "two_leaders",
    "dropped",
    "leader_changes",
    "robots_lost",
    "peer_changes",
    "late_ticks",
    "ticks",
    "commands_late",
    "wall_s",
    "error",
    "procs_left",
    "pids",
    "log",
    "trace_hash",
    "replay",
)


@dataclass(frozen=True)
class TeamJob:
    """One run of a team batch."""

    case: TeamCase

    def key(self) -> tuple[str, ...]:
        """The row's key, as it reads back from the CSV."""
        c = self.case
        return str(c.root), str(c.index), c.family, f"{c.rtf:g}"


def jobs_for(root: int, family: str, indices: Iterable[int], rtf: float = RTF) -> list[TeamJob]:
    """The jobs of runs `indices` of root seed `root`."""
    return [TeamJob(TeamCase(root, i, family_of(family, i), rtf=rtf)) for i in indices]


def verdict(outcome: TeamOutcome) -> str:
    """The run's status: ``error`` if the team could not run or end, else bench mode's."""
    return "error" if outcome.error else status(outcome)


def applied(outcome: TeamOutcome) -> tuple[str, float]:
    """What the harness did (one line) and when the last of it healed (sim s)."""
    done, plan, end_s = outcome.applied, outcome.drawn.plan, 0.0
    parts = []
    if done.pause:
        robot, stopped_s, resumed_s = done.pause
        woke = "never stepped again" if done.woke_s is None else f"stepped at {done.woke_s:.2f}s"
        parts.append(f"pause=robot {robot}@[{stopped_s:.2f},{resumed_s:.2f})s ({woke})")
        end_s = max(end_s, resumed_s)
    if done.kill:
        parts.append(f"kill=robot {done.kill[0]}@{done.kill[1]:.2f}s")
        end_s = max(end_s, done.kill[1])
    reached_s = float(outcome.summary.get("sim_time_s", 0.0))
    if plan.cut and reached_s > plan.cut.start_s:
        c = plan.cut
        parts.append(f"cut={c.a}-{c.b}@[{c.start_s:g},{c.end_s:g})s")
        end_s = max(end_s, min(plan.cut.end_s, reached_s))
    return " ".join(parts) or "none", round(end_s, 2)


def row_of(outcome: TeamOutcome) -> dict[str, Any]:
    """The CSV row of a judged team run."""
    case, summary, plan = outcome.case, outcome.summary, outcome.drawn.plan
    team = summary.get("team", {})
    did, last_s = applied(outcome)
    row: dict[str, Any] = {
        "seed": case.root,
        "index": case.index,
        "family": case.family,
        "rtf": f"{case.rtf:g}",
        "status": verdict(outcome),
        "safety": ";".join(dict.fromkeys(v.kind for v in outcome.violations)),
        "safety_detail": outcome.violations[0].detail if outcome.violations else "",
        "liveness": outcome.liveness,
        "baseline": outcome.baseline,
        "team": outcome.drawn.gen.team,
        "needs": outcome.drawn.gen.needs,
        "limit_s": outcome.drawn.limit_s,
        "last_fault_s": last_s,
        "fault_kinds": ";".join(tf.kinds(plan)),
        "faults": tf.describe(plan),
        "applied": did,
        "robots_lost": _pairs(team.get("robots_lost", {})),
        "peer_changes": len(team.get("peer_changes", [])),
        "late_ticks": team.get("late_ticks", ""),
        "ticks": team.get("ticks", ""),
        "commands_late": _pairs(team.get("commands_late", {})),
        "wall_s": round(outcome.wall_s, 3),
        "error": outcome.error,
        "procs_left": len(outcome.procs_left),
        "pids": " ".join(map(str, outcome.pids)),
        "log": outcome.log,
        "replay": case.replay(),
    }
    names = ("completed", "end_reason", "sim_time_s", "two_leaders", "dropped", "leader_changes")
    for name in (*names, "trace_hash"):
        row[name] = summary.get(name, "")
    return row


def _pairs(mapping: dict[str, Any]) -> str:
    return " ".join(f"{k}:{v}" for k, v in mapping.items())


def run_team_job(
    job: TeamJob, logs: Path | None = None, progress: Progress = lambda text: None
) -> dict[str, Any]:
    """Run one team job; its CSV row."""
    return row_of(run_case(job.case, logs=logs, progress=progress))


def run_team_batch(
    jobs: Sequence[TeamJob],
    out_csv: Path,
    on_row: Callable[[dict[str, Any]], None] = lambda row: None,
    *,
    logs: Path | None = None,
    progress: Callable[[TeamJob, str], None] = lambda job, text: None,
) -> list[dict[str, Any]]:
    """Run the jobs not yet in out_csv, one team at a time, appending each row as it ends;
    the new rows. Each run's log (and summary) goes to `logs`."""

    def run(job: TeamJob) -> dict[str, Any]:
        progress(job, "starting")
        return run_team_job(job, logs, lambda text: progress(job, text))

    return run_batch(
        jobs,
        out_csv,
        LocalPool(1),
        on_row,
        run=run,
        key_fields=KEY_FIELDS,
        row_fields=ROW_FIELDS,
    )
