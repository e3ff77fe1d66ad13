"""A batch's figures from its CSV rows: runs and verdicts per family, per family and fault
kind, and the failures grouped by what they shrank to (plain data; the command draws it)."""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterable, Mapping
from typing import Any

VERDICTS = ("unsafe", "liveness", "no-fault-fail", "exempt")
FAULT_KINDS = ("loss", "burst", "delay", "duplicate", "reorder", "partition", "kill", "pause")
Row = Mapping[str, Any]


def by_family(rows: Iterable[Row]) -> dict[str, dict[str, int]]:
    """family -> runs, completed and the count of each verdict."""
    out: dict[str, dict[str, int]] = {}
    for row in rows:
        tally = out.setdefault(
            str(row["family"]), {"runs": 0, "completed": 0, **dict.fromkeys(VERDICTS, 0)}
        )
        tally["runs"] += 1
        tally["completed"] += str(row["completed"]) == "True"
        if row["status"] in VERDICTS:
            tally[str(row["status"])] += 1
    return dict(sorted(out.items()))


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
    """The unsafe and liveness-failing rows, by family and index."""
    bad = [r for r in rows if r["status"] in ("unsafe", "liveness")]
    return sorted(bad, key=lambda r: (str(r["family"]), int(r["index"])))


def groups(rows: Iterable[Row]) -> list[dict[str, Any]]:
    """Failures grouped by family, verdict, invariant and culprit (the shrunk case's fault
    kinds): the count and the smallest example (fewest robots, then fewest faults)."""
    found: dict[tuple[str, str, str, str], list[Row]] = defaultdict(list)
    for row in failures(rows):
        what = str(row["safety"]) or "liveness"
        found[(str(row["family"]), str(row["status"]), what, str(row["culprit"]))].append(row)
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
                "example": best["shrunk_replay"] or best["replay"],
                "detail": best["safety_detail"],
                "faults": best["shrunk_faults"] or best["faults"],
            }
        )
    return out


def _size(row: Row) -> tuple[int, int, int]:
    team = int(row["shrunk_team"] or row["team"])
    kinds = str(row["culprit"] or row["fault_kinds"]).count("+") + 1
    return team, kinds, int(row["index"])
