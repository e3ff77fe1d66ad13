"""Figures 14 and 15 from a τ sweep's CSV rows: completion times, deadlocks per 100 runs, and
the deadlocks counted by the detector that ended them and by their kind.

Rows are the CSV's strings (``rolecast.experiments.sweep``). A row from a CSV written before a
column existed has it empty; such deadlocks count as ``unknown``.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterable, Mapping

from rolecast.experiments.plots import wilson95
from rolecast.tasks.search_deadlock import KINDS

DETECTORS = ("supervisor", "timeout")  # the run JSON's deadlock_by
UNKNOWN = "unknown"  # a deadlocked row from a CSV written before it had the column
Row = Mapping[str, str]


def completion_times(rows: Iterable[Row]) -> dict[float, list[float]]:
    """τ -> the sim times of the runs that completed."""
    times: dict[float, list[float]] = defaultdict(list)
    for row in rows:
        if row.get("completed") == "True":
            times[float(row["tau"])].append(float(row["sim_time_s"]))
    return dict(times)


def runs_per_tau(rows: Iterable[Row]) -> dict[float, int]:
    """τ -> how many runs the rows hold."""
    runs: dict[float, int] = defaultdict(int)
    for row in rows:
        runs[float(row["tau"])] += 1
    return dict(runs)


def deadlocks_per_100(
    rows: Iterable[Row], kind: str | None = None
) -> dict[float, tuple[float, float, float]]:
    """τ -> deadlocks (of `kind` only, if given) per 100 runs with its 95% Wilson interval
    (low, high)."""
    counts: dict[float, list[int]] = defaultdict(lambda: [0, 0])
    for row in rows:
        tally = counts[float(row["tau"])]
        locked = row.get("deadlocked") == "True"
        tally[0] += locked and (kind is None or (row.get("deadlock_kind") or UNKNOWN) == kind)
        tally[1] += 1
    out = {}
    for x, (k, n) in counts.items():
        p, low, high = wilson95(k, n)
        out[x] = (100 * p, 100 * low, 100 * high)
    return out


def deadlocks_by(
    rows: Iterable[Row], column: str, names: tuple[str, ...]
) -> dict[float, dict[str, int]]:
    """τ -> deadlocked runs by the value of `column` (each of `names` counted, even if 0;
    UNKNOWN for rows without the column)."""
    out: dict[float, dict[str, int]] = {}
    for row in rows:
        counts = out.setdefault(float(row["tau"]), dict.fromkeys(names, 0))
        if row.get("deadlocked") == "True":
            value = row.get(column) or UNKNOWN
            counts[value] = counts.get(value, 0) + 1
    return out


def deadlocks_by_detector(rows: Iterable[Row]) -> dict[float, dict[str, int]]:
    """τ -> deadlocked runs by the detector that ended them ("supervisor", "timeout")."""
    return deadlocks_by(rows, "deadlock_by", DETECTORS)


def deadlocks_by_kind(rows: Iterable[Row]) -> dict[float, dict[str, int]]:
    """τ -> deadlocked runs by kind ("mechanism", "navigation", "other")."""
    return deadlocks_by(rows, "deadlock_kind", KINDS)


def kinds_present(rows: Iterable[Row]) -> list[str]:
    """The kinds to plot: mechanism and navigation always, the others if any run has them."""
    seen = {row.get("deadlock_kind") or UNKNOWN for row in rows if row.get("deadlocked") == "True"}
    return [k for k in (*KINDS, UNKNOWN) if k in KINDS[:2] or k in seen]
