"""The Bus protocol over Eclipse Zenoh: what team mode's separate processes talk through.

Theory of operation
-------------------
This is the only module of the running project that imports ``zenoh`` (the other,
``wire.zenoh_floor``, is a bare peer the team benchmark measures the middleware with).
Everything else sees a ``wire.bus.Bus``: ``publish(key, msg)`` and ``subscribe(key_expr,
handler)``, with messages from ``wire.messages`` / ``wire.body`` and keys from ``wire.bus``.

**Threads.** Zenoh delivers samples on its own threads and hands each to a Python thread of
the subscriber's (its default; run on Zenoh's own thread instead, a callback would stall
Zenoh's receiving whenever the loop holds the GIL). Those callbacks do almost nothing:
check the payload size, copy the bytes, and append ``(subscription, key, bytes)`` to one
bounded inbox under a lock, stamped with the wall clock (``arrival_wall_s`` while its handler
runs: when the message reached this process). The asyncio loop is woken with
``call_soon_threadsafe`` only when the inbox goes from empty to non-empty, so a burst of N
samples costs a handful of wake-ups, not N (a wake-up per message costs 6-100 µs of CPU on a
small machine); a subscription made with ``wake=False`` never wakes it, its samples wait for
the next one that does. The loop-side drain decodes each payload with ``wire.codec.decode``
and calls the handler on the loop thread, so handlers, like the role engine, never see a
second thread. A drain pass handles at most
``DRAIN_MAX`` samples and then yields to the loop, so a flood cannot starve other tasks.

**Overflow.** The inbox holds at most ``queue_max`` samples and ``queue_bytes_max`` bytes.
When a new sample would exceed either bound, the *oldest* samples are dropped and counted in
``overflow_dropped``. Oldest first, because the traffic is mostly periodic state and
observations, where the newest sample supersedes the old ones, while events lost this way are
retransmitted by the reliable layer; blocking instead would stall Zenoh's threads and, through
them, the whole session. Liveliness changes have their own bounded queue, so a data flood
cannot push a robot's death out of the inbox.

**Hostile input.** A payload above ``wire.codec.SIZE_MAX_BYTES`` is rejected in the callback,
before it is copied; anything ``decode`` rejects is dropped on the loop. Both count in
``decode_errors`` and are never raised. Zenoh itself refuses messages over
``RX_MESSAGE_MAX_BYTES``, which bounds what a peer can make this process reassemble.

**Publishing** never blocks the loop: publishers are declared once per (key, lane) and use
congestion control DROP (with a full transmit queue a put waits at most Zenoh's
``wait_before_drop``, 1 ms by default, then drops). Each message type travels in a lane with
its own Zenoh priority: role exchange (Event, Ack) above the body loop (Observation, Command)
above the periodic State broadcasts, which double as heartbeats, above a robot's trace
reports (Events on its ``.../trace`` key, `wire.team.TRACE_SUFFIX`; batched). Exchange messages are
also *express* (sent without waiting to fill a batch). As with ``MemoryBus``, a process's own
subscriptions receive what it publishes, unless the bus is opened with ``loopback=False``: a
robot's are (it drops its own messages anyway), so Zenoh does not hand each of its States and
Events back to it, for a thread wake-up and a decode to throw away.

**Configuration** (``make_config``): explicit endpoints, multicast scouting off unless asked,
gossip on so peers that each know one endpoint still find each other (a peer that others
should reach must listen; on one host ``tcp/127.0.0.1:0`` is enough). A peer whose connect
endpoint is not up yet keeps retrying in the background (every 0.1 s growing to 1 s), so start
order does not matter; a client waits up to ``connect_timeout_ms`` for a router and then fails.
A ``ZENOH_CONFIG`` json5 file overrides all of this: every key the file sets to something other
than Zenoh's default wins over ours. A secured team's process (``credentials``, made by
``wire.access``) adds TLS with mutual authentication as the only link protocol (or Zenoh's user
and password) and the team's access rules, which Zenoh enforces on the links it receives by.

**Blocking calls.** ``zenoh.open`` and ``Session.close`` run in daemon threads (not the
default executor, which ``asyncio.run`` joins at exit). ``close`` gives up after ``timeout_s``
(logged), so a wedged Zenoh cannot hang a process's shutdown; a session whose open finishes
after the opener was cancelled is closed, so none outlives its owner.
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import dataclasses
import enum
import json
import logging
import os
import re
import signal
import socket
import threading
import time
from collections.abc import AsyncIterator, Callable, Mapping, Sequence
from dataclasses import dataclass
from types import TracebackType
from typing import Any, Literal, Self, TypeVar, cast, get_args

import zenoh

from wire import acl_count
from wire.access import Credentials
from wire.body import Command, Observation
from wire.bus import Handler, Subscription
from wire.codec import SIZE_MAX_BYTES, DecodeError, WireMessage, decode, encode
from wire.messages import Ack, Event, State
from wire.team import TRACE_SUFFIX

log = logging.getLogger(__name__)
_T = TypeVar("_T")

Mode = Literal["peer", "client", "router"]
AliveHandler = Callable[[str, bool], None]

QUEUE_MAX = 10_000
QUEUE_BYTES_MAX = 32 * 1024 * 1024
ALIVE_QUEUE_MAX = 10_000
DRAIN_MAX = 1_000
CLOSE_TIMEOUT_S = 2.0
# A client's wait for its router. Docker compose starts the router and its clients together,
# and on a loaded host the router's Python took longer than 10 s to listen: two of four robots
# gave up while the others waited for them (`tests/test_docker.py`). As long as the world waits
# for its robots (`world.process`, 60 s), so a late router fails no one.
CONNECT_TIMEOUT_MS = 60_000
# Well above the codec's limit, so oversize payloads normally reach (and are counted by) us,
# while a hostile peer still cannot make Zenoh reassemble a gigabyte (its default).
RX_MESSAGE_MAX_BYTES = 16 * SIZE_MAX_BYTES
CONNECT_RETRY = {"period_init_ms": 100, "period_max_ms": 1000, "period_increase_factor": 2}


# Zenoh's runtime in a robot process (and a bare peer of the benchmark's floor, which stands in
# for one): one receiving worker thread rather than Zenoh's two. A robot's links carry a few
# small messages a tick; a second thread only adds wake-ups and a thread stack to every one of
# the team's processes (`rolecast bench team`, README). ZENOH_RUNTIME, when set, wins.
ROBOT_RUNTIME = "(rx: (worker_threads: 1))"


def robot_runtime(environ: dict[str, str] | None = None) -> None:
    """Ask for the robot's Zenoh runtime in this process (before its first session)."""
    (os.environ if environ is None else environ).setdefault("ZENOH_RUNTIME", ROBOT_RUNTIME)


