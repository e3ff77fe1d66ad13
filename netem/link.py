"""The sans-IO model of one directed link carrying one kind of message.

Theory of operation
-------------------
``Link.receive(now_s)`` is called once for each message that arrives at the receiver at sim
time ``now_s`` and answers with the sim times at which copies of it are delivered: ``[]`` if
it is lost, one time normally, two if it is duplicated. The link holds no messages and reads
no clock; the caller (``netem.bus.LossyBus``) queues the copies.

Per message, in order: the Gilbert–Elliott chain (if any) decides burst loss in its current
state and then steps once; independent loss ``loss_p`` is drawn; a partition window drops the
message whatever the draws said. A surviving message is duplicated with ``duplicate_p``, and
each copy is delayed by ``delay_s + U[0, jitter_s]`` plus ``reorder_delay_s`` with
``reorder_p``. From ``faults_until_s`` on, the link is perfect.

Every message consumes exactly ``DRAWS_PER_MESSAGE`` numbers from the link's generator,
whatever happens to it. A *perfect* link (no faults at all: ``LinkFaults()``) draws nothing and
makes no generator, since no draw could change a message's fate there: the fast path that keeps
a large fault-free team cheap. So message *i*'s fate depends only on the seed, *i* and the faults,
and two runs that differ in one fault rate (say loss_p 0.1 vs 0.2) see the same jitter and
duplication for the same messages: common random numbers, which make sweeps less noisy.

Counters obey ``sent == delivered + dropped - duplicated``, where ``delivered`` counts copies
(a duplicated message adds two) and ``duplicated`` counts the extra copies.
"""

from __future__ import annotations

from dataclasses import dataclass
from random import Random  # seeded instances only; never the module-level generator

from netem.faults import LinkFaults

DRAWS_PER_MESSAGE = 8
PERFECT = LinkFaults()


@dataclass(slots=True)
class LinkCounters:
    """What a link (or a sum of links) did with the messages it was given."""

    sent: int = 0
    delivered: int = 0
    dropped: int = 0
    duplicated: int = 0

    def __add__(self, other: LinkCounters) -> LinkCounters:
        return LinkCounters(
            self.sent + other.sent,
            self.delivered + other.delivered,
            self.dropped + other.dropped,
            self.duplicated + other.duplicated,
        )

    def balanced(self) -> bool:
        """True if sent == delivered + dropped - duplicated (every message accounted for)."""
        return self.sent == self.delivered + self.dropped - self.duplicated


class Link:
    """One directed link and one message kind, with its own seeded generator."""

    # A large team has tens of thousands of links: slots make each smaller and quicker to make.
    __slots__ = ("_rng", "_seed", "bad", "counters", "faults", "faults_until_s", "perfect")

    def __init__(
        self,
        faults: LinkFaults,
        seed: int,
        *,
        faults_until_s: float | None = None,
        perfect: bool | None = None,
    ) -> None:
        """`perfect`: whether `faults` is ``PERFECT``, if the caller knows (else compared)."""
        self.faults = faults
        self.faults_until_s = faults_until_s
        self.counters = LinkCounters()
        self.bad = False  # Gilbert–Elliott state; every chain starts good
        self.perfect = faults == PERFECT if perfect is None else perfect
        self._seed = seed
        self._rng: Random | None = None  # made on the first draw: a perfect link never draws

    def receive(self, now_s: float) -> list[float]:
        """Sim times at which copies of a message arriving at now_s are delivered."""
        counters = self.counters
        counters.sent += 1
        if self.perfect:
            counters.delivered += 1
            return [now_s]
        if self._rng is None:
            self._rng = Random(self._seed)
        r = self._rng.random  # DRAWS_PER_MESSAGE draws, in this order, whatever happens
        loss, burst_loss, burst_step, duplicate = r(), r(), r(), r()
        jitter, reorder = (r(), r()), (r(), r())
        if self.faults_until_s is not None and now_s >= self.faults_until_s:
            return self._deliver([now_s])
        faults = self.faults
        lost = self._burst_lost(burst_loss, burst_step) or loss < faults.loss_p
        if lost or (faults.partitions and faults.partitioned(now_s)):
            counters.dropped += 1
            return []
        first = now_s + self._delay_s(jitter[0], reorder[0])
        if duplicate >= faults.duplicate_p:
            return self._deliver([first])
        return self._deliver(sorted((first, now_s + self._delay_s(jitter[1], reorder[1]))))

    def _burst_lost(self, burst_loss: float, burst_step: float) -> bool:
        burst = self.faults.burst
        if burst is None:
            return False
        lost = burst_loss < (burst.loss_bad if self.bad else burst.loss_good)
        # Step after deciding, so the first message meets the initial (good) state.
        if self.bad:
            self.bad = burst_step >= burst.p_bad_to_good
        else:
            self.bad = burst_step < burst.p_good_to_bad
        return lost

    def _delay_s(self, jitter: float, reorder: float) -> float:
        faults = self.faults
        delay_s = faults.delay_s + jitter * faults.jitter_s
        if reorder < faults.reorder_p:
            delay_s += faults.reorder_delay_s
        return delay_s

    def _deliver(self, times_s: list[float]) -> list[float]:
        self.counters.delivered += len(times_s)
        self.counters.duplicated += len(times_s) - 1
        return times_s
