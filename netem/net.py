"""A team's network: one lazily created ``Link`` per (src, dst, kind), seeded from one seed.

Faults are applied on the *receive* side, so a broadcast is lost, delayed or duplicated
independently at each receiver, as on a radio channel. Each link's generator is seeded from
``(seed, src, dst, kind)`` through blake2b rather than ``hash()``, which Python salts per
process: the same seed gives the same decisions in every process and on every host, and adding
a robot does not change the streams of the links that already existed.

``receive_many`` takes one message to many receivers (a broadcast, in bench mode) in one call:
the same links, draws and counters as ``receive`` once per receiver, without its per-call
overhead, and with nothing drawn on perfect links. It keeps, per sender and kind, the links to
the receivers it was last given (the same tuple, tick after tick, with an unlimited radio). A
fan whose links are all perfect makes no ``Link`` at all: it counts the broadcasts it carried,
and each link's counters are made from that count when they are asked for (``counters``,
``totals``) or when the fan's receivers change. So a broadcast over perfect links costs one
addition, whatever the number of receivers, and a large fault-free team holds no per-link
objects (200 robots: about 80,000 fewer, which the garbage collector no longer walks).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import ClassVar, Protocol, TypeVar

from netem.faults import LinkFaults, NetemConfig
from netem.link import PERFECT, Link, LinkCounters

try:  # CPython's own BLAKE2; hashlib would load OpenSSL too (~3.6 MB of a robot's memory)
    from _blake2 import blake2b
except ImportError:  # pragma: no cover - another Python
    from hashlib import blake2b

LinkKey = tuple[int, int, str]


class PeerMessage(Protocol):
    """What netem needs of a message: who sent it and what kind it is."""

    TYPE: ClassVar[str]

    @property
    def sender(self) -> int: ...


M = TypeVar("M", bound=PeerMessage)


def link_seed(seed: int, src: int, dst: int, kind: str) -> int:
    """A 64-bit seed for link src -> dst and kind, stable across processes and versions."""
    text = f"rolecast.netem:{seed}:{src}:{dst}:{kind}".encode()
    return int.from_bytes(blake2b(text, digest_size=8).digest(), "big")


@dataclass(slots=True)
class _Fan:
    """The links one sender's messages of one kind take to one set of receivers."""

    receivers: Sequence[int]
    links: list[Link | None]  # per receiver (None: the sender itself); empty if perfect
    perfect: bool  # every link perfect: no links made, broadcasts counted in `carried`
    carried: int = 0  # broadcasts of a perfect fan not yet added to its links' counters