class ZenohConfigError(ValueError):
    """A setting or config file that is not valid for Zenoh."""


class ZenohOpenError(RuntimeError):
    """A Zenoh session that could not open (endpoint in use, no router reachable, ...)."""


# --- settings and configuration ---------------------------------------------------------


@dataclass(frozen=True, slots=True)
class ZenohSettings:
    """How one process joins the Zenoh network.

    `connect_timeout_ms` is how long a client's open waits for a router (-1: forever); a peer
    never waits for its connect endpoints, it retries them in the background. `config_file`
    is a Zenoh json5 file whose settings override these. With `credentials` (a secured team,
    ``wire.access``) every link is mutually authenticated TLS, the only protocol allowed, and
    Zenoh's access control applies the team's rules; endpoints are then ``tls/...``.
    """

    mode: Mode = "peer"
    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = ()
    multicast_scouting: bool = False
    connect_timeout_ms: int = CONNECT_TIMEOUT_MS
    config_file: str | None = None
    credentials: Credentials | None = None

    def __post_init__(self) -> None:
        if self.mode not in get_args(Mode):
            raise ZenohConfigError(f"mode: {self.mode!r} is not one of peer, client, router")
        _check_endpoints("listen", self.listen)
        _check_endpoints("connect", self.connect)
        timeout = self.connect_timeout_ms
        if type(timeout) is not int or timeout < -1:
            raise ZenohConfigError(f"connect_timeout_ms: must be an int >= -1, got {timeout!r}")


