"""wire.zenoh_bus over real Zenoh sessions on 127.0.0.1, free ports, multicast scouting off.

Every wait is bounded by asyncio.wait_for and every session is closed by the `net` fixture,
whatever the test does. Messages are re-sent until they arrive where a test needs the link up
first: a fresh session learns its peers' subscriptions a few milliseconds after it opens.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import re
import socket
import subprocess
import sys
import threading
import time
from collections.abc import AsyncIterator, Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import msgpack
import pytest
import pytest_asyncio

from wire.bus import alive_key, event_key, state_key
from wire.codec import SIZE_MAX_BYTES
from wire.messages import BROADCAST, Event, State
from wire.zenoh_bus import (
    ROBOT_RUNTIME,
    ZenohBus,
    ZenohConfigError,
    ZenohOpenError,
    ZenohRouter,
    ZenohSettings,
    free_port,
    make_config,
    robot_runtime,
    run_router,
    settings_from_env,
)

TEAM = "t"
REPO = Path(__file__).resolve().parent.parent
OPEN_TIMEOUT_S = 10.0
WAIT_S = 5.0


def endpoint(port: int) -> str:
    return f"tcp/127.0.0.1:{port}"


def state(seq: int, sender: int = 1) -> State:
    return State(sender=sender, seq=seq, t_s=0.1 * seq, role="Lead", pose=(1.0, 2.0, 0.5))


@dataclass
class Net:
    """Opens buses and routers, and remembers them so the fixture can close them all."""

    opened: list[ZenohBus | ZenohRouter] = field(default_factory=list)

    async def bus(self, settings: ZenohSettings, **kwargs: Any) -> ZenohBus:
        bus = await asyncio.wait_for(ZenohBus.open(settings, **kwargs), OPEN_TIMEOUT_S)
        self.opened.append(bus)
        return bus

    async def router(self, listen: list[str]) -> ZenohRouter:
        router = await asyncio.wait_for(run_router(listen), OPEN_TIMEOUT_S)
        self.opened.append(router)
        return router

    async def pair(self, **kwargs: Any) -> tuple[ZenohBus, ZenohBus]:
        """A listening peer (given kwargs) and a peer connected to it."""
        ep = endpoint(free_port())
        listener = await self.bus(ZenohSettings(listen=(ep,)), **kwargs)
        connector = await self.bus(ZenohSettings(connect=(ep,)))
        return listener, connector


@pytest_asyncio.fixture
async def net() -> AsyncIterator[Net]:
    net = Net()
    try:
        yield net
    finally:
        errors: list[BaseException] = []
        for opened in reversed(net.opened):
            try:
                await opened.close()
            except Exception as exc:  # close the rest first, then report
                errors.append(exc)
        if errors:
            raise errors[0]


async def until(
    done: Callable[[], bool], *, poke: Callable[[], None] | None = None, timeout_s: float = WAIT_S
) -> None:
    """Wait (bounded) until done(), calling poke (say, a re-send) every 20 ms meanwhile."""

    async def poll() -> None:
        while not done():
            if poke is not None:
                poke()
            await asyncio.sleep(0.02)

    await asyncio.wait_for(poll(), timeout_s)


async def warm_up(sender: ZenohBus, key: str, got: list[Any]) -> None:
    """Re-send on key until got fills (the subscription is known to sender), then empty got.

    A publisher sends only to subscriptions it has heard of, so a message published right
    after a remote subscribe may go nowhere.
    """
    await until(lambda: bool(got), poke=lambda: sender.publish(key, state(0, sender=0)))
    await asyncio.sleep(0.2)  # let the stragglers land
    got.clear()


# --- exchange ---------------------------------------------------------------------------


@pytest.mark.asyncio
@pytest.mark.parametrize("loopback", [True, False])
async def test_own_messages_come_back_unless_the_bus_says_no_loopback(
    net: Net, loopback: bool
) -> None:
    a, b = await net.pair(loopback=loopback)
    key = f"rc/{TEAM}/robot/1/state"
    at_a: list[Any] = []
    at_b: list[Any] = []
    a.subscribe(key, lambda _key, msg: at_a.append(msg))
    b.subscribe(key, lambda _key, msg: at_b.append(msg))
    await until(lambda: bool(at_b), poke=lambda: a.publish(key, state(0)))  # b is known to a
    a.publish(key, state(5))
    await until(lambda: state(5) in at_b)
    await asyncio.sleep(0.2)  # time enough for a's own copy, if it comes
    assert (state(5) in at_a) is loopback
    assert a.stats.published >= 2


@pytest.mark.asyncio
async def test_two_peers_exchange_state_and_event_on_the_loop_thread(net: Net) -> None:
    a, b = await net.pair()
    loop_thread = threading.get_ident()
    got: list[tuple[str, object, int]] = []

    def handler(key: str, msg: object) -> None:
        got.append((key, msg, threading.get_ident()))

    a.subscribe(f"rc/{TEAM}/robot/*/state", handler)
    a.subscribe(f"rc/{TEAM}/robot/*/event", handler)
    sent_state = state(7, sender=2)
    sent_event = Event(sender=2, seq=8, t_s=0.8, dest=BROADCAST, name="offer", term=3)

    def send() -> None:
        b.publish(state_key(TEAM, 2), sent_state)
        b.publish(event_key(TEAM, 2), sent_event)

    await until(lambda: {type(m) for _, m, _ in got} == {State, Event}, poke=send)
    assert (state_key(TEAM, 2), sent_state, loop_thread) in got
    assert (event_key(TEAM, 2), sent_event, loop_thread) in got
    assert a.stats.decode_errors == 0
    assert b.stats.published >= 2


# The burst comes from another process, as in team mode, so the receiver's Zenoh threads and
# loop do not share a GIL with the sender. It re-sends a warm-up message until told to burst,
# bursts, and leaves on the next line or at EOF; wait_for bounds its life if the test dies.
# Its transmit queue is raised through ZENOH_CONFIG: with Zenoh's default (two batches per
# priority) and a CPU starved by other work, congestion control DROP sheds half of such a
# burst at the sender, which is correct but is not what this test measures.
SENDER_CONFIG = "{ transport: { link: { tx: { queue: { size: { data: 16 } } } } } }"
BURST_SENDER = """
import asyncio, sys
from wire.codec import encode
from wire.messages import State
from wire.zenoh_bus import ZenohBus, ZenohSettings, settings_from_env

