"""``python -m agent LAUNCH_FILE``: the lean robot process (see ``agent.main``)."""

import sys

from agent.main import main

sys.exit(main(sys.argv[1:]))
