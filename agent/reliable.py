"""Reliable, exactly-once delivery of addressed events over a lossy network, sans-IO.

Theory of operation
-------------------
A ``ReliableChannel`` belongs to one robot and serves both directions.

Sending: ``send`` stamps an addressed ``Event`` with the next per-destination ``rseq``
(1, 2, 3… for each destination) and this channel's ``incarnation``, records it as pending and
hands it back to transmit. Each pending entry has a retransmission timer: the first fires
``rto_s`` after the send, and each firing multiplies the timeout by ``backoff`` up to
``rto_max_s``. ``poll(now_s)`` returns the events due again (the same objects, so the receiver
sees identical copies) and drops the entries whose caller deadline has passed; those are
reported once by ``take_expired``. An ``Ack`` naming (our incarnation, rseq) from the
destination clears the entry, after which ``delivered`` answers True.

Receiving: every reliable event addressed to us is acked, even a duplicate, because the ack for
the first copy may have been lost. The event is handed to the application only the first time.
Duplicates are recognised per (sender, sender incarnation) by a window: the highest rseq below
which everything has been delivered, plus the out-of-order rseqs seen above it. The set above
is bounded (``window_max``); when it overflows, the window skips forward to the lowest rseq it
holds. That forgets the gap below, so a message from the gap that arrives later is treated as
a duplicate (acked, not delivered); each skip is counted in ``window_overflow``. A higher
incarnation from a sender means the peer restarted: its window starts afresh. An event from an
older incarnation than the latest seen is a ghost of the previous run and is dropped unacked.

Time is only ever a parameter (``now_s``); ``next_deadline`` tells the shell when to call
``poll`` next. Pending entries live in an insertion-ordered dict, so retransmissions and
expiries come out in send order and a run replays exactly.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass, field

from wire.messages import BROADCAST, Ack, Event

WINDOW_MAX = 1024


@dataclass(slots=True)
class ReliableCounters:
    """What the channel has done and what it refused, for metrics and tests."""

    sent: int = 0
    retransmissions: int = 0
    acked: int = 0
    expired: int = 0
    duplicates_suppressed: int = 0
    stale_incarnation: int = 0
    misaddressed: int = 0
    window_overflow: int = 0
    unknown_acks: int = 0


@dataclass(slots=True)
class _Pending:
    """One sent event awaiting its ack."""

    event: Event
    due_s: float
    rto_s: float
    deadline_s: float | None


@dataclass(slots=True)
class _Window:
    """Which rseqs of one (sender, incarnation) have already been delivered."""

    limit: int
    contiguous: int = 0  # every rseq <= this has been delivered (or skipped on overflow)
    above: set[int] = field(default_factory=set)  # membership only; never iterated in order

    def seen(self, rseq: int) -> bool:
        """True when rseq was delivered before (or forgotten by an overflow skip)."""
        return rseq <= self.contiguous or rseq in self.above

    def add(self, rseq: int) -> int:
        """Record rseq as delivered; return how many overflow skips that forced."""
        self.above.add(rseq)
        self._absorb()
        skips = 0
        while len(self.above) > self.limit:
            # min() does not depend on set order, so the skip is deterministic.
            self.contiguous = min(self.above)
            self.above.discard(self.contiguous)
            self._absorb()
            skips += 1
        return skips

    def _absorb(self) -> None:
        while self.contiguous + 1 in self.above:
            self.contiguous += 1
            self.above.discard(self.contiguous)


@dataclass(slots=True)
class _Peer:
    """Receive state for one sender: its latest incarnation and that incarnation's window."""

    incarnation: int
    window: _Window


