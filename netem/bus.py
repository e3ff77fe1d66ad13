"""``LossyBus``: a ``wire.bus.Bus`` seen through a lossy network by one receiver.

Theory of operation
-------------------
Each robot gets its own ``LossyBus`` around the shared bus. Publishing passes straight
through; faults act on receive. When the inner bus hands the wrapper a message, the wrapper
asks ``Netem`` when its copies reach this receiver, and queues them in a heap ordered by
(deliver_at_s, arrival number), so equal times keep arrival order and no two entries are ever
compared by message. ``advance(now_s)`` moves this bus's sim time and hands every due copy to
its handler in that order; a copy that a handler's own publish makes due by ``now_s`` is
delivered in the same call, so after ``advance(now_s)`` nothing due by ``now_s`` is pending.

The wrapper has no clock: a message arriving from the inner bus is stamped with the time of
the last ``advance``. ``next_deadline()`` tells the shell when to call ``advance`` next.

Messages that are not peer messages (no int ``sender`` and str ``TYPE``) are not robot-to-robot
traffic, so they pass to the handler at once, untouched.
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass
from typing import Any

from netem.net import Netem
from wire.bus import Bus, Handler, Subscription


@dataclass
class _LossySubscription:
    bus: LossyBus
    inner: Subscription | None = None
    closed: bool = False

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            if self.inner is not None:
                self.inner.close()
            self.bus.forget(self)


_Pending = tuple[float, int, str, Any, Handler, _LossySubscription]


class LossyBus:
    """One receiver's view of `inner`, with `netem`'s faults applied on receive."""

    def __init__(self, inner: Bus, netem: Netem, receiver: int) -> None:
        self.inner = inner
        self.netem = netem
        self.receiver = receiver
        self.now_s = 0.0
        self._heap: list[_Pending] = []
        self._arrivals = 0

    def publish(self, key: str, msg: Any) -> None:
        """Publish on the inner bus; faults apply at each receiver, not here."""
        self.inner.publish(key, msg)

    def subscribe(self, key_expr: str, handler: Handler, *, wake: bool = True) -> Subscription:
        """Subscribe handler to key_expr; its messages pass through the netem model."""
        sub = _LossySubscription(self)

        def on_arrival(key: str, msg: Any) -> None:
            self._arrive(key, msg, handler, sub)

        sub.inner = self.inner.subscribe(key_expr, on_arrival, wake=wake)
        return sub

    def advance(self, now_s: float) -> int:
        """Deliver every pending copy due by now_s, in time order; return how many."""
        if now_s < self.now_s:
            raise ValueError(f"now_s: {now_s} is before the last advance, {self.now_s}")
        self.now_s = now_s
        released = 0
        while self._heap and self._heap[0][0] <= now_s:
            _, _, key, msg, handler, _ = heapq.heappop(self._heap)
            handler(key, msg)
            released += 1
        return released

    def pending(self) -> int:
        """How many copies are queued for later delivery."""
        return len(self._heap)

    def next_deadline(self) -> float | None:
        """Sim time of the next queued delivery, or None if nothing is queued."""
        return self._heap[0][0] if self._heap else None

    def forget(self, sub: _LossySubscription) -> None:
        """Drop the queued copies of a closed subscription."""
        self._heap = [entry for entry in self._heap if entry[5] is not sub]
        heapq.heapify(self._heap)

    def _arrive(self, key: str, msg: Any, handler: Handler, sub: _LossySubscription) -> None:
        if sub.closed:
            return
        if not _is_peer_message(msg):
            handler(key, msg)
            return
        for deliver_at_s, copy in self.netem.receive(self.now_s, self.receiver, msg):
            self._arrivals += 1
            heapq.heappush(self._heap, (deliver_at_s, self._arrivals, key, copy, handler, sub))


def _is_peer_message(msg: object) -> bool:
    return type(getattr(msg, "sender", None)) is int and type(getattr(msg, "TYPE", None)) is str
