"""Receive checks shared by every process: who may send what, and what a frame may claim.

Theory of operation
-------------------
``wire.codec.decode`` makes sure a frame is well formed; it cannot tell whether the frame
*makes sense* on the key it came on. On an open team (no authentication) anyone who reaches
the Zenoh network can publish anything, so each process also checks, on receive, what a
frame claims about its origin and its place in the run, and drops what cannot be right. Each
drop is counted by kind (``Drops``) and never raised; the counters reach the ``team`` section
of the run's summary. The kinds:

``bad_key``
    the key's robot id is not a plain ASCII integer in 0..ID_MAX (``rc/<team>/robot/²/state``).
``spoofed``
    the frame's sender field does not match its key, names a robot outside the team, or is
    not the one party that may send this kind of frame (only the world, sender 0, sends
    observations and results; a ``peer_lost`` event is the robot shell's own, never sent).
``out_of_order``
    a State, command or report that is no newer than one already taken from its sender.
``seq_jump``
    a sequence number further ahead of the last one taken than its sender can have counted
    (``SeqGuard``), which would otherwise make every later real frame look old.
``far_time``
    a sim time the world cannot have reached yet: beyond the world's own clock (in the
    world), or beyond rtf × the wall time since this robot joined (in a robot).
``early``
    an observation before this robot said it was ready (the world starts only once every
    robot is: one that comes earlier was not the world's).
``implausible``
    a final report asking for more missing reports than can ever be fetched (clamped).

None of this is authentication: a frame that copies a real one's key, sender, sequence
number and time passes every check (``docs/wire.md``, "What an open team checks").
"""

from __future__ import annotations

from collections.abc import Iterable

from wire.messages import ID_MAX

BAD_KEY = "bad_key"
SPOOFED = "spoofed"
OUT_OF_ORDER = "out_of_order"
SEQ_JUMP = "seq_jump"
FAR_TIME = "far_time"
EARLY = "early"
IMPLAUSIBLE = "implausible"
KINDS = (BAD_KEY, SPOOFED, OUT_OF_ORDER, SEQ_JUMP, FAR_TIME, EARLY, IMPLAUSIBLE)

ID_DIGITS_MAX = len(str(ID_MAX))

# How fast a sender's sequence number can grow, in the receiver's sim time. An engine numbers
# every message it sends (State, Event, Ack, Command) from one counter; a real team of four
# counts about 40 a sim second per robot. A robot steps at most once per sensing period (the
# scenarios sense every 0.1-0.2 s; 10 ms would be fast) and sends per step a command, at most
# one State and a few events and acks: 1,000 a sim second is a generous ceiling. Measured in the
# receiver's own sim time since it last took a State from that sender, so a peer cut off for a
# long window is taken back at once, and a forger cannot widen the bound by its stamp.
SEQ_RATE_MAX_PER_S = 1_000
# Plus the messages of a heartbeat deadline (at most about 5 s, under heavy loss) at that rate,
# twice over: a real sender never gets further ahead than that between two States we take.
# A frame claiming 2**63 - 1 (or anything near it) is dropped, and so the real sender's
# States cannot be made to look old for good; one a forger numbers just above the real ones
# (it must read them first) holds the estimate back only until they catch up.
SEQ_SLACK = 10_000

# A robot's horizon: the world paces sim time at rtf x wall clock from its start, which comes
# after this robot said it was ready, so no real frame is stamped later than rtf x (wall time
# since then). The margin covers clock-rate differences between hosts and the world's start.
HORIZON_RATE_MARGIN = 1.05
HORIZON_SLACK_S = 2.0
# A robot not told its world's rtf bounds it by this: a world waits for every robot's command
# each sensing tick (a round trip of a millisecond or more per 0.1-0.2 s of sim time), so no
# team runs near it; a frame stamped 10^6 s is still dropped for the first 1,000 s of wall time.
RTF_MAX = 1000.0


def plain_id(chunk: str) -> int | None:
    """The robot id a key chunk spells in plain ASCII digits (0..ID_MAX), or None."""
    if not 0 < len(chunk) <= ID_DIGITS_MAX or not (chunk.isascii() and chunk.isdigit()):
        return None
    value = int(chunk)
    return value if value <= ID_MAX else None


def key_id(key: str, index: int) -> int | None:
    """The plain robot id in chunk `index` of `key` (split on "/"), or None."""
    chunks = key.split("/")
    return plain_id(chunks[index]) if len(chunks) > index else None


def horizon_s(rtf: float | None, wall_since_ready_s: float) -> float:
    """The latest sim time the world can have reached `wall_since_ready_s` after this robot
    was ready, for a world paced at `rtf` (None: not known, at most ``RTF_MAX``)."""
    return (rtf or RTF_MAX) * HORIZON_RATE_MARGIN * max(0.0, wall_since_ready_s) + HORIZON_SLACK_S


class Drops:
    """Frames dropped on receive, counted by kind (``KINDS``)."""

    def __init__(self) -> None:
        self.counts = dict.fromkeys(KINDS, 0)

    def add(self, kind: str) -> None:
        """Count one drop of `kind`."""
        self.counts[kind] += 1

    @property
    def total(self) -> int:
        """Every drop, of every kind."""
        return sum(self.counts.values())

    def as_data(self, prefix: str = "drop_") -> dict[str, int]:
        """The counters as report data: ``{prefix + kind: count}``."""
        return {prefix + kind: n for kind, n in self.counts.items()}


def drops_from(data: Iterable[tuple[str, object]], prefix: str = "drop_") -> dict[str, int]:
    """The drop counters in report data (the inverse of ``Drops.as_data``)."""
    return {k[len(prefix) :]: int(v) for k, v in data if k.startswith(prefix) and type(v) is int}


class SeqGuard:
    """The last seq taken from each sender, and the receiver's sim time then."""

    def __init__(self) -> None:
        self._last: dict[int, tuple[int, float]] = {}

    def check(self, sender: int, seq: int, now_s: float) -> str | None:
        """None if `seq` may follow what was taken from sender by `now_s` (the receiver's sim
        time), and take it; else the drop kind: OUT_OF_ORDER (not newer) or SEQ_JUMP (further
        ahead than the sender can have counted since)."""
        last_seq, last_now_s = self._last.get(sender, (0, 0.0))
        if seq <= last_seq:
            return OUT_OF_ORDER
        if seq - last_seq > SEQ_SLACK + SEQ_RATE_MAX_PER_S * max(0.0, now_s - last_now_s):
            return SEQ_JUMP
        self._last[sender] = (seq, max(now_s, last_now_s))
        return None