def _check_endpoints(name: str, endpoints: tuple[str, ...]) -> None:
    if type(endpoints) is not tuple:
        raise ZenohConfigError(f"{name}: must be a tuple of endpoints")
    for endpoint in endpoints:
        if type(endpoint) is not str or not re.fullmatch(r"[a-z0-9-]+/\S+", endpoint):
            raise ZenohConfigError(f"{name}: {endpoint!r} is not an endpoint like tcp/HOST:PORT")


def settings_from_env(
    base: ZenohSettings = ZenohSettings(), environ: Mapping[str, str] | None = None
) -> ZenohSettings:
    """`base` with its config file taken from the ZENOH_CONFIG variable, when that is set."""
    path = (os.environ if environ is None else environ).get("ZENOH_CONFIG", "")
    return dataclasses.replace(base, config_file=path) if path else base


def _our_keys(settings: ZenohSettings) -> list[tuple[str, object]]:
    """The json5 keys make_config sets, with the reason for each."""
    return [
        ("mode", settings.mode),
        # Explicit endpoints only: Zenoh's default peer listener is every interface.
        ("listen/endpoints", list(settings.listen)),
        ("listen/exit_on_failure", True),  # an endpoint we cannot bind is a user error: fail now
        ("connect/endpoints", list(settings.connect)),
        ("connect/timeout_ms", settings.connect_timeout_ms),
        ("connect/exit_on_failure", False),  # keep retrying: start order must not matter
        ("connect/retry", CONNECT_RETRY),  # a late listener is found within about a second
        ("scouting/multicast/enabled", settings.multicast_scouting),
        ("scouting/gossip/enabled", True),  # peers learn each other's endpoints through any one
        ("transport/unicast/qos/enabled", True),  # per-priority queues: the lanes depend on it
        ("transport/link/rx/max_message_size", RX_MESSAGE_MAX_BYTES),
        *_secure_keys(settings.credentials),
    ]


def _secure_keys(credentials: Credentials | None) -> list[tuple[str, object]]:
    """The keys of a secured team's process: mTLS on every link and TLS only (or a user and
    password), and the team's rules where this process enforces them."""
    if credentials is None:
        return []
    keys: list[tuple[str, object]] = [("transport/auth/usrpwd", credentials.usrpwd())]
    if credentials.auth == "tls":
        keys = [
            ("transport/link/tls", credentials.tls()),
            ("transport/link/protocols", ["tls"]),  # no plain link, whatever an endpoint says
        ]
    if credentials.access_control is not None:
        keys.append(("access_control", json.loads(credentials.access_control)))
    return keys


def secure_endpoints(settings: ZenohSettings, credentials: Credentials) -> ZenohSettings:
    """`settings` with `credentials`; with TLS, every ``tcp/`` endpoint as the ``tls/`` one on
    the same host and port (the only protocol a secured team's link may use then)."""

    def tls(endpoints: tuple[str, ...]) -> tuple[str, ...]:
        if credentials.auth != "tls":
            return endpoints
        return tuple(re.sub(r"^tcp/", "tls/", e) for e in endpoints)

    return dataclasses.replace(
        settings,
        listen=tls(settings.listen),
        connect=tls(settings.connect),
        credentials=credentials,
    )


def make_config(settings: ZenohSettings) -> zenoh.Config:
    """Build the Zenoh config for settings; keys the config file sets win over ours."""
    pristine = zenoh.Config()
    config = _load_file(settings.config_file) if settings.config_file else zenoh.Config()
    for key, value in _our_keys(settings):
        # A file key left at Zenoh's default is indistinguishable from an unset one; ours wins.
        if settings.config_file and config.get_json(key) != pristine.get_json(key):
            continue
        try:
            config.insert_json5(key, json.dumps(value))
        except zenoh.ZError as exc:
            raise ZenohConfigError(f"{key}: {_zenoh_reason(exc)}") from None
    return config


def _load_file(path: str) -> zenoh.Config:
    try:
        return zenoh.Config.from_file(path)
    except zenoh.ZError as exc:
        raise ZenohConfigError(f"zenoh config {path}: {_zenoh_reason(exc)}") from None


def _zenoh_reason(exc: BaseException) -> str:
    """The message of a ZError without the Rust source location Zenoh appends."""
    return re.sub(r"\s+at \S+\.rs:\d+\.?\s*$", "", str(exc)) or type(exc).__name__


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port that was free on host a moment ago (for tests and the launcher)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind((host, 0))
        port: int = sock.getsockname()[1]
        return port


