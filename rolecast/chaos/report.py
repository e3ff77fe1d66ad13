"""A batch's figures from its CSV rows: runs and verdicts per family, per family and fault
kind, and the failures grouped by what they shrank to (plain data; the command draws it).

Bench and team batches (`rolecast.chaos.team`) share it: a team row has no shrunk case, may
have the status ``error`` (the team could not run, or did not end) and the fault kind ``cut``.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterable, Mapping
from typing import Any

VERDICTS = ("unsafe", "liveness", "no-fault-fail", "exempt")
FAILURES = ("unsafe", "liveness", "error")  # the rows listed as failures
FAULT_KINDS = (
    "loss",
    "burst",
    "delay",
    "duplicate",
    "reorder",
    "partition",
    "kill",
    "pause",
    "cut",
)
Row = Mapping[str, Any]


def by_family(rows: Iterable[Row]) -> dict[str, dict[str, int]]:
    """family -> runs, completed, the count of each verdict, errors, and the runs' overlaps
    of two robots in an exclusive role (``two_leaders``, summed)."""
    out: dict[str, dict[str, int]] = {}
    for row in rows:
        tally = out.setdefault(
            str(row["family"]),
            {"runs": 0, "completed": 0, **dict.fromkeys(VERDICTS, 0), "error": 0, "overlaps": 0},
        )
        tally["runs"] += 1
        tally["completed"] += str(row["completed"]) == "True"
        if row["status"] in (*VERDICTS, "error"):
            tally[str(row["status"])] += 1
        tally["overlaps"] += _count(row.get("two_leaders"))
    return dict(sorted(out.items()))


def _count(value: object) -> int:
    """A count read back from the CSV ("" when the run gave none)."""
    try:
        return int(float(str(value)))
    except ValueError:
        return 0


def by_fault_kind(rows: Iterable[Row]) -> dict[tuple[str, str], dict[str, int]]:
    """(family, fault kind) -> runs that had that kind of fault, and how many were unsafe or
    failed liveness (a run counts under every kind it had)."""
    out: dict[tuple[str, str], dict[str, int]] = {}
    for row in rows:
        for kind in str(row["fault_kinds"]).split(";") if row["fault_kinds"] else ["none"]:
            tally = out.setdefault(
                (str(row["family"]), kind), {"runs": 0, "unsafe": 0, "liveness": 0}
            )
            tally["runs"] += 1
            if row["status"] in ("unsafe", "liveness"):
                tally[str(row["status"])] += 1
    order = {k: i for i, k in enumerate((*FAULT_KINDS, "none"))}
    return dict(sorted(out.items(), key=lambda kv: (kv[0][0], order.get(kv[0][1], 99))))


def failures(rows: Iterable[Row]) -> list[Row]:
    """The unsafe, liveness-failing and (team mode) error rows, by family and index."""
    bad = [r for r in rows if r["status"] in FAILURES]
    return sorted(bad, key=lambda r: (str(r["family"]), int(r["index"])))


def groups(rows: Iterable[Row]) -> list[dict[str, Any]]:
    """Failures grouped by family, verdict, invariant and culprit (the shrunk case's fault
    kinds): the count and the smallest example (fewest robots, then fewest faults)."""
    found: dict[tuple[str, str, str, str], list[Row]] = defaultdict(list)
    for row in failures(rows):
        what = str(row["safety"]) or str(row["status"])
        culprit = str(row.get("culprit", ""))
        found[(str(row["family"]), str(row["status"]), what, culprit)].append(row)
    out = []
    for (family, verdict, what, culprit), members in sorted(found.items()):
        best = min(members, key=_size)
        out.append(
            {
                "family": family,
                "status": verdict,
                "invariant": what,
                "culprit": culprit or "(not shrunk)",
                "count": len(members),
                "example": best.get("shrunk_replay") or best["replay"],
                "detail": best["safety_detail"],
                "faults": best.get("shrunk_faults") or best["faults"],
            }
        )
    return out


def _size(row: Row) -> tuple[int, int, int]:
    team = int(row.get("shrunk_team") or row["team"])
    kinds = str(row.get("culprit") or row["fault_kinds"]).count("+") + 1
    return team, kinds, int(row["index"])
