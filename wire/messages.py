"""Robot-to-robot messages: what one robot's role engine says to another's.

Theory of operation
-------------------
Two kinds of traffic, as in the paper (§3.1):

* ``State`` — the *synchronous* messages: every robot broadcasts its pose, velocity, role and
  the term of the exclusive role it believes current, at a constant rate.
* ``Event`` — the *asynchronous* messages: offers, accepts, confirms, requests, resignations.
  An event is addressed (``dest >= 0``) or broadcast (``dest == BROADCAST``). An event sent
  through the reliable layer carries ``rseq > 0`` (its per-destination sequence number) and the
  sender's ``incarnation``; the receiver answers it with an ``Ack``.

Every message has a type tag (``TYPE``), the schema version of this module, the sender's id, the
sender's sequence number and the sender's sim time. Messages are frozen, slotted dataclasses
that validate on construction, so a message that exists is a well-formed one; the codec
(``wire.codec``) relies on that to reject anything else a peer might send.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar

SCHEMA_VERSION = 1
BROADCAST = -1
ID_MAX = 65_535
SEQ_MAX = 2**63 - 1
NAME_LEN_MAX = 64
DATA_ITEMS_MAX = 64
STR_LEN_MAX = 256
HEARD_MAX = 64  # entries of a State's ``heard``

Scalar = bool | int | float | str
_isfinite = math.isfinite


class MessageError(ValueError):
    """A message field is out of its type or range."""


def check_id(name: str, value: int, *, allow_broadcast: bool = False) -> None:
    """Raise MessageError unless value is a robot id (or BROADCAST when allowed)."""
    if type(value) is not int:
        raise MessageError(f"{name}: must be an int, got {type(value).__name__}")
    low = BROADCAST if allow_broadcast else 0
    if not low <= value <= ID_MAX:
        raise MessageError(f"{name}: {value} is outside {low}..{ID_MAX}")


def check_count(name: str, value: int) -> None:
    """Raise MessageError unless value is a non-negative int that fits in 63 bits."""
    if type(value) is not int or not 0 <= value <= SEQ_MAX:
        raise MessageError(f"{name}: must be an int in 0..2**63-1, got {value!r}")


def check_float(name: str, value: float) -> None:
    """Raise MessageError unless value is a finite number."""
    if type(value) not in (float, int) or not math.isfinite(value):
        raise MessageError(f"{name}: must be a finite number, got {value!r}")


def check_name(name: str, value: str) -> None:
    """Raise MessageError unless value is a short non-empty string."""
    if type(value) is not str or not 0 < len(value) <= NAME_LEN_MAX:
        raise MessageError(f"{name}: must be a string of 1..{NAME_LEN_MAX} characters")


def check_vector(name: str, value: tuple[float, ...], size: int) -> None:
    """Raise MessageError unless value is a tuple of `size` finite numbers."""
    if type(value) is not tuple or len(value) != size:
        raise MessageError(f"{name}: must be a tuple of {size} numbers")
    for x in value:
        if type(x) is not float or not _isfinite(x):
            check_float(f"{name}[{value.index(x)}]", x)  # an int passes here too


def check_data(name: str, data: Mapping[str, Scalar]) -> None:
    """Raise MessageError unless data is a small flat mapping of names to scalars."""
    if not isinstance(data, Mapping) or len(data) > DATA_ITEMS_MAX:
        raise MessageError(f"{name}: must be a mapping of at most {DATA_ITEMS_MAX} items")
    items: Mapping[str, Any] = data  # its values' types are checked here
    for key, value in items.items():
        if type(key) is not str or not 0 < len(key) <= NAME_LEN_MAX:
            check_name(f"{name} key", key)
        kind = type(value)
        if kind is float or kind is int:
            if not _isfinite(value):
                check_float(f"{name}[{key}]", value)
        elif kind is str:
            if len(value) > STR_LEN_MAX:
                raise MessageError(f"{name}[{key}]: string longer than {STR_LEN_MAX}")
        elif isinstance(value, float | int) and kind is not bool:  # a subclass of either
            check_float(f"{name}[{key}]", value)
        elif kind is not bool:
            raise MessageError(f"{name}[{key}]: must be bool, int, float or str")


def check_heard(heard: tuple[tuple[int, float], ...]) -> None:
    """Raise MessageError unless heard is a short tuple of (robot id, finite time) pairs."""
    if type(heard) is not tuple or len(heard) > HEARD_MAX:
        raise MessageError(f"heard: must be a tuple of at most {HEARD_MAX} pairs")
    for pair in heard:
        if type(pair) is not tuple or len(pair) != 2:
            raise MessageError("heard: each item must be a (robot, t_s) pair")
        check_id("heard robot", pair[0])
        check_float("heard t_s", pair[1])


def check_header(sender: int, seq: int, t_s: float) -> None:
    """Validate the fields every message carries."""
    check_id("sender", sender)
    check_count("seq", seq)
    check_float("t_s", t_s)


@dataclass(frozen=True, slots=True)
class State:
    """Periodic broadcast of a robot's estimated state (the paper's synchronous message)."""

    TYPE: ClassVar[str] = "state"
    sender: int
    seq: int
    t_s: float
    role: str
    term: int = 0
    pose: tuple[float, float, float] = (0.0, 0.0, 0.0)
    vel: tuple[float, float, float] = (0.0, 0.0, 0.0)
    data: Mapping[str, Scalar] = field(default_factory=dict)
    # (peer, t_s): the send time of the latest State this robot heard from each peer, so that
    # a robot in an exclusive role knows who still hears it (its lease, `agent.engine`).
    heard: tuple[tuple[int, float], ...] = ()

    def __post_init__(self) -> None:
        check_header(self.sender, self.seq, self.t_s)
        check_name("role", self.role)
        check_count("term", self.term)
        check_vector("pose", self.pose, 3)
        check_vector("vel", self.vel, 3)
        check_data("data", self.data)
        check_heard(self.heard)


@dataclass(frozen=True, slots=True)
class Event:
    """An asynchronous message: addressed to `dest`, or to everyone when dest is BROADCAST."""

    TYPE: ClassVar[str] = "event"
    sender: int
    seq: int
    t_s: float
    dest: int
    name: str
    term: int = 0
    data: Mapping[str, Scalar] = field(default_factory=dict)
    incarnation: int = 0
    rseq: int = 0  # 0: unreliable; >0: per-destination number assigned by the reliable layer

    def __post_init__(self) -> None:
        check_header(self.sender, self.seq, self.t_s)
        check_id("dest", self.dest, allow_broadcast=True)
        check_name("name", self.name)
        check_count("term", self.term)
        check_data("data", self.data)
        check_count("incarnation", self.incarnation)
        check_count("rseq", self.rseq)
        if self.rseq and self.dest == BROADCAST:
            raise MessageError("rseq: a reliable event must be addressed, not broadcast")


@dataclass(frozen=True, slots=True)
class Ack:
    """Acknowledges the reliable event (`incarnation`, `rseq`) that `dest` sent to `sender`."""

    TYPE: ClassVar[str] = "ack"
    sender: int
    seq: int
    t_s: float
    dest: int
    incarnation: int
    rseq: int

    def __post_init__(self) -> None:
        check_header(self.sender, self.seq, self.t_s)
        check_id("dest", self.dest)
        check_count("incarnation", self.incarnation)
        check_count("rseq", self.rseq)
        if self.rseq == 0:
            raise MessageError("rseq: an ack names a reliable event, so rseq must be > 0")


PeerMessage = State | Event | Ack
