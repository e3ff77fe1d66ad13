"""A log-bucketed latency histogram small enough to travel in one report ``Event``.

Buckets grow by ``GROWTH`` (15 %) from ``FIRST_S`` (50 µs), so ``BUCKETS`` of them span 50 µs
to about 0.3 s (faster ones count in the first, slower ones in the last) and fit in an event's
data (at most 64 items). A percentile is read as the upper edge of the bucket that holds it:
at most 15 % above the true value, never below it, which is the safe side for a latency
target. Histograms from many
receivers merge by adding counts, so a team's percentiles come from all of its samples.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

FIRST_S = 50e-6
GROWTH = 1.15
BUCKETS = 64


def bucket_of(latency_s: float) -> int:
    """The bucket index of one latency (clipped to the first and last buckets)."""
    if latency_s <= FIRST_S:
        return 0
    return min(BUCKETS - 1, math.ceil(math.log(latency_s / FIRST_S) / math.log(GROWTH)))


def upper_edge_s(bucket: int) -> float:
    """The largest latency that falls in bucket."""
    return FIRST_S * GROWTH**bucket


class Histogram:
    """Counts of latencies per bucket."""

    def __init__(self) -> None:
        self.counts = [0] * BUCKETS

    @property
    def total(self) -> int:
        """How many latencies were added."""
        return sum(self.counts)

    def add(self, latency_s: float) -> None:
        """Count one latency."""
        self.counts[bucket_of(latency_s)] += 1

    def merge(self, other: Histogram) -> None:
        """Add other's counts to this histogram's."""
        self.counts = [a + b for a, b in zip(self.counts, other.counts, strict=True)]

    def percentile_s(self, q: float) -> float | None:
        """The upper edge of the bucket holding quantile q (0..1); None when empty."""
        total = self.total
        if total == 0:
            return None
        rank = max(1, math.ceil(q * total))
        seen = 0
        for bucket, count in enumerate(self.counts):
            seen += count
            if seen >= rank:
                return upper_edge_s(bucket)
        return upper_edge_s(BUCKETS - 1)

    def to_data(self) -> dict[str, int]:
        """The non-empty buckets as an event's data: {"b<index>": count}."""
        return {f"b{i}": n for i, n in enumerate(self.counts) if n}

    @classmethod
    def from_data(cls, data: Mapping[str, object]) -> Histogram:
        """A histogram from to_data's form; unknown or malformed items are ignored."""
        hist = cls()
        for key, count in data.items():
            index = key[1:]
            valid = key[:1] == "b" and index.isascii() and index.isdigit() and int(index) < BUCKETS
            if valid and type(count) is int and count > 0:
                hist.counts[int(index)] += count
        return hist