async def main(endpoint, key, count):
    bus = await ZenohBus.open(settings_from_env(ZenohSettings(connect=(endpoint,))))
    try:
        loop = asyncio.get_running_loop()
        told = loop.run_in_executor(None, sys.stdin.readline)
        while not told.done():
            bus.publish(key, State(sender=0, seq=0, t_s=0.0, role="Warmup"))
            await asyncio.sleep(0.02)
        # Encoded up front, so the burst is as fast as the sender's Zenoh can take it.
        states = [State(sender=1, seq=seq, t_s=0.1 * seq, role="Lead") for seq in range(count)]
        for payload in [encode(msg) for msg in states]:
            bus.publish_bytes(key, payload)
        await loop.run_in_executor(None, sys.stdin.readline)
    finally:
        await bus.close()

asyncio.run(asyncio.wait_for(main(sys.argv[1], sys.argv[2], int(sys.argv[3])), 20))
"""


@pytest.mark.asyncio
async def test_a_burst_wakes_the_loop_far_fewer_times_than_messages(
    net: Net, tmp_path: Path
) -> None:
    ep = endpoint(free_port())
    config = tmp_path / "sender.json5"
    config.write_text(SENDER_CONFIG)
    a = await net.bus(ZenohSettings(listen=(ep,)))
    got: list[int] = []
    warm: list[int] = []
    # Sender 0 warms up, sender 1 bursts; a warm-up may still land after the burst starts.
    a.subscribe(
        state_key(TEAM, "*"), lambda key, msg: (got if msg.sender else warm).append(msg.seq)
    )
    count = 2000
    env = {**os.environ, "PYTHONPATH": str(REPO), "ZENOH_CONFIG": str(config)}
    args = ("-c", BURST_SENDER, ep, state_key(TEAM, 1), str(count))
    sender = await asyncio.create_subprocess_exec(
        sys.executable, *args, stdin=asyncio.subprocess.PIPE, env=env
    )
    assert sender.stdin is not None
    try:
        await until(lambda: bool(warm), timeout_s=OPEN_TIMEOUT_S)
        before = a.stats
        sender.stdin.write(b"burst\n")
        await sender.stdin.drain()
        # The loop is kept busy (as by a long step) while the burst lands, so what is counted
        # is the mechanism, not how often a loaded machine lets the loop drain mid-burst: the
        # first sample schedules one drain and the others join its batch. (Measured free, the
        # loop drains mid-burst 0.001-0.4 times a message, depending on the machine's load.)
        deadline = time.monotonic() + WAIT_S
        while a.stats.received - before.received < count and time.monotonic() < deadline:
            time.sleep(0.005)  # blocking the loop is the point
        with contextlib.suppress(TimeoutError):  # a shortfall is reported by the assert below
            await until(lambda: len(got) >= count)
        wakeups = a.stats.wakeups - before.wakeups
        print(f"burst: {count} messages, {wakeups} wake-ups")
        assert got == list(range(count)), f"{len(got)} of {count} arrived, {a.stats}"
        # One for the burst's batch, at most one more for a warm-up drained just before the
        # loop was blocked. One wake-up per message would be 2000.
        assert wakeups <= 2
        sender.stdin.close()
        assert await asyncio.wait_for(sender.wait(), WAIT_S) == 0
    finally:
        if sender.returncode is None:
            sender.kill()
            await sender.wait()


@pytest.mark.asyncio
async def test_a_lazy_subscription_waits_for_a_waking_sample_in_arrival_order(net: Net) -> None:
    a, b = await net.pair()
    got: list[tuple[str, int, float]] = []
    lazy_key, waking_key = state_key(TEAM, 1), event_key(TEAM, 1)

    def on(kind: str) -> Callable[[str, Any], None]:
        return lambda key, msg: got.append((kind, msg.seq, a.arrival_wall_s))

    a.subscribe(lazy_key, on("lazy"), wake=False)
    a.subscribe(waking_key, on("wake"))

    def both() -> None:  # the waking one delivers the lazy one too
        b.publish(lazy_key, state(0))
        b.publish(waking_key, Event(1, 0, 0.0, BROADCAST, "go"))

    await until(lambda: {"lazy", "wake"} <= {kind for kind, _, _ in got}, poke=both)
    await asyncio.sleep(0.2)  # let the stragglers land
    got.clear()
    sent_s = time.time()
    for seq in (1, 2, 3):
        b.publish(lazy_key, state(seq))
    await asyncio.sleep(0.3)
    # Arrived (surely, after 0.3 s on loopback), but nothing woke the loop for them.
    assert [seq for _, seq, _ in got if seq] == []  # (a warm-up straggler has seq 0)
    b.publish(waking_key, Event(1, 9, 0.0, BROADCAST, "go"))
    await until(lambda: any(seq == 9 for _, seq, _ in got))
    got = [item for item in got if item[1]]
    order = [(kind, seq) for kind, seq, _ in got]
    assert order == [("lazy", 1), ("lazy", 2), ("lazy", 3), ("wake", 9)]
    stamps = [t for _, _, t in got]
    assert stamps == sorted(stamps) and sent_s <= stamps[0]
    assert stamps[3] - stamps[2] >= 0.25  # each stamped on arrival, not on delivery


# --- hostile input and overflow ---------------------------------------------------------


@pytest.mark.asyncio
async def test_malformed_and_oversize_payloads_are_dropped_and_counted(net: Net) -> None:
    a, b = await net.pair()
    got: list[object] = []
    a.subscribe(state_key(TEAM, "*"), lambda key, msg: got.append(msg))
    await warm_up(b, state_key(TEAM, 1), got)
    key = state_key(TEAM, 1)
    bad = [
        b"\xc1 not msgpack",
        msgpack.packb(["no-such-type", 1, 2, 3]),
        b"\x90" * (SIZE_MAX_BYTES + 1),
    ]
    for payload in bad:
        # Re-sent until it arrives: a payload may fill the sender's queue for a moment, and
        # congestion control DROP then drops rather than waits, as it should.
        errors = a.stats.decode_errors

        def resend(payload: bytes = payload) -> None:
            b.publish_bytes(key, payload)

        resend()
        await until(lambda errors=errors: a.stats.decode_errors > errors, poke=resend)
    before = a.stats
    await until(lambda: bool(got), poke=lambda: b.publish(key, state(1)))
    after = a.stats
    assert got and all(msg == state(1) for msg in got)
    assert after.decoded - before.decoded == len(got)
    # Every frame that arrived was either decoded or counted as an error, none handed on.
    assert after.decoded + after.decode_errors == after.received
    assert after.handler_errors == 0


@pytest.mark.asyncio
async def test_overflow_drops_the_oldest_and_counts_them(net: Net) -> None:
    a, b = await net.pair(queue_max=100)
    got: list[int] = []
    a.subscribe(state_key(TEAM, "*"), lambda key, msg: got.append(msg.seq))
    await warm_up(b, state_key(TEAM, 1), got)
    before = a.stats
    for seq in range(500):
        b.publish(state_key(TEAM, 1), state(seq))
    # Hold the loop thread (bounded) so nothing drains while all 500 arrive.
    deadline = time.monotonic() + WAIT_S
    while a.stats.received - before.received < 500 and time.monotonic() < deadline:
        time.sleep(0.005)
    await until(lambda: len(got) >= 100)
    await asyncio.sleep(0.1)
    assert got == list(range(400, 500))
    assert a.stats.overflow_dropped - before.overflow_dropped == 400


# --- liveliness -------------------------------------------------------------------------


@pytest.mark.asyncio
async def test_liveliness_late_joiner_sees_tokens_and_sees_them_die(net: Net) -> None:
    a, b = await net.pair()
    a.declare_alive(alive_key(TEAM, 1))
    token_2 = a.declare_alive(alive_key(TEAM, 2))
    alive: dict[str, bool] = {}
    loop_thread = threading.get_ident()

    def on_change(key: str, is_alive: bool) -> None:
        assert threading.get_ident() == loop_thread
        alive[key] = is_alive

    b.watch_alive(alive_key(TEAM, "*"), on_change)
    both = {alive_key(TEAM, 1): True, alive_key(TEAM, 2): True}
    await until(lambda: alive == both)  # declared before b watched: history reports them

    token_2.close()
    await until(lambda: alive[alive_key(TEAM, 2)] is False, timeout_s=2.0)

    started = time.monotonic()
    await a.close()
    await until(lambda: alive[alive_key(TEAM, 1)] is False, timeout_s=2.0)
    assert time.monotonic() - started < 2.0


# --- start order, topologies ------------------------------------------------------------


@pytest.mark.asyncio
async def test_start_order_does_not_matter(net: Net) -> None:
    ep = endpoint(free_port())
    opening = asyncio.ensure_future(net.bus(ZenohSettings(connect=(ep,))))
    await asyncio.sleep(0.5)
    listener = await net.bus(ZenohSettings(listen=(ep,)))
    connector = await opening
    got: list[object] = []
    listener.subscribe(state_key(TEAM, "*"), lambda key, msg: got.append(msg))
    await until(lambda: bool(got), poke=lambda: connector.publish(state_key(TEAM, 1), state(1)))
    assert got[0] == state(1)


@pytest.mark.asyncio
async def test_gossip_meshes_peers_that_each_know_only_a_hub(net: Net) -> None:
    hub_ep = endpoint(free_port())
    await net.bus(ZenohSettings(listen=(hub_ep,)))
    spoke = ZenohSettings(listen=("tcp/127.0.0.1:0",), connect=(hub_ep,))
    b = await net.bus(spoke)
    c = await net.bus(spoke)
    got: list[object] = []
    c.subscribe(state_key(TEAM, "*"), lambda key, msg: got.append(msg))
    # Peers do not route for each other: this arrives only over a direct b-c link.
    await until(lambda: bool(got), poke=lambda: b.publish(state_key(TEAM, 1), state(1)))


@pytest.mark.asyncio
async def test_two_clients_talk_through_an_in_process_router(net: Net) -> None:
    ep = endpoint(free_port())
    await net.router([ep])
    client = ZenohSettings(mode="client", connect=(ep,))
    a = await net.bus(client)
    b = await net.bus(client)
    got: list[object] = []
    a.subscribe(event_key(TEAM, "*"), lambda key, msg: got.append(msg))
    event = Event(sender=1, seq=1, t_s=0.0, dest=2, name="accept", rseq=1)
    await until(lambda: bool(got), poke=lambda: b.publish(event_key(TEAM, 1), event))
    assert got[0] == event


# --- closing ----------------------------------------------------------------------------


@pytest.mark.asyncio
async def test_close_returns_within_its_bound_and_is_final(net: Net) -> None:
    a, _ = await net.pair()
    started = time.monotonic()
    assert await a.close(timeout_s=2.0)
    assert time.monotonic() - started < 2.0
    assert await a.close()  # twice is harmless
    a.publish(state_key(TEAM, 1), state(1))  # counted, not raised
    assert a.stats.publish_errors == 1
    with pytest.raises(RuntimeError):
        a.subscribe(state_key(TEAM, "*"), lambda key, msg: None)


class _SlowClose:
    """Stands in for a session whose close hangs for a while."""

    def __init__(self, session: Any, delay_s: float) -> None:
        self.session = session
        self.delay_s = delay_s

    def close(self) -> None:
        time.sleep(self.delay_s)
        self.session.close()


@pytest.mark.asyncio
async def test_close_gives_up_on_a_hung_session_after_its_timeout(net: Net) -> None:
    bus = await net.bus(ZenohSettings(listen=(endpoint(free_port()),)))
    real: Any = bus._session
    bus._session = _SlowClose(real, delay_s=1.0)  # type: ignore[assignment]
    try:
        started = time.monotonic()
        assert await bus.close(timeout_s=0.2) is False
        assert time.monotonic() - started < 0.6
    finally:
        await until(real.is_closed, timeout_s=3.0)  # the daemon thread still finishes the job


@pytest.mark.asyncio
async def test_an_open_cancelled_midway_still_closes_its_session() -> None:
    port = free_port()
    # Waiting for a connect endpoint nobody serves keeps open busy for a while.
    settings = ZenohSettings(listen=(endpoint(port),), connect=(endpoint(free_port()),))
    opening = asyncio.ensure_future(ZenohBus.open(settings))
    await asyncio.sleep(0.1)
    opening.cancel()
    with pytest.raises(asyncio.CancelledError):
        await opening

    def port_is_free() -> bool:
        with socket.socket() as probe:
            try:
                probe.bind(("127.0.0.1", port))
            except OSError:
                return False
            return True

    await until(port_is_free, timeout_s=3.0)  # the session opened late, and was closed


# --- configuration and errors -----------------------------------------------------------


@pytest.mark.asyncio
async def test_an_endpoint_in_use_fails_with_a_clear_error(net: Net) -> None:
    ep = endpoint(free_port())
    await net.bus(ZenohSettings(listen=(ep,)))
    with pytest.raises(ZenohOpenError, match=re.escape(ep)):
        await net.bus(ZenohSettings(listen=(ep,)))


@pytest.mark.asyncio
async def test_a_client_without_a_router_fails_after_its_timeout(net: Net) -> None:
    settings = ZenohSettings(
        mode="client", connect=(endpoint(free_port()),), connect_timeout_ms=300
    )
    started = time.monotonic()
    with pytest.raises(ZenohOpenError, match="client could not open"):
        await net.bus(settings)
    assert time.monotonic() - started < 3.0


RX_THREADS = """
import os, sys, time, zenoh
from wire.zenoh_bus import ZenohSettings, make_config, robot_runtime
if sys.argv[1] == "robot":
    robot_runtime()
