"""``python -m agent LAUNCH_FILE``: the lean robot process (see ``agent.main``)."""

import sys

# asyncio imports Python's ssl module in case a loop opens TLS connections of its own; a robot
# never does (a secured team's TLS is Zenoh's, in Rust), and the module and the OpenSSL library
# under it are ~5 MB of every robot's memory. Without it asyncio runs as on a Python built
# without ssl. Set before anything imports asyncio.
sys.modules.setdefault("ssl", None)  # type: ignore[arg-type]

from agent.main import main  # noqa: E402

sys.exit(main(sys.argv[1:]))
