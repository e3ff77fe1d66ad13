"""What `rolecast chaos` prints: the batch's tables, every failure with its reproducing (and
shrunk) command, the speed; or one replayed case (bench or team mode). Rich is imported here
only."""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from typing import Any

from rich.console import Console
from rich.table import Table

from rolecast.chaos import report
from rolecast.chaos.case import Outcome
from rolecast.chaos.generate import toml_text
from rolecast.chaos.team import TeamOutcome

Row = Mapping[str, Any]
COLUMNS = ("unsafe", "liveness fail", "fails fault-free", "exempt")  # report.VERDICTS' order


def _rate(runs: int, wall_s: float) -> str:
    return f"{60.0 * runs / wall_s:.0f} runs/min" if wall_s > 0 and runs else "-"


def speed(stats: Mapping[str, Any]) -> list[str]:
    """The speed lines: this invocation's runs per minute, and the floor if it was timed."""
    new, wall_s, jobs = stats["new_runs"], stats["wall_s"], stats["jobs"]
    if not new:
        lines = [f"no new runs (all in {stats['csv']}); {wall_s:.1f} s"]
    else:
        shrunk_s = float(stats.get("shrink_s", 0.0))
        how = f" (shrinking took {shrunk_s:.0f} s of worker time)" if shrunk_s else ""
        workers = "one team at a time" if stats.get("mode") == "team" else f"with {jobs} jobs"
        lines = [f"{new} runs in {wall_s:.1f} s {workers}: {_rate(new, wall_s)}{how}"]
    floor = stats.get("floor")
    if floor:
        rate = _rate(floor["runs"], floor["wall_s"])
        lines.append(
            f"floor: the same {floor['runs']} runs without faults: {floor['wall_s']:.1f} s, {rate}"
        )
    return lines


def print_report(rows: Sequence[Row], stats: Mapping[str, Any]) -> None:
    """The tables, the failures and the speed (a team batch's table also gives the two-leader
    overlaps and the runs that could not run or end)."""
    console = Console(width=max(Console().width, 160))
    team = stats.get("mode") == "team"
    mode = f"chaos --team (rtf {stats['rtf']:g})" if team else "chaos"
    title = f"{mode}: seed {stats['seed']}, {len(rows)} runs ({stats['family']}), {stats['csv']}"
    table = Table(title=title)
    head = ("runs", "completed", "two-leader overlaps") if team else ("runs", "completed")
    keys = ("runs", "completed", "overlaps") if team else ("runs", "completed")
    tail = ("errors",) if team else ()
    for col in ("family", *head, *COLUMNS, *tail):
        table.add_column(col, justify="right" if col != "family" else "left")
    for fam, t in report.by_family(rows).items():
        values = (*keys, *report.VERDICTS, *(("error",) if team else ()))
        table.add_row(fam, *(str(t[k]) for k in values))
    console.print(table)
    kinds = Table(title="by fault kind (a run counts under every kind it had)")
    for col in ("family", "fault kind", "runs", "unsafe", "liveness fail"):
        kinds.add_column(col)
    for (fam, kind), t in report.by_fault_kind(rows).items():
        kinds.add_row(fam, kind, str(t["runs"]), str(t["unsafe"]), str(t["liveness"]))
    console.print(kinds)
    _print_groups(console, rows, team)
    for row in report.failures(rows):
        console.print(_failure_line(row), soft_wrap=True, highlight=False)
    for line in speed(stats):
        console.print(line, highlight=False)


def _print_groups(console: Console, rows: Sequence[Row], team: bool = False) -> None:
    found = report.groups(rows)
    if not found:
        console.print("no failures", highlight=False)
        return
    cols: tuple[str, ...]
    if team:  # team runs are not shrunk
        title, cols = "failures by invariant", ("family", "verdict", "invariant", "runs", "example")
    else:
        title = "failures by what they shrank to (culprit: the smallest failing case's faults)"
        cols = ("family", "verdict", "invariant", "culprit", "runs", "smallest example")
    table = Table(title=title)
    for col in cols:
        table.add_column(col, overflow="fold")
    for g in found:
        culprit = () if team else (g["culprit"],)
        table.add_row(
            g["family"], g["status"], g["invariant"], *culprit, str(g["count"]), g["example"]
        )
    console.print(table)


def _shrunk(row: Row) -> str:
    return f"shrunk ({row['shrunk_team']} robots; {row['shrunk_faults']}): {row['shrunk_replay']}"


