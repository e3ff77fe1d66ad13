"""`rolecast router`: a Zenoh router in this process until SIGTERM or Ctrl-C."""

from __future__ import annotations

import asyncio
import logging
import os
import signal
from collections.abc import Sequence

from wire.zenoh_bus import run_router

log = logging.getLogger(__name__)
OPEN_TIMEOUT_S = 15.0


async def serve(listen: Sequence[str], connect: Sequence[str]) -> None:
    """Route for the team until a signal arrives; ZENOH_CONFIG overrides the settings."""
    config_file = os.environ.get("ZENOH_CONFIG") or None
    router = await asyncio.wait_for(
        run_router(listen, connect=connect, config_file=config_file), OPEN_TIMEOUT_S
    )
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGTERM, signal.SIGINT):
        loop.add_signal_handler(sig, stop.set)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    log.info("router: listening on %s", ", ".join(listen))
    try:
        await stop.wait()
    finally:
        await router.close()