# --- lanes: message type -> Zenoh priority ----------------------------------------------


class Lane(enum.Enum):
    """A class of traffic with its own Zenoh priority."""

    PERIODIC = "periodic"  # State broadcasts, which double as heartbeats
    BODY = "body"  # Observation and Command, the world <-> robot control loop
    EXCHANGE = "exchange"  # Event and Ack: role exchange, allocation, commitments
    REPORT = "report"  # a robot's trace reports to the world (``rc/<team>/robot/<id>/trace``)


LANE_OF: dict[type, Lane] = {
    State: Lane.PERIODIC,
    Observation: Lane.BODY,
    Command: Lane.BODY,
    Event: Lane.EXCHANGE,
    Ack: Lane.EXCHANGE,
}
_PRIORITY: dict[Lane, zenoh.Priority] = {
    Lane.PERIODIC: zenoh.Priority.DATA,
    Lane.BODY: zenoh.Priority.INTERACTIVE_LOW,
    Lane.EXCHANGE: zenoh.Priority.INTERACTIVE_HIGH,
    Lane.REPORT: zenoh.Priority.DATA_LOW,
}
# Reports are Events, but bulk: a step can make several and the end of a run resends dozens at
# once. In the exchange lane each went express, a batch of its own, into a transmit queue one
# batch deep: a burst on a slow link (a 20-robot team in docker compose) lost hundreds per
# robot, and so did the resends. In their own lane they are batched, below the control loop.


# --- counters ---------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class BusStats:
    """A snapshot of a ZenohBus's counters."""

    received: int  # data samples handed over by Zenoh
    decoded: int  # ... that decoded and reached a handler
    decode_errors: int  # ... dropped as malformed or oversize
    overflow_dropped: int  # ... dropped, oldest first, because the inbox was full
    published: int
    publish_errors: int
    handler_errors: int  # handlers that raised (logged, the batch goes on)
    alive_changes: int  # liveliness changes delivered
    wakeups: int  # times a Zenoh thread woke the loop
    # wake=False samples delivered in front of a waking one in the same pass: work that one
    # (a robot's observation, say) waited behind
    ahead_of_wake: int = 0
    acl_denied: int = 0  # messages Zenoh's access control dropped in this process


# --- the inbox between Zenoh threads and the loop ---------------------------------------

_Item = tuple["_Subscription", str, Any, float]  # ..., the wall clock at arrival


class _Inbox:
    """Bounded, drop-oldest queues filled by Zenoh threads and drained on the loop."""

    def __init__(self, loop: asyncio.AbstractEventLoop, queue_max: int, bytes_max: int) -> None:
        self._loop = loop
        self._queue_max = queue_max
        self._bytes_max = bytes_max
        self._lock = threading.Lock()
        self._data: collections.deque[_Item] = collections.deque()
        self._alive: collections.deque[_Item] = collections.deque(maxlen=ALIVE_QUEUE_MAX)
        self._bytes = 0
        self._scheduled = False
        self.drain: Callable[[], None] = lambda: None
        self.received = self.oversize = self.overflow_dropped = self.wakeups = 0
        self.ahead_of_wake = 0

    def push_data(self, sub: _Subscription, key: str, payload: bytes, wake: bool) -> None:
        """Queue one sample (Zenoh thread); wake the loop for it only if `wake`."""
        arrived_s = time.time()
        with self._lock:
            self.received += 1
            self._data.append((sub, key, payload, arrived_s))
            self._bytes += len(payload)
            while len(self._data) > self._queue_max or self._bytes > self._bytes_max:
                self._bytes -= len(self._data.popleft()[2])
                self.overflow_dropped += 1
            wake = wake and self._mark_scheduled()
        if wake:
            self._wake()

    def reject_oversize(self) -> None:
        """Count a payload refused before copying (Zenoh thread)."""
        with self._lock:
            self.received += 1
            self.oversize += 1

    def push_alive(self, sub: _Subscription, key: str, alive: bool) -> None:
        """Queue one liveliness change (Zenoh thread)."""
        with self._lock:
            self._alive.append((sub, key, alive, time.time()))
            wake = self._mark_scheduled()
        if wake:
            self._wake()

    def _mark_scheduled(self) -> bool:
        # Caller holds the lock. Only the first item of a batch wakes the loop.
        if self._scheduled:
            return False
        self._scheduled = True
        self.wakeups += 1
        return True

    def _wake(self) -> None:
        with contextlib.suppress(RuntimeError):  # a closed loop: the bus has gone with it
            self._loop.call_soon_threadsafe(self.drain)

    def counts(self) -> tuple[int, int, int, int]:
        """(received, oversize, overflow_dropped, wakeups), read together."""
        with self._lock:
            return self.received, self.oversize, self.overflow_dropped, self.wakeups

    def take(self, limit: int) -> tuple[list[_Item], bool]:
        """Up to `limit` samples plus every liveliness change, and whether more remain (loop)."""
        with self._lock:
            batch = [self._data.popleft() for _ in range(min(limit, len(self._data)))]
            self._bytes -= sum(len(item[2]) for item in batch)
            self.ahead_of_wake += _ahead_of_wake(batch)
            batch.extend(self._alive)
            self._alive.clear()
            more = bool(self._data)
            self._scheduled = more  # cleared under the lock, so no wake-up is ever lost
            return batch, more


