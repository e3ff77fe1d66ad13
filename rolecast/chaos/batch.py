"""A batch of chaos runs: one CSV row per run, resumable, fanned out over the sweeps' executor.

Rows already in the CSV (same seed, index, family, loss cap, hand-over and pause cap; the
default cap is written as an empty field, as in CSVs from before it) are not run again, and
each row is appended and flushed as its run ends, as `rolecast.experiments.sweep` does, so an
interrupted batch loses only the runs in flight. A failing run is shrunk in the worker that ran
it.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol, TypeVar

from rolecast.chaos import faults as fl
from rolecast.chaos.case import LOSS_MAX, Case, Outcome, run_case
from rolecast.chaos.generate import FAMILIES
from rolecast.chaos.invariants import Violation
from rolecast.chaos.shrink import Shrunk, shrink
from rolecast.experiments.sweep import Executor, append_rows, read_rows, upgrade_header

FAMILY_ORDER = tuple(FAMILIES)  # run i of a mixed batch is FAMILY_ORDER[i % 3]
KEY_FIELDS = ("seed", "index", "family", "loss_max", "handover", "pause_max")
ROW_FIELDS = (
    "status",  # ok | unsafe | liveness | no-fault-fail | exempt
    "safety",  # the violated invariants, ";"-separated
    "safety_detail",
    "liveness",  # ok | fail | exempt
    "baseline",  # a failing run's fault-free rerun: ok | fail | unsafe
    "team",
    "completed",
    "end_reason",
    "sim_time_s",
    "limit_s",
    "last_fault_s",
    "fault_kinds",
    "faults",
    "two_leaders",
    "dropped",
    "messages_lost",
    "wall_s",
    "trace_hash",
    "replay",
    "culprit",  # the shrunk case's fault kinds ("none": it fails without faults)
    "shrunk_team",
    "shrunk_faults",
    "shrunk_replay",
    "shrink_runs",
    "shrink_wall_s",
)
SHRINK_RUNS_SAFETY, SHRINK_RUNS_LIVENESS = 40, 12


@dataclass(frozen=True)
class Job:
    """One run of a batch, and whether to shrink it if it fails."""

    case: Case
    shrink: bool = True

    def key(self) -> tuple[str, ...]:
        """The row's key, as it reads back from the CSV."""
        case = self.case
        loss_max, pause_max = f"{case.loss_max:g}", pause_field(case)
        return str(case.root), str(case.index), case.family, loss_max, case.handover, pause_max


def pause_field(case: Case) -> str:
    """The case's pause cap as its CSV field: empty for the default."""
    return "" if case.pause_max == fl.PAUSE_MAX_S else f"{case.pause_max:g}"


def family_of(choice: str, index: int) -> str:
    """The family of run `index` of a batch of `choice` ("all": the families in turn)."""
    return FAMILY_ORDER[index % len(FAMILY_ORDER)] if choice == "all" else choice


def jobs_for(
    root: int,
    family: str,
    indices: Iterable[int],
    loss_max: float = LOSS_MAX,
    shrink: bool = True,
    handover: str = "",
    pause_max: float = fl.PAUSE_MAX_S,
) -> list[Job]:
    """The jobs of runs `indices` of root seed `root`."""
    return [
        Job(Case(root, i, family_of(family, i), (), None, loss_max, handover, pause_max), shrink)
        for i in indices
    ]


class Judged(Protocol):
    """A judged run, bench or team mode: its violations, liveness and fault-free baseline."""

    @property
    def violations(self) -> Sequence[Violation]: ...

    @property
    def liveness(self) -> str: ...

    @property
    def baseline(self) -> str: ...


class Keyed(Protocol):
    """A job of a batch: its row's key, as it reads back from the CSV."""

    def key(self) -> tuple[str, ...]: ...


K = TypeVar("K", bound=Keyed)


