"""`rolecast router`: a Zenoh router in this process until SIGTERM or Ctrl-C."""

from __future__ import annotations

import asyncio
import logging
import signal

from wire.zenoh_bus import ZenohSettings, run_router

log = logging.getLogger(__name__)
OPEN_TIMEOUT_S = 15.0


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
    try:
        await stop.wait()
    finally:
        await router.close()