# --- subscriptions and tokens -----------------------------------------------------------


def _undeclare(entity: Any) -> None:
    # zenoh's stubs leave undeclare() unannotated; calling through Any keeps mypy strict happy.
    entity.undeclare()


class _Subscription:
    """A Zenoh subscriber and what the loop does with each thing it receives."""

    __slots__ = ("closed", "deliver", "entity", "wakes")

    def __init__(self, deliver: Callable[[str, Any], None], *, wakes: bool = True) -> None:
        self.deliver = deliver
        self.wakes = wakes  # its samples wake the loop (``subscribe(..., wake=...)``)
        self.closed = False
        self.entity: Any = None

    def close(self) -> None:
        """Stop delivery; closing twice is harmless."""
        if not self.closed:
            self.closed = True
            _undeclare(self.entity)


class _Token:
    """A declared liveliness token; close() withdraws it."""

    __slots__ = ("closed", "entity", "owner")

    def __init__(self, entity: zenoh.LivelinessToken, owner: set[_Token]) -> None:
        self.entity = entity
        self.owner = owner
        self.closed = False

    def close(self) -> None:
        """Withdraw the token; peers see the key go dead."""
        if not self.closed:
            self.closed = True
            self.owner.discard(self)
            _undeclare(self.entity)


# --- blocking Zenoh calls off the loop thread -------------------------------------------


def _in_daemon_thread(
    work: Callable[[], _T], name: str, orphan: Callable[[_T], None] | None = None
) -> asyncio.Future[_T]:
    """Start blocking work in a daemon thread; the future settles on the calling loop.

    A daemon thread rather than asyncio.to_thread: asyncio.run waits for executor threads
    at exit, so a Zenoh call that hangs would hang the process. A thread cannot be stopped,
    so if nobody awaits the result any more (cancelled, or the loop has gone), `orphan`
    disposes of it.
    """
    loop = asyncio.get_running_loop()
    done: asyncio.Future[_T] = loop.create_future()

    def settle(result: _T | None, error: BaseException | None) -> None:
        if done.cancelled():
            if error is None and orphan is not None:
                orphan(cast(_T, result))
        elif error is None:
            done.set_result(cast(_T, result))
        else:
            done.set_exception(error)

    def run() -> None:
        result: _T | None = None
        error: BaseException | None = None
        try:
            result = work()
        except BaseException as exc:  # reported to the awaiting side, not lost in a thread
            error = exc
        try:
            loop.call_soon_threadsafe(settle, result, error)
        except RuntimeError:  # the loop is closed
            if error is None and orphan is not None:
                orphan(cast(_T, result))

    threading.Thread(target=run, name=name, daemon=True).start()
    return done


async def _open_session(settings: ZenohSettings) -> zenoh.Session:
    config = make_config(settings)
    if settings.credentials is not None and settings.credentials.access_control is not None:
        acl_count.start(zenoh.init_log_from_env_or)  # before the session: its first links
    return await _in_daemon_thread(
        lambda: _open_blocking(config, settings), "zenoh-open", orphan=_close_orphan
    )


