"""Absolute deadlines for a fixed-step loop run at a real-time factor (sans-IO: time is passed in).

Step n (from 1) is due at ``start + n * dt_s / rtf`` of wall time. A loop that sleeps until
each deadline cannot drift, because a late step does not push back the ones after it: they
are simply due already, so the loop runs them back to back until it has caught up. No step is
ever dropped (sim time would then run slower than the wall clock × rtf promised). A step that
starts more than ``tolerance_s`` after its deadline is counted late; ``tolerance_s`` defaults
to one period, or 2 ms if that is shorter (an event loop's timer cannot do better).
"""

from __future__ import annotations

from dataclasses import dataclass

TOLERANCE_MIN_S = 0.002


@dataclass
class PaceStats:
    """How well a loop kept its deadlines."""

    steps: int = 0
    late: int = 0
    lag_max_s: float = 0.0


class Pacer:
    """The deadlines of one loop, and its record of lateness."""

    def __init__(
        self, start_s: float, dt_s: float, rtf: float, tolerance_s: float | None = None
    ) -> None:
        if not rtf > 0.0 or not dt_s > 0.0:
            raise ValueError(f"rtf and dt_s must be > 0, got rtf={rtf!r}, dt_s={dt_s!r}")
        self.start_s = start_s
        self.period_s = dt_s / rtf
        self.tolerance_s = (
            max(self.period_s, TOLERANCE_MIN_S) if tolerance_s is None else tolerance_s
        )
        self.stats = PaceStats()

    def deadline(self, step: int) -> float:
        """Wall time at which step `step` is due."""
        return self.start_s + step * self.period_s

    def wait_s(self, step: int, now_s: float) -> float:
        """How long to sleep before step `step` (0 when it is due or overdue)."""
        return max(0.0, self.deadline(step) - now_s)

    def started(self, step: int, now_s: float) -> bool:
        """Record that step `step` started at now_s; True if that was late."""
        lag_s = now_s - self.deadline(step)
        stats = self.stats
        stats.steps += 1
        stats.lag_max_s = max(stats.lag_max_s, lag_s)
        late = lag_s > self.tolerance_s
        stats.late += late
        return late