def _failure_line(row: Row) -> str:
    if row["status"] == "unsafe":
        what = f"{row['safety']}: {row['safety_detail']}"
    elif row["status"] == "error":
        what = str(row.get("error", ""))
    else:
        what = f"liveness ({row['end_reason']} at {row['sim_time_s']} s)"
    line = f"{row['status'].upper()} {row['family']} #{row['index']} {what}"
    line += f" | reproduce: {row['replay']}"
    return line + (f" | {_shrunk(row)}" if row.get("shrunk_replay") else "")


def print_json(rows: Sequence[Row], stats: Mapping[str, Any]) -> None:
    """One JSON object: the figures, the failures and the speed."""
    doc = {
        **stats,
        "runs": len(rows),
        "by_family": report.by_family(rows),
        "by_fault_kind": [
            {"family": f, "kind": k, **t} for (f, k), t in report.by_fault_kind(rows).items()
        ],
        "groups": report.groups(rows),
        "failures": [dict(r) for r in report.failures(rows)],
        "speed": speed(stats),
    }
    print(json.dumps(doc, default=str))


def print_case(outcome: Outcome, row: Row) -> None:
    """A replayed case: what it ran and how it went."""
    gen = outcome.drawn.gen
    regen = f"rolecast scenario generate {gen.family} --seed {gen.seed} --robots {gen.team}"
    lines = [
        f"case: {row['replay']}",
        f"scenario: {regen}  ({gen.notes[0]})",
        f"faults: {row['faults']}",
        f"run: completed={row['completed']} end_reason={row['end_reason']} "
        f"sim_time_s={row['sim_time_s']} limit_s={row['limit_s']} trace_hash={row['trace_hash']}",
    ]
    lines += [f"unsafe: {v.kind}: {v.detail}" for v in outcome.violations]
    lines.append(
        f"verdict: {row['status']} (liveness {row['liveness']}, baseline {row['baseline'] or '-'})"
    )
    if row.get("shrunk_replay"):
        lines.append(
            f"shrunk ({row['shrunk_team']} robots; {row['shrunk_faults']}): {row['shrunk_replay']}"
        )
    for line in lines:
        print(line)


def print_case_json(outcome: Outcome, row: Row) -> None:
    """A replayed case as one JSON object (its row, the violations and the scenario file)."""
    violations = [{"kind": v.kind, "detail": v.detail, "t_s": v.t_s} for v in outcome.violations]
    doc = {**row, "violations": violations, "scenario_toml": toml_text(outcome.drawn.gen)}
    print(json.dumps(doc, default=str))


def print_team_case(outcome: TeamOutcome, row: Row) -> None:
    """A replayed team case: what it ran, what the harness did, how it went; the role changes
    of a run that failed."""
    gen = outcome.drawn.gen
    regen = f"rolecast scenario generate {gen.family} --seed {gen.seed} --robots {gen.team}"
    lines = [
        f"case: {row['replay']}",
        f"scenario: {regen}  ({gen.notes[0]})",
        f"faults: {row['faults']}",
        f"applied: {row['applied']}",
        f"run: completed={row['completed']} end_reason={row['end_reason']} "
        f"sim_time_s={row['sim_time_s']} limit_s={row['limit_s']} "
        f"two_leaders={row['two_leaders']} dropped={row['dropped']} "
        f"robots_lost={row['robots_lost'] or '-'} wall_s={row['wall_s']}",
    ]
    lines += [f"unsafe: {v.kind}: {v.detail}" for v in outcome.violations]
    lines += [f"error: {outcome.error}"] if outcome.error else []
    if outcome.failed and outcome.summary:
        lines.append("role changes (t [s], robot, from, to):")
        lines += [f"  {t:8.2f}  {r}  {a} -> {b}" for t, r, a, b in outcome.summary["role_changes"]]
    lines.append(
        f"verdict: {row['status']} (liveness {row['liveness'] or '-'}, "
        f"baseline {row['baseline'] or '-'})"
    )
    lines += [f"log: {row['log']}"] if row["log"] else []
    for line in lines:
        print(line)


def print_team_case_json(outcome: TeamOutcome, row: Row) -> None:
    """A replayed team case as one JSON object (its row, the violations, the summary)."""
    violations = [{"kind": v.kind, "detail": v.detail, "t_s": v.t_s} for v in outcome.violations]
    doc = {**row, "violations": violations, "summary": outcome.summary}
    print(json.dumps(doc, default=str))