class Netem:
    """Applies a NetemConfig to messages as they arrive at each receiver."""

    def __init__(self, config: NetemConfig, seed: int) -> None:
        self.config = config
        self.seed = seed
        self._links: dict[LinkKey, Link] = {}
        self._perfect: dict[int, bool] = {}  # id of a LinkFaults of the config: no faults
        self._fans: dict[tuple[int, str], _Fan] = {}  # the latest receivers of each sender

    def link(self, src: int, dst: int, kind: str) -> Link:
        """The link src -> dst for messages of `kind`, created on first use."""
        key = (src, dst, kind)
        link = self._links.get(key)
        if link is None:
            faults = self.config.faults_for(src, dst, kind)
            perfect = self._is_perfect(faults)
            # A perfect link never draws, so its seed is never used: not worth a hash.
            seed = 0 if perfect else link_seed(self.seed, src, dst, kind)
            link = Link(faults, seed, faults_until_s=self.config.loss_until_s, perfect=perfect)
            self._links[key] = link
        return link

    def receive(self, now_s: float, dst: int, msg: M) -> list[tuple[float, M]]:
        """(deliver_at_s, msg) for each copy of msg that reaches dst; loopback passes as is."""
        if msg.sender == dst:
            return [(now_s, msg)]
        times_s = self.link(msg.sender, dst, msg.TYPE).receive(now_s)
        return [(t_s, msg) for t_s in times_s]

    def receive_many(
        self, now_s: float, msg: PeerMessage, receivers: Sequence[int]
    ) -> tuple[Sequence[int], list[tuple[int, float]]]:
        """The copies of msg that reach each of `receivers`, as ``receive`` for each in turn
        (loopback passes as is): the receivers it reaches at now_s, in their order, then
        (dst, deliver_at_s) for each later copy, in the order ``receive`` gives them."""
        src, kind = msg.sender, msg.TYPE
        fan = self._fans.get((src, kind))
        if fan is None or fan.receivers is not receivers:
            if fan is not None:
                self._settle(src, kind, fan)
            fan = self._fans[(src, kind)] = self._fan(src, kind, receivers)
        if fan.perfect:  # every link perfect: each copy arrives at once, nothing is drawn
            fan.carried += 1
            return receivers, []
        at_once: list[int] = []
        later: list[tuple[int, float]] = []
        for dst, link in zip(receivers, fan.links, strict=True):
            if link is None:  # loopback
                at_once.append(dst)
            elif link.perfect:
                counters = link.counters
                counters.sent += 1
                counters.delivered += 1
                at_once.append(dst)
            else:
                for t_s in link.receive(now_s):
                    if t_s == now_s:
                        at_once.append(dst)
                    else:
                        later.append((dst, t_s))
        return at_once, later

    def _fan(self, src: int, kind: str, receivers: Sequence[int]) -> _Fan:
        """The links from src to each of `receivers` for `kind` (None for loopback), or none
        made if every one of them is perfect."""
        if self._all_perfect(src, kind, receivers):
            return _Fan(receivers, [], perfect=True)
        links = [None if dst == src else self.link(src, dst, kind) for dst in receivers]
        perfect = all(link is None or link.perfect for link in links)
        if perfect:
            return _Fan(receivers, [], perfect=True)
        return _Fan(receivers, links, perfect=False)

    def _all_perfect(self, src: int, kind: str, receivers: Sequence[int]) -> bool:
        """Whether the config gives every link from src to `receivers` for `kind` no faults,
        told without making the links (one look when no link has faults of its own)."""
        config = self.config
        if not config.per_link:
            return self._is_perfect(config.per_kind.get(kind, config.default))
        return all(
            dst == src or self._is_perfect(config.faults_for(src, dst, kind)) for dst in receivers
        )

    def _is_perfect(self, faults: LinkFaults) -> bool:
        perfect = self._perfect.get(id(faults))  # the config's faults live as long as it
        if perfect is None:
            perfect = self._perfect[id(faults)] = faults == PERFECT
        return perfect

    def _settle(self, src: int, kind: str, fan: _Fan) -> None:
        """Add a perfect fan's broadcasts to the counters of its links (made now if new)."""
        if not fan.carried:
            return
        n, fan.carried = fan.carried, 0
        for dst in fan.receivers:
            if dst != src:
                counters = self.link(src, dst, kind).counters
                counters.sent += n
                counters.delivered += n

    def _settle_all(self) -> None:
        for (src, kind), fan in self._fans.items():
            self._settle(src, kind, fan)

    def counters(self) -> dict[LinkKey, LinkCounters]:
        """A snapshot of every link's counters, in the order the links were first used
        (for a perfect fan's links: first counted)."""
        self._settle_all()
        return {key: replace(link.counters) for key, link in self._links.items()}

    def totals(self) -> LinkCounters:
        """The sum of all links' counters (loopback messages are not counted); a perfect
        fan's broadcasts are added without making its links."""
        total = LinkCounters()
        for link in self._links.values():
            total = total + link.counters
        for (src, _kind), fan in self._fans.items():
            if fan.carried:
                copies = fan.carried * sum(1 for dst in fan.receivers if dst != src)
                total = total + LinkCounters(sent=copies, delivered=copies)
        return total
