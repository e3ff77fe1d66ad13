"""What `rolecast chaos` prints: the batch's tables, every failure with its reproducing (and
shrunk) command, the speed; or one replayed case. Rich is imported here only."""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from typing import Any

from rich.console import Console
from rich.table import Table

from rolecast.chaos import report
from rolecast.chaos.case import Outcome
from rolecast.chaos.generate import toml_text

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
        lines = [f"{new} runs in {wall_s:.1f} s with {jobs} jobs: {_rate(new, wall_s)}{how}"]
    floor = stats.get("floor")
    if floor:
        rate = _rate(floor["runs"], floor["wall_s"])
        lines.append(
            f"floor: the same {floor['runs']} runs without faults: {floor['wall_s']:.1f} s, {rate}"
        )
    return lines


def print_report(rows: Sequence[Row], stats: Mapping[str, Any]) -> None:
    """The tables, the failures and the speed."""
    console = Console(width=max(Console().width, 160))
    title = f"chaos: seed {stats['seed']}, {len(rows)} runs ({stats['family']}), {stats['csv']}"
    table = Table(title=title)
    for col in ("family", "runs", "completed", *COLUMNS):
        table.add_column(col, justify="right" if col != "family" else "left")
    for fam, t in report.by_family(rows).items():
        table.add_row(fam, *(str(t[k]) for k in ("runs", "completed", *report.VERDICTS)))
    console.print(table)
    kinds = Table(title="by fault kind (a run counts under every kind it had)")
    for col in ("family", "fault kind", "runs", "unsafe", "liveness fail"):
        kinds.add_column(col)
    for (fam, kind), t in report.by_fault_kind(rows).items():
        kinds.add_row(fam, kind, str(t["runs"]), str(t["unsafe"]), str(t["liveness"]))
    console.print(kinds)
    _print_groups(console, rows)
    for row in report.failures(rows):
        console.print(_failure_line(row), soft_wrap=True, highlight=False)
    for line in speed(stats):
        console.print(line, highlight=False)


def _print_groups(console: Console, rows: Sequence[Row]) -> None:
    found = report.groups(rows)
    if not found:
        console.print("no failures", highlight=False)
        return
    table = Table(
        title="failures by what they shrank to (culprit: the smallest failing case's faults)"
    )
    for col in ("family", "verdict", "invariant", "culprit", "runs", "smallest example"):
        table.add_column(col, overflow="fold")
    for g in found:
        table.add_row(
            g["family"], g["status"], g["invariant"], g["culprit"], str(g["count"]), g["example"]
        )
    console.print(table)


def _shrunk(row: Row) -> str:
    return f"shrunk ({row['shrunk_team']} robots; {row['shrunk_faults']}): {row['shrunk_replay']}"


def _failure_line(row: Row) -> str:
    what = f"{row['safety']}: {row['safety_detail']}" if row["status"] == "unsafe" else "liveness"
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
