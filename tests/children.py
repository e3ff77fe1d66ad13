"""What tests that start commands as subprocesses share."""

from __future__ import annotations

import signal


def sigint_as_at_a_terminal() -> None:
    """In the child: SIGINT's default action, as a command started at a terminal has it (a
    test run started in the background by a script inherits SIGINT ignored, and so would the
    command whose Ctrl-C the test checks)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)
