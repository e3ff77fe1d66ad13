"""Named descriptions of network faults: what can go wrong on a link, and where.

These are plain frozen dataclasses that validate on construction, so a scenario file with a
probability of 1.5 or a negative delay fails at load time with a message naming the field. The
models that act on them live in ``netem.link`` and ``netem.net``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

from wire.messages import Ack, Event, State

PEER_KINDS: tuple[str, ...] = (State.TYPE, Event.TYPE, Ack.TYPE)
FaultsKey = tuple[int, int] | tuple[int, int, str]  # (src, dst), or (src, dst, kind)
# The kinds a command line's --loss applies to, by their plural names (--loss-kinds).
LOSS_KIND_NAMES: dict[str, str] = {"events": Event.TYPE, "acks": Ack.TYPE, "states": State.TYPE}
# The paper's Fig. 9 loses the exchange messages and their acknowledgements; the synchronous
# state broadcasts, by which robots estimate each other, get through.
DEFAULT_LOSS_KINDS: tuple[str, ...] = (Event.TYPE, Ack.TYPE)


def parse_loss_kinds(text: str) -> tuple[str, ...]:
    """'events,acks' -> ('event', 'ack'), in PEER_KINDS order; ValueError naming a bad name."""
    names = [part.strip() for part in text.split(",")]
    if not any(names):
        raise ValueError(f"expected some of {','.join(LOSS_KIND_NAMES)}, got {text!r}")
    for name in names:
        if name not in LOSS_KIND_NAMES:
            known = ", ".join(LOSS_KIND_NAMES)
            raise ValueError(f"unknown message kind {name!r} (known: {known})")
    chosen = {LOSS_KIND_NAMES[name] for name in names}
    return tuple(kind for kind in PEER_KINDS if kind in chosen)


def loss_kinds_text(kinds: tuple[str, ...]) -> str:
    """('event', 'ack') -> 'events,acks': the --loss-kinds form, in a fixed order."""
    names = {kind: name for name, kind in LOSS_KIND_NAMES.items()}
    return ",".join(names[kind] for kind in LOSS_KIND_NAMES.values() if kind in kinds)


def _check_number(name: str, value: float) -> None:
    if isinstance(value, bool) or not isinstance(value, int | float) or math.isnan(value):
        raise ValueError(f"{name}: must be a number, got {value!r}")


def check_probability(name: str, value: float) -> None:
    """Raise ValueError unless value is a probability in [0, 1]."""
    _check_number(name, value)
    if not 0.0 <= value <= 1.0:
        raise ValueError(f"{name}: must be a probability in [0, 1], got {value!r}")


def check_duration(name: str, value: float) -> None:
    """Raise ValueError unless value is a finite, non-negative number of seconds."""
    _check_number(name, value)
    if not 0.0 <= value < math.inf:
        raise ValueError(f"{name}: must be a finite duration >= 0 s, got {value!r}")


@dataclass(frozen=True, slots=True)
class GilbertElliott:
    """Bursty loss: a two-state (good/bad) Markov chain stepped once per message.

    A message is lost with probability `loss_good` in the good state and `loss_bad` in the
    bad state; the chain starts in the good state.
    """

    p_good_to_bad: float
    p_bad_to_good: float
    loss_good: float = 0.0
    loss_bad: float = 1.0

    def __post_init__(self) -> None:
        for name in ("p_good_to_bad", "p_bad_to_good", "loss_good", "loss_bad"):
            check_probability(f"burst.{name}", getattr(self, name))

    def stationary_bad_p(self) -> float:
        """Long-run fraction of messages that meet the bad state."""
        total = self.p_good_to_bad + self.p_bad_to_good
        # With no transitions at all the chain never leaves its initial (good) state.
        return self.p_good_to_bad / total if total > 0.0 else 0.0

    def stationary_loss_p(self) -> float:
        """Long-run loss probability of this chain alone."""
        bad_p = self.stationary_bad_p()
        return (1.0 - bad_p) * self.loss_good + bad_p * self.loss_bad


@dataclass(frozen=True, slots=True)
class LinkFaults:
    """The faults of one directed link for one message kind; the default is a perfect link.

    `loss_p` is independent (Bernoulli) loss, applied on top of the `burst` chain if any.
    Each delivered copy is delayed by `delay_s` plus a uniform draw in [0, `jitter_s`], plus
    `reorder_delay_s` with probability `reorder_p`. A delivered message is duplicated with
    probability `duplicate_p`. `partitions` are sim-time windows [start_s, end_s) in which
    the link drops everything (end_s may be inf).
    """

    loss_p: float = 0.0
    burst: GilbertElliott | None = None
    delay_s: float = 0.0
    jitter_s: float = 0.0
    duplicate_p: float = 0.0
    reorder_p: float = 0.0
    reorder_delay_s: float = 0.05
    partitions: tuple[tuple[float, float], ...] = ()

    def __post_init__(self) -> None:
        for name in ("loss_p", "duplicate_p", "reorder_p"):
            check_probability(name, getattr(self, name))
        for name in ("delay_s", "jitter_s", "reorder_delay_s"):
            check_duration(name, getattr(self, name))
        if self.burst is not None and not isinstance(self.burst, GilbertElliott):
            raise ValueError(f"burst: must be a GilbertElliott or None, got {self.burst!r}")
        # Scenario files give lists; store tuples so the value is immutable and comparable.
        object.__setattr__(self, "partitions", _partitions(self.partitions))

    def partitioned(self, now_s: float) -> bool:
        """True if now_s falls inside one of the partition windows."""
        return any(start_s <= now_s < end_s for start_s, end_s in self.partitions)


def _partitions(value: object) -> tuple[tuple[float, float], ...]:
    if isinstance(value, str | bytes) or not isinstance(value, tuple | list):
        raise ValueError(f"partitions: must be a sequence of (start_s, end_s), got {value!r}")
    windows = []
    for i, window in enumerate(value):
        if not isinstance(window, tuple | list) or len(window) != 2:
            raise ValueError(f"partitions[{i}]: must be a pair (start_s, end_s), got {window!r}")
        start_s, end_s = window
        _check_number(f"partitions[{i}].start_s", start_s)
        _check_number(f"partitions[{i}].end_s", end_s)
        if not (math.isfinite(start_s) and start_s < end_s):
            raise ValueError(f"partitions[{i}]: need finite start_s < end_s, got {window!r}")
        windows.append((float(start_s), float(end_s)))
    return tuple(windows)


@dataclass(frozen=True, slots=True)
class NetemConfig:
    """Faults for a whole team: per link and kind (src, dst, kind) over per link (src, dst) over
    per message kind over the default.

    If `loss_until_s` is set, every fault (loss, delay, duplication, reordering, partitions)
    stops at that sim time, so a test can check that a protocol completes once the network
    heals.
    """

    default: LinkFaults = field(default_factory=LinkFaults)
    per_kind: Mapping[str, LinkFaults] = field(default_factory=dict)
    per_link: Mapping[FaultsKey, LinkFaults] = field(default_factory=dict)
    loss_until_s: float | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.default, LinkFaults):
            raise ValueError(f"default: must be a LinkFaults, got {self.default!r}")
        for kind, faults in _items("per_kind", self.per_kind):
            if kind not in PEER_KINDS:
                raise ValueError(f"per_kind: unknown message kind {kind!r}, not in {PEER_KINDS}")
            _check_faults(f"per_kind[{kind!r}]", faults)
        for link, faults in _items("per_link", self.per_link):
            _check_link(link)
            _check_faults(f"per_link[{link!r}]", faults)
        if self.loss_until_s is not None:
            _check_number("loss_until_s", self.loss_until_s)
        # Read-only views, so a shared config cannot be changed under a running Netem.
        object.__setattr__(self, "per_kind", MappingProxyType(dict(self.per_kind)))
        object.__setattr__(self, "per_link", MappingProxyType(dict(self.per_link)))

    def __reduce__(self) -> tuple[Any, ...]:
        """Pickled as its constructor's arguments (a robot process gets its config so)."""
        args = (self.default, dict(self.per_kind), dict(self.per_link), self.loss_until_s)
        return (NetemConfig, args)

    @classmethod
    def lossy(cls, loss_p: float, *, loss_until_s: float | None = None) -> NetemConfig:
        """Independent loss with probability loss_p on every link and kind."""
        return cls(default=LinkFaults(loss_p=loss_p), loss_until_s=loss_until_s)

    @classmethod
    def lossy_kinds(
        cls, loss_p: float, kinds: tuple[str, ...], *, loss_until_s: float | None = None
    ) -> NetemConfig:
        """Independent loss with probability loss_p on every link, for the message kinds
        named (the others get through); every kind named: `lossy`, the same streams."""
        if set(kinds) >= set(PEER_KINDS):
            return cls.lossy(loss_p, loss_until_s=loss_until_s)
        per_kind = {kind: LinkFaults(loss_p=loss_p) for kind in kinds}
        return cls(per_kind=per_kind, loss_until_s=loss_until_s)

    def faults_for(self, src: int, dst: int, kind: str) -> LinkFaults:
        """The faults of link src -> dst for messages of `kind`."""
        faults = self.per_link.get((src, dst, kind))
        if faults is None:
            faults = self.per_link.get((src, dst))
        if faults is None:
            faults = self.per_kind.get(kind, self.default)
        return faults


def _items(name: str, value: object) -> list[tuple[object, object]]:
    if not isinstance(value, Mapping):
        raise ValueError(f"{name}: must be a mapping, got {value!r}")
    return list(value.items())


def _check_faults(name: str, faults: object) -> None:
    if not isinstance(faults, LinkFaults):
        raise ValueError(f"{name}: must be a LinkFaults, got {faults!r}")


def _check_link(link: object) -> None:
    ok = (
        isinstance(link, tuple)
        and len(link) in (2, 3)
        and all(type(end) is int and end >= 0 for end in link[:2])
        and (len(link) == 2 or link[2] in PEER_KINDS)
    )
    if not ok:
        raise ValueError(
            f"per_link: key must be a (src, dst) pair of robot ids or (src, dst, kind), "
            f"got {link!r}"
        )
