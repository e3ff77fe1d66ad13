"""`rolecast router`: a Zenoh router in this process until SIGTERM or Ctrl-C.

A secured team's router is where its clients' frames are checked against the team's rules, so
it says what its access control dropped (`wire.acl_count`): one line each second the count
grew, and the total at the end; and it puts the count on the team's ``router/drops`` key, where
the world takes it into the run's summary.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import signal

from wire import acl_count
from wire.messages import BROADCAST, Event
from wire.team import ROUTER_DROPS, WORLD_ID, router_key
from wire.zenoh_bus import ZenohSettings, run_router

log = logging.getLogger(__name__)
OPEN_TIMEOUT_S = 15.0
DENIED_EVERY_S = 1.0


async def serve(settings: ZenohSettings) -> None:
    """Route for the team until a signal arrives (its endpoints, config file and credentials
    from `settings`)."""
    router = await asyncio.wait_for(
        run_router(
            settings.listen,
            connect=settings.connect,
            config_file=settings.config_file,
            credentials=settings.credentials,
        ),
        OPEN_TIMEOUT_S,
    )
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGTERM, signal.SIGINT):
        loop.add_signal_handler(sig, stop.set)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    log.info("router: listening on %s", ", ".join(router.settings.listen))
    said = 0
    try:
        while not stop.is_set():
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(stop.wait(), DENIED_EVERY_S)
            now = _say_denied(said)
            if now > said and settings.credentials is not None:
                router.put(router_key(settings.credentials.team), _drops_event(now))
            said = now
    finally:
        await router.close()
        if said:
            log.info("router: access control dropped %d messages in all", acl_count.denied())


def _drops_event(denied: int) -> Event:
    return Event(WORLD_ID, denied, 0.0, BROADCAST, ROUTER_DROPS, data={"acl_denied": denied})


def _say_denied(said: int) -> int:
    """One line if access control dropped more since the last; the count now said."""
    now = acl_count.denied()
    if now > said:
        log.info("router: access control dropped %d messages (%d new)", now, now - said)
    return max(now, said)