def status(outcome: Judged) -> str:
    """The run's verdict: unsafe, liveness (failed, fault-free it completes), no-fault-fail
    (it fails fault-free too), exempt (a kill left too few robots) or ok."""
    if outcome.violations:
        return "unsafe"
    if outcome.liveness == "fail":
        return "liveness" if outcome.baseline == "ok" else "no-fault-fail"
    return "exempt" if outcome.liveness == "exempt" else "ok"


def run_job(job: Job) -> dict[str, Any]:
    """Run (and, failing, shrink) one job in this process; its CSV row."""
    outcome = run_case(job.case)
    verdict = status(outcome)
    shrunk, shrink_s = None, 0.0
    if job.shrink and verdict in ("unsafe", "liveness"):
        began = time.perf_counter()
        runs_max = SHRINK_RUNS_SAFETY if verdict == "unsafe" else SHRINK_RUNS_LIVENESS
        shrunk = shrink(outcome, runs_max)
        shrink_s = time.perf_counter() - began
    return row_of(outcome, verdict, shrunk, shrink_s)


def row_of(
    outcome: Outcome, verdict: str, shrunk: Shrunk | None, shrink_s: float
) -> dict[str, Any]:
    """The CSV row of a judged run."""
    case, summary, plan = outcome.case, outcome.summary, outcome.drawn.plan
    row: dict[str, Any] = {
        "seed": case.root,
        "index": case.index,
        "family": case.family,
        "loss_max": f"{case.loss_max:g}",
        "handover": case.handover,
        "pause_max": pause_field(case),
        "status": verdict,
        "safety": ";".join(dict.fromkeys(v.kind for v in outcome.violations)),
        "safety_detail": outcome.violations[0].detail if outcome.violations else "",
        "liveness": outcome.liveness,
        "baseline": outcome.baseline,
        "team": outcome.drawn.gen.team,
        "limit_s": outcome.drawn.limit_s,
        "last_fault_s": plan.last_fault_s(),
        "fault_kinds": ";".join(fl.kinds(plan)),
        "faults": fl.describe(plan),
        "wall_s": round(outcome.wall_s, 3),
        "replay": case.replay(),
    }
    for name in ("completed", "end_reason", "sim_time_s", "two_leaders", "dropped"):
        row[name] = summary.get(name, "")
    row["messages_lost"], row["trace_hash"] = summary["messages_lost"], summary["trace_hash"]
    if shrunk is not None:
        small = shrunk.outcome.drawn
        row["culprit"] = "+".join(fl.kinds(small.plan)) or "none"
        row["shrunk_team"] = small.gen.team
        row["shrunk_faults"] = fl.describe(small.plan)
        row["shrunk_replay"] = shrunk.case.replay()
        row["shrink_runs"] = shrunk.runs
        row["shrink_wall_s"] = round(shrink_s, 3)
    return row


def todo(jobs: Sequence[K], out_csv: Path, key_fields: Sequence[str] = KEY_FIELDS) -> list[K]:
    """The jobs not yet in out_csv."""
    done = {tuple(row.get(k, "") for k in key_fields) for row in read_rows(out_csv)}
    return [job for job in jobs if job.key() not in done]


def run_batch(
    jobs: Sequence[K],
    out_csv: Path,
    executor: Executor,
    on_row: Callable[[dict[str, Any]], None] = lambda row: None,
    *,
    run: Callable[[K], dict[str, Any]] = run_job,  # type: ignore[assignment]
    key_fields: Sequence[str] = KEY_FIELDS,
    row_fields: Sequence[str] = ROW_FIELDS,
) -> list[dict[str, Any]]:
    """Run the jobs not yet in out_csv, appending each row as it ends; the new rows. `run`
    makes a job's row (default: a bench-mode job's), keyed and laid out as the fields say."""
    out_csv.parent.mkdir(parents=True, exist_ok=True)
    pending = todo(jobs, out_csv, key_fields)
    fields = upgrade_header(out_csv, [*key_fields, *row_fields])
    return append_rows(out_csv, fields, executor.map_unordered(run, pending), on_row)