hub = sys.argv[2]
a = zenoh.open(make_config(ZenohSettings(listen=(hub,))))
b = zenoh.open(make_config(ZenohSettings(connect=(hub,))))
b.declare_subscriber("rc/t/**", lambda _sample: None)
a.put("rc/t/x", b"1")
time.sleep(1.0)
names = [open(f"/proc/self/task/{t}/comm").read().strip() for t in os.listdir("/proc/self/task")]
print(sum(1 for n in names if n.startswith("rx-")), flush=True)
b.close()
a.close()
os._exit(0)  # nothing of Zenoh's left to wait for at exit
"""


@pytest.mark.parametrize(("kind", "rx_threads"), [("robot", 1), ("default", 2)])
def test_a_robot_processs_zenoh_receives_on_one_thread(kind: str, rx_threads: int) -> None:
    env = {k: v for k, v in os.environ.items() if k != "ZENOH_RUNTIME"}
    argv = [sys.executable, "-c", RX_THREADS, kind, endpoint(free_port())]
    done = subprocess.run(argv, env=env, cwd=REPO, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert int(done.stdout) == rx_threads


def test_robot_runtime_leaves_a_zenoh_runtime_that_is_set_alone() -> None:
    environ = {"ZENOH_RUNTIME": "(tx: (worker_threads: 2))"}
    robot_runtime(environ)
    assert environ == {"ZENOH_RUNTIME": "(tx: (worker_threads: 2))"}
    empty: dict[str, str] = {}
    robot_runtime(empty)
    assert empty == {"ZENOH_RUNTIME": ROBOT_RUNTIME}


def test_make_config_sets_explicit_endpoints_and_no_multicast() -> None:
    ep = endpoint(7000)
    config = make_config(ZenohSettings(listen=(ep,), connect=("tcp/127.0.0.1:7001",)))
    assert config.get_json("listen/endpoints") == f'["{ep}"]'
    assert config.get_json("scouting/multicast/enabled") == "false"
    assert config.get_json("connect/exit_on_failure") == "false"
    assert config.get_json("mode") == '"peer"'


def test_a_zenoh_config_file_overrides_our_settings(tmp_path: Path) -> None:
    path = tmp_path / "zenoh.json5"
    path.write_text("{ // ours\n scouting: { multicast: { enabled: true } },\n}\n")
    settings = settings_from_env(ZenohSettings(), {"ZENOH_CONFIG": str(path)})
    assert settings.config_file == str(path)
    config = make_config(settings)
    assert config.get_json("scouting/multicast/enabled") == "true"  # the file wins
    assert config.get_json("connect/exit_on_failure") == "false"  # ours where it is silent
    assert settings_from_env(ZenohSettings(), {}).config_file is None


def test_bad_settings_and_files_give_one_line_errors(tmp_path: Path) -> None:
    with pytest.raises(ZenohConfigError, match="mode"):
        ZenohSettings(mode="server")  # type: ignore[arg-type]
    with pytest.raises(ZenohConfigError, match="listen"):
        ZenohSettings(listen=("127.0.0.1:7447",))
    bad = tmp_path / "bad.json5"
    bad.write_text("{ no_such_section: 1 }")
    with pytest.raises(ZenohConfigError, match=r"bad\.json5") as caught:
        make_config(ZenohSettings(config_file=str(bad)))
    assert "\n" not in str(caught.value) and ".rs:" not in str(caught.value)