class ReliableChannel:
    """Retransmit-until-acked delivery of addressed events, with duplicate suppression."""

    def __init__(
        self,
        self_id: int,
        incarnation: int,
        next_seq: Callable[[], int],
        rto_s: float = 0.3,
        rto_max_s: float = 2.0,
        backoff: float = 1.5,
        *,
        window_max: int = WINDOW_MAX,
    ) -> None:
        if not 0 < rto_s <= rto_max_s or backoff < 1.0 or window_max < 1:
            raise ValueError("need 0 < rto_s <= rto_max_s, backoff >= 1 and window_max >= 1")
        self.self_id = self_id
        self.incarnation = incarnation
        self.counters = ReliableCounters()
        self._next_seq = next_seq
        self._rto_s = rto_s
        self._rto_max_s = rto_max_s
        self._backoff = backoff
        self._window_max = window_max
        self._pending: dict[tuple[int, int], _Pending] = {}
        self._last_rseq: dict[int, int] = {}
        self._expired_rseqs: dict[int, set[int]] = {}
        self._expired: list[Event] = []
        self._peers: dict[int, _Peer] = {}

    # --- sending -----------------------------------------------------------------------------

    def send(self, now_s: float, event: Event, deadline_s: float | None = None) -> Event:
        """Stamp an addressed event with rseq and incarnation, track it, return it to transmit."""
        if event.dest == BROADCAST:
            raise ValueError("reliable send needs an addressed event, not a broadcast")
        if event.sender != self.self_id:
            raise ValueError(f"event sender {event.sender} is not this channel ({self.self_id})")
        rseq = self._last_rseq.get(event.dest, 0) + 1
        self._last_rseq[event.dest] = rseq
        stamped = dataclasses.replace(event, incarnation=self.incarnation, rseq=rseq)
        self._pending[(event.dest, rseq)] = _Pending(
            stamped, now_s + self._rto_s, self._rto_s, deadline_s
        )
        self.counters.sent += 1
        return stamped

    def on_ack(self, now_s: float, ack: Ack) -> None:
        """Clear the pending entry the ack names; ignore (and count) any other ack."""
        if ack.dest != self.self_id:
            self.counters.misaddressed += 1
            return
        key = (ack.sender, ack.rseq)
        if ack.incarnation != self.incarnation or key not in self._pending:
            self.counters.unknown_acks += 1
            return
        del self._pending[key]
        self.counters.acked += 1

    def poll(self, now_s: float) -> list[Event]:
        """Return the retransmissions due at now_s; move entries past their deadline to expired."""
        due: list[Event] = []
        for key, entry in list(self._pending.items()):
            if entry.deadline_s is not None and now_s >= entry.deadline_s:
                self._expire(key, entry)
            elif now_s >= entry.due_s:
                due.append(self._retransmit(now_s, entry))
        return due

    def take_expired(self) -> list[Event]:
        """Return the events dropped at their deadline since the last call, oldest first."""
        expired, self._expired = self._expired, []
        return expired

    def next_deadline(self) -> float | None:
        """Return the earliest retransmission time or caller deadline, or None when idle."""
        times = [_entry_deadline(entry) for entry in self._pending.values()]
        return min(times, default=None)

    def pending_count(self) -> int:
        """Return how many sent events still await an ack."""
        return len(self._pending)

    def pending_names(self) -> frozenset[tuple[str, int]]:
        """(name, dest) of every sent event still awaiting its ack."""
        return frozenset((e.event.name, dest) for (dest, _), e in self._pending.items())

    def is_pending(self, dest: int, rseq: int) -> bool:
        """True while the event (dest, rseq) is being retransmitted."""
        return (dest, rseq) in self._pending

    def delivered(self, dest: int, rseq: int) -> bool:
        """True once the event (dest, rseq) has been acknowledged by dest."""
        was_sent = 0 < rseq <= self._last_rseq.get(dest, 0)
        expired = rseq in self._expired_rseqs.get(dest, ())
        return was_sent and not expired and (dest, rseq) not in self._pending

    def _retransmit(self, now_s: float, entry: _Pending) -> Event:
        entry.rto_s = min(entry.rto_s * self._backoff, self._rto_max_s)
        # From now, not from the missed due time: a late poll must not cause a burst.
        entry.due_s = now_s + entry.rto_s
        self.counters.retransmissions += 1
        return entry.event

    def _expire(self, key: tuple[int, int], entry: _Pending) -> None:
        del self._pending[key]
        dest, rseq = key
        # Remembered so delivered() stays False for it; grows only with expiries.
        self._expired_rseqs.setdefault(dest, set()).add(rseq)
        self._expired.append(entry.event)
        self.counters.expired += 1

    # --- receiving ---------------------------------------------------------------------------

    def on_event(self, now_s: float, event: Event) -> tuple[Event | None, Ack | None]:
        """Return (event for the application or None, ack to send or None)."""
        if event.dest not in (self.self_id, BROADCAST):
            self.counters.misaddressed += 1
            return None, None
        if event.rseq == 0:
            return event, None
        window = self._window_for(event.sender, event.incarnation)
        if window is None:
            self.counters.stale_incarnation += 1
            return None, None
        ack = Ack(
            sender=self.self_id,
            seq=self._next_seq(),
            t_s=now_s,
            dest=event.sender,
            incarnation=event.incarnation,
            rseq=event.rseq,
        )
        if window.seen(event.rseq):
            self.counters.duplicates_suppressed += 1
            return None, ack
        self.counters.window_overflow += window.add(event.rseq)
        return event, ack

    def _window_for(self, sender: int, incarnation: int) -> _Window | None:
        """Return the sender's window for this incarnation, or None if the incarnation is stale."""
        peer = self._peers.get(sender)
        if peer is None or incarnation > peer.incarnation:
            peer = _Peer(incarnation, _Window(self._window_max))
            self._peers[sender] = peer
        if incarnation < peer.incarnation:
            return None
        return peer.window


def _entry_deadline(entry: _Pending) -> float:
    if entry.deadline_s is None:
        return entry.due_s
    return min(entry.due_s, entry.deadline_s)