def _open_blocking(config: zenoh.Config, settings: ZenohSettings) -> zenoh.Session:
    try:
        return zenoh.open(config)
    except zenoh.ZError as exc:
        where = f"listen {list(settings.listen)}, connect {list(settings.connect)}"
        reason = _zenoh_reason(exc)
        raise ZenohOpenError(f"zenoh {settings.mode} could not open ({where}): {reason}") from None


def _close_orphan(session: zenoh.Session) -> None:
    """Close a session that finished opening after its opener gave up."""
    closing: Any = session
    threading.Thread(target=closing.close, name="zenoh-close", daemon=True).start()


async def _bounded_in_thread(work: Callable[[], None], timeout_s: float, name: str) -> bool:
    """Run blocking work in a daemon thread; True if it finished within timeout_s."""
    try:
        await asyncio.wait_for(_in_daemon_thread(work, name), timeout_s)
    except TimeoutError:
        log.warning("%s did not finish within %.1f s; giving up on it", name, timeout_s)
        return False
    return True


# --- the bus ----------------------------------------------------------------------------


class ZenohBus:
    """A wire.bus.Bus over a Zenoh session; use from one asyncio loop's thread only."""

    def __init__(
        self,
        session: zenoh.Session,
        loop: asyncio.AbstractEventLoop,
        *,
        queue_max: int = QUEUE_MAX,
        queue_bytes_max: int = QUEUE_BYTES_MAX,
        loopback: bool = True,
    ) -> None:
        self._session = session
        self._loop = loop
        self._destination = zenoh.Locality.ANY if loopback else zenoh.Locality.REMOTE
        self._inbox = _Inbox(loop, queue_max, queue_bytes_max)
        self._inbox.drain = self._drain
        self._publishers: dict[tuple[str, Lane], zenoh.Publisher] = {}
        self._tokens: set[_Token] = set()
        self._closed = False
        self._decoded = self._decode_errors = self._handler_errors = self._alive_changes = 0
        self._published = self._publish_errors = 0
        # When the sample being delivered reached this process (wall clock, set by the drain).
        self.arrival_wall_s = 0.0
        self._draining = False

    @classmethod
    async def open(
        cls,
        settings: ZenohSettings,
        *,
        queue_max: int = QUEUE_MAX,
        queue_bytes_max: int = QUEUE_BYTES_MAX,
        loopback: bool = True,
    ) -> ZenohBus:
        """Open a session (off the loop thread); raise ZenohOpenError or ZenohConfigError."""
        if queue_max < 1 or queue_bytes_max < SIZE_MAX_BYTES:
            raise ValueError("queue_max must be >= 1 and queue_bytes_max >= SIZE_MAX_BYTES")
        session = await _open_session(settings)
        loop = asyncio.get_running_loop()
        return cls(
            session, loop, queue_max=queue_max, queue_bytes_max=queue_bytes_max, loopback=loopback
        )

    async def __aenter__(self) -> Self:
        return self

    async def __aexit__(
        self, kind: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        await self.close()

    @property
    def closed(self) -> bool:
        """True once close() has been called."""
        return self._closed

    @property
    def stats(self) -> BusStats:
        """A consistent snapshot of the counters."""
        received, oversize, overflow, wakeups = self._inbox.counts()
        return BusStats(
            received=received,
            decoded=self._decoded,
            decode_errors=self._decode_errors + oversize,
            overflow_dropped=overflow,
            published=self._published,
            publish_errors=self._publish_errors,
            handler_errors=self._handler_errors,
            alive_changes=self._alive_changes,
            wakeups=wakeups,
            ahead_of_wake=self._inbox.ahead_of_wake,
            acl_denied=acl_count.denied(),
        )

    # publishing

    def publish(self, key: str, msg: Any) -> None:
        """Encode msg and send it on key in its type's lane; EncodeError for a bad message."""
        lane = LANE_OF.get(type(msg), Lane.PERIODIC)
        if key.endswith(TRACE_SUFFIX):  # reports are Events, but bulk
            lane = Lane.REPORT
        self.publish_bytes(key, encode(msg), lane=lane)

    def publish_bytes(self, key: str, payload: bytes, *, lane: Lane = Lane.PERIODIC) -> None:
        """Send raw bytes on key; network failures are counted, never raised."""
        if self._closed:
            self._publish_errors += 1
            return
        publisher = self._publishers.get((key, lane)) or self._declare_publisher(key, lane)
        try:
            publisher.put(payload)
        except zenoh.ZError as exc:
            self._publish_errors += 1
            log.debug("publish on %s failed: %s", key, _zenoh_reason(exc))
            return
        self._published += 1

    def _declare_publisher(self, key: str, lane: Lane) -> zenoh.Publisher:
        try:
            publisher = self._session.declare_publisher(
                key,
                congestion_control=zenoh.CongestionControl.DROP,
                priority=_PRIORITY[lane],
                express=lane is Lane.EXCHANGE,
                allowed_destination=self._destination,
            )
        except zenoh.ZError as exc:
            raise ValueError(f"cannot publish on {key!r}: {_zenoh_reason(exc)}") from None
        self._publishers[(key, lane)] = publisher
        return publisher

    # subscribing

    def subscribe(self, key_expr: str, handler: Handler, *, wake: bool = True) -> Subscription:
        """Call handler(key, msg) on the loop thread for each valid message on key_expr.

        With ``wake=False`` a sample does not wake the loop: it waits in the inbox, in
        arrival order, until a sample that does wake it (for messages that are only consumed
        at the next step anyway, such as a robot's peer traffic before its next observation).
        """
        sub = _Subscription(self._decoding(handler), wakes=wake)
        inbox = self._inbox

        def on_sample(sample: zenoh.Sample) -> None:  # Zenoh thread: hand over and return
            payload = sample.payload
            if len(payload) > SIZE_MAX_BYTES:
                inbox.reject_oversize()
                return
            inbox.push_data(sub, str(sample.key_expr), payload.to_bytes(), wake)

        sub.entity = self._declare(lambda: self._session.declare_subscriber(key_expr, on_sample))
        return sub

    def _decoding(self, handler: Handler) -> Callable[[str, Any], None]:
        def deliver(key: str, payload: bytes) -> None:
            try:
                msg: WireMessage = decode(payload)
            except DecodeError as exc:
                self._decode_errors += 1
                log.debug("dropped a malformed message on %s: %s", key, exc)
                return
            self._decoded += 1
            handler(key, msg)

        return deliver

    # liveliness

    def declare_alive(self, key: str) -> Subscription:
        """Declare a liveliness token on key, alive until its close() or the bus's."""
        entity = self._declare(lambda: self._session.liveliness().declare_token(key))
        # Held here because Zenoh withdraws a token that is garbage-collected: a caller who
        # drops the handle must not silently declare itself dead.
        token = _Token(entity, self._tokens)
        self._tokens.add(token)
        return token

    def watch_alive(self, key_expr: str, on_change: AliveHandler) -> Subscription:
        """Call on_change(key, alive) on the loop thread as tokens on key_expr come and go.

        Tokens that already exist are reported (alive) soon after the call.
        """
        sub = _Subscription(self._counting(on_change))
        inbox = self._inbox

        def on_sample(sample: zenoh.Sample) -> None:  # Zenoh thread
            inbox.push_alive(sub, str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT)

        liveliness = self._session.liveliness()
        sub.entity = self._declare(
            lambda: liveliness.declare_subscriber(key_expr, on_sample, history=True)
        )
        return sub

    def _counting(self, on_change: AliveHandler) -> Callable[[str, Any], None]:
        def deliver(key: str, alive: bool) -> None:
            self._alive_changes += 1
            on_change(key, alive)

        return deliver

    def _declare(self, declare: Callable[[], Any]) -> Any:
        if self._closed:
            raise RuntimeError("the bus is closed")
        try:
            return declare()
        except zenoh.ZError as exc:
            raise ValueError(f"zenoh rejected the declaration: {_zenoh_reason(exc)}") from None

    # the loop side

    def flush(self) -> None:
        """Deliver now, on the loop thread, everything queued (what ``wake=False``
        subscriptions left waiting included); nothing when called from a handler (the drain
        under way goes on in order)."""
        if not self._closed and not self._draining:
            self._drain()

    def _drain(self) -> None:
        self._draining = True
        try:
            self._deliver_batch()
        finally:
            self._draining = False

    def _deliver_batch(self) -> None:
        batch, more = self._inbox.take(DRAIN_MAX)
        for sub, key, value, arrived_s in batch:
            if self._closed or sub.closed:
                continue
            self.arrival_wall_s = arrived_s
            try:
                sub.deliver(key, value)
            except Exception:  # one faulty handler must not lose the rest of the batch
                self._handler_errors += 1
                log.exception("handler for %s raised", key)
        if more and not self._closed:
            self._loop.call_soon(self._drain)

    # closing

    async def close(self, timeout_s: float = CLOSE_TIMEOUT_S) -> bool:
        """Close the session in a thread; False (and a log line) if it took over timeout_s."""
        if self._closed:
            return True
        self._closed = True
        session: Any = self._session
        entities: list[object] = [*self._publishers.values(), *self._tokens]
        self._publishers, self._tokens = {}, set()

        def close_all() -> None:
            session.close()
            entities.clear()  # dropped here, after the session, not on the loop thread

        return await _bounded_in_thread(close_all, timeout_s, "zenoh-close")


def _ahead_of_wake(batch: list[_Item]) -> int:
    """How many samples of wake=False subscriptions come before the last waking one."""
    last = 0
    for i, item in enumerate(batch):
        if item[0].wakes:
            last = i
    return sum(1 for item in batch[:last] if not item[0].wakes)


# --- the router -------------------------------------------------------------------------


class ZenohRouter:
    """A Zenoh router running in this process (what ``rolecast router`` serves)."""

    def __init__(self, session: zenoh.Session, settings: ZenohSettings) -> None:
        self._session = session
        self.settings = settings
        self._closed = False

    async def __aenter__(self) -> Self:
        return self

    async def __aexit__(
        self, kind: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        await self.close()

    def put(self, key: str, msg: Any) -> None:
        """Publish one message from the router itself (a failure is not raised: what it said
        is said again, and more, by the next)."""
        with contextlib.suppress(zenoh.ZError):
            self._session.put(key, encode(msg))

    async def close(self, timeout_s: float = CLOSE_TIMEOUT_S) -> bool:
        """Stop routing; False (and a log line) if closing took over timeout_s."""
        if self._closed:
            return True
        self._closed = True
        session: Any = self._session
        return await _bounded_in_thread(session.close, timeout_s, "zenoh-router-close")


STOP_SIGNALS = (signal.SIGTERM, signal.SIGINT)
StopOn = Callable[[Callable[[], None]], None]


@contextlib.asynccontextmanager
async def process_bus(
    settings: ZenohSettings, open_timeout_s: float, *, loopback: bool = True
) -> AsyncIterator[tuple[ZenohBus, StopOn]]:
    """A process shell's bus (``loopback`` as ``ZenohBus``'s), and how to have SIGTERM/SIGINT
    call its stop().

    At the end the signal handlers from before come back (asyncio would leave the default ones
    behind; a recording's flush, say, must still run on a signal while the bus closes), then the
    bus closes, bounded.
    """
    bus = await asyncio.wait_for(ZenohBus.open(settings, loopback=loopback), open_timeout_s)
    loop = asyncio.get_running_loop()
    before = {sig: signal.getsignal(sig) for sig in STOP_SIGNALS}

    def stop_on(stop: Callable[[], None]) -> None:
        for sig in STOP_SIGNALS:
            loop.add_signal_handler(sig, stop)

    try:
        yield bus, stop_on
    finally:
        for sig, handler in before.items():
            with contextlib.suppress(ValueError, RuntimeError):
                loop.remove_signal_handler(sig)
                if handler is not None:
                    signal.signal(sig, handler)
        await bus.close()


async def run_router(
    listen: Sequence[str],
    *,
    connect: Sequence[str] = (),
    config_file: str | None = None,
    credentials: Credentials | None = None,
) -> ZenohRouter:
    """Start a router listening on `listen` (and meshing with routers at `connect`); with
    `credentials`, a secured team's router (TLS endpoints, the team's rules)."""
    settings = ZenohSettings(
        mode="router", listen=tuple(listen), connect=tuple(connect), config_file=config_file
    )
    if credentials is not None:
        settings = secure_endpoints(settings, credentials)
    return ZenohRouter(await _open_session(settings), settings)
